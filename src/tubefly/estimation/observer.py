"""The flight software's nonlinear observer: an error-state (multiplicative) Kalman filter.

Lopez, Slotine, How, ICRA 2018, Sec. VII-B: "The pose output from VISLAM updates a
nonlinear observer that propagates high-rate IMU measurements"; its state holds position,
velocity, attitude and the IMU biases. The paper does not give the observer's equations;
this one is the error-state Kalman filter (ESKF) of

  [S] J. Solà, "Quaternion kinematics for the error-state Kalman filter",
      arXiv:1711.02508, 2017: Sec. 5 (error-state kinematics of an IMU-driven system,
      *local* angular error; its discrete-time form and Jacobians), Sec. 6 (measurement
      update, injection of the error into the nominal state, reset),
  [T] N. Trawny, S. Roumeliotis, "Indirect Kalman filter for 3D attitude estimation",
      TR 2005-002, University of Minnesota (the multiplicative attitude error),

with latency compensation by buffering and replaying the IMU history. None of it is in
the paper. Frames and conventions: ``tubefly.types`` (world W z up, body B, Hamilton
quaternions ``[w, x, y, z]`` rotating B into W). Equations: ``docs/observer.md``.

Nominal state (16 floats, flat): p (3, m, W), v (3, m/s, W), q (4, B -> W),
b_g (3, rad/s, B), b_a (3, m/s^2, B). Error state (15): dp, dv, dtheta (rotation vector in
B, q_true = q (x) Exp(dtheta)), db_g, db_a. IMU model (``tubefly.sensing.imu``):
omega_m = omega + b_g + n_g, a_m = R^T (a - g) + b_a + n_a, g = (0, 0, -9.81) in W.

Propagation, per IMU sample k-1 -> k (dt = t_k - t_{k-1}), [S] Sec. 5 (discrete time):

    w      = (omega_m,k-1 + omega_m,k) / 2 - b_g            (mid-point rate)
    q_k    = q_{k-1} (x) Exp(w dt)
    a_j    = R(q_j) (a_m,j - b_a) + g,   j = k-1, k         (world acceleration)
    v_k    = v_{k-1} + (a_{k-1} + a_k) dt / 2
    p_k    = p_{k-1} + v_{k-1} dt + (2 a_{k-1} + a_k) dt^2 / 6
    P_k    = F P_{k-1} F^T + Q,  F = I + A dt (first order), with the non-identity blocks
             F_pv = I dt, F_vtheta = -R [f x] dt, F_vba = -R dt,
             F_thetatheta = R(Exp(w dt))^T, F_thetabg = -I dt,  f = mean(a_m) - b_a,
    Q      = diag(0, N_a^2 dt I, N_g^2 dt I, N_bg^2 dt I, N_ba^2 dt I)   ([S] Sec. 5),

N the datasheet noise densities (``ImuParams``). F P F^T is evaluated block-sparse
(:func:`propagate_covariance`): about 1 000 multiply-adds instead of 2 x 3 375.

Pose update, [S] Sec. 6 with a 6-dof measurement z = (p_m, q_m):

    r      = (p_m - p,  Log(q^* (x) q_m))                  (residual, m and rad in B)
    S      = H P H^T + R_pose,  H = [I 0 0 0 0; 0 0 I 0 0]
    NIS    = r^T S^-1 r; rejected if NIS > chi2_6^-1(gate_probability)
    K      = P H^T S^-1,  dx = K r
    P      = (I - K H) P (I - K H)^T + K R_pose K^T        (Joseph form)
    inject: p += dp, v += dv, q = q (x) Exp(dtheta), b += db; reset ([S] Sec. 6):
    P      = G P G^T,  G = I except G_thetatheta = I - [dtheta / 2 x].

A pose that refers to an earlier instant than the last IMU sample is applied to the
buffered filter state of its instant (the last IMU stamp at or before it, the residual
carried over the remaining fraction of a sample with v and omega), and the IMU samples
since then are replayed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from scipy.stats import chi2

from tubefly.errors import ConfigError
from tubefly.estimation.eskf import (
    N_ERROR,
    N_NOMINAL,
    POSE_REJECTED,
    POSE_RESET,
    POSE_STALE,
    X_BA,
    X_BG,
    X_POS,
    X_QUAT,
    X_VEL,
    imu_step,
    pose_correct,
    quat_exp,
)
from tubefly.params import ImuParams, PoseSensorParams
from tubefly.rotation import (
    quat_from_yaw,
    quat_multiply,
    quat_to_rotmat,
    yaw_of,
)
from tubefly.types import GRAVITY_MPS2, ImuSample, PoseSample, State

try:  # the routine np.linalg.eigvalsh calls (_largest_eigenvalue_sym)
    from numpy.linalg._umath_linalg import eigvalsh_lo as _eigvalsh_lo
except ImportError:  # pragma: no cover - another numpy's layout
    _eigvalsh_lo = None

NOISE_ADAPT_RATE = 0.02
"""Weight of one pose's NIS / 6 in the adaptive pose-noise scale (about 50 poses)."""
NOISE_SCALE_MAX = 16.0
"""Largest adaptive pose-noise scale (4 times the datasheet's standard deviation)."""

# --------------------------------------------------------------------------------------
# The observer
# --------------------------------------------------------------------------------------


class ObserverHealth(StrEnum):
    """What the flight software may trust the observer's estimate for."""

    INITIALISING = "INITIALISING"
    """Still collecting the stationary IMU and the first poses; the estimate is the last
    pose (or the origin) at rest, not fit to fly on."""
    OK = "OK"
    """Running, with an accepted pose within ``degraded_after_s``."""
    DEGRADED = "DEGRADED"
    """Running on the IMU alone: no accepted pose for longer than ``degraded_after_s``
    (dropout, or every pose rejected); position and yaw drift."""


@dataclass(frozen=True, slots=True)
class ObserverStatus:
    """A snapshot of the observer's health and counters.

    health: see :class:`ObserverHealth`.  poses_accepted / poses_rejected (by the
    chi-square gate) / poses_stale (older than the IMU history) / resets (gate lock-out
    recoveries): counts since construction.  time_since_pose_s: s from the instant of the
    last accepted pose to the last IMU stamp (inf before the first).  last_nis: the
    normalised innovation squared of the last gated pose (chi-square, 6 dof, mean 6 when
    the filter is consistent).  mean_nis: its mean over the accepted poses.
    """

    health: ObserverHealth
    poses_accepted: int
    poses_rejected: int
    poses_stale: int
    resets: int
    time_since_pose_s: float
    last_nis: float
    mean_nis: float


def _largest_eigenvalue_sym(a: np.ndarray) -> float:
    """The largest eigenvalue of the symmetric matrix ``a`` (its lower triangle read).

    ``np.linalg.eigvalsh``'s own LAPACK routine, called without the wrapper's checks
    (10 of its 11 us on a 2 x 2 matrix, once a depth frame); a result that is not finite
    goes through ``eigvalsh`` itself, which raises as it did.
    """
    if _eigvalsh_lo is not None:
        w = float(_eigvalsh_lo(a, signature="d->d")[-1])
        if math.isfinite(w):
            return w
    return float(np.linalg.eigvalsh(a)[-1])


class ErrorStateObserver:
    """IMU + pose error-state Kalman filter with latency compensation (module docstring).

    Implements :class:`tubefly.estimation.base.Estimator` (``name = "observer"``). It sees
    only sensor data and the nominal (datasheet) sensor specifications.

    Parameters
    ----------
    imu:
        Nominal IMU noise specification (densities and bias random walks, and the
        turn-on bias spread used as the initial accelerometer-bias uncertainty).
    pose:
        Nominal pose-sensor noise. Its ``latency_s`` only checks that ``history_s`` covers
        the latency when the stamps are trusted (see ``pose_latency_s``).
    imu_rate_hz:
        Nominal IMU rate, Hz: sizes the history buffer and the initialisation.
    pose_latency_s:
        The pose latency to assume, s. ``None`` (default): trust the sensor's time stamp
        (``PoseSample.stamp_s``). A number L: the pose describes the instant
        ``arrival_s - L`` (0 applies every pose as if it were current).
    gate_probability:
        Chi-square gate: a pose is rejected if its NIS exceeds the quantile of this
        probability (6 dof; 0.999 -> 22.5). ``None`` accepts every pose.
    init_duration_s:
        Length of the stationary initialisation on the ground, s (first IMU sample on).
    degraded_after_s:
        Health turns DEGRADED after this long without an accepted pose, s.
    history_s:
        Length of the IMU / filter-state history kept for late poses, s (> latency).
    acceleration_cutoff_hz:
        Cut-off of the first-order low-pass on the world acceleration estimate, Hz (not
        in paper; 50 Hz delays it by ~3 ms). ``None``: unfiltered.
    max_consecutive_rejections:
        After this many consecutive gated-out poses, the next pose resets position and
        attitude (gate lock-out recovery after divergence).
    pose_latency_uncertainty_s:
        How far the true pose latency may be from the assumed one, s (not in paper;
        default 0: the latency is calibrated): the motion over that time, |v| and |omega|
        times it, is added to the pose noise (a time offset seen as measurement noise),
        so a latency error of that size is trusted less. It does not remove the bias a
        latency error makes (the pose lags by |v| times the error), which only
        estimating the time offset would.
    adapt_pose_noise:
        Scale the pose noise by the innovations' consistency (not in paper; Mohamed &
        Schwarz, "Adaptive Kalman filtering for INS/GPS", J. Geodesy 73, 1999): an
        exponential mean of NIS / 6 (each NIS capped at the gate), kept in [1, 16], so a
        datasheet that understates the noise (or the IMU's) is found out instead of
        gating every pose away. Consistent sensors leave it at 1.
    """

    name = "observer"

    def __init__(
        self,
        imu: ImuParams,
        pose: PoseSensorParams,
        *,
        imu_rate_hz: float,
        pose_latency_s: float | None = None,
        gate_probability: float | None = 0.999,
        init_duration_s: float = 0.5,
        degraded_after_s: float = 0.25,
        history_s: float = 0.25,
        acceleration_cutoff_hz: float | None = 50.0,
        max_consecutive_rejections: int = 15,
        pose_latency_uncertainty_s: float = 0.0,
        adapt_pose_noise: bool = True,
    ) -> None:
        if not imu_rate_hz > 0:
            raise ConfigError(f"observer.imu_rate_hz: must be > 0 (got {imu_rate_hz!r})")
        if pose_latency_s is not None and not pose_latency_s >= 0:
            raise ConfigError(
                f"observer.pose_latency_s: must be >= 0 or None (got {pose_latency_s!r})"
            )
        if gate_probability is not None and not 0.0 < gate_probability < 1.0:
            raise ConfigError(
                f"observer.gate_probability: must be in (0, 1) or None (got {gate_probability!r})"
            )
        if not init_duration_s > 0:
            raise ConfigError(f"observer.init_duration_s: must be > 0 (got {init_duration_s!r})")
        if not degraded_after_s > 0:
            raise ConfigError(f"observer.degraded_after_s: must be > 0 (got {degraded_after_s!r})")
        needed = pose.latency_s if pose_latency_s is None else pose_latency_s
        if not history_s > needed:
            raise ConfigError(
                f"observer.history_s: must exceed the pose latency {needed} s (got {history_s!r})"
            )
        if acceleration_cutoff_hz is not None and not acceleration_cutoff_hz > 0:
            raise ConfigError(
                "observer.acceleration_cutoff_hz: must be > 0 or None "
                f"(got {acceleration_cutoff_hz!r})"
            )
        if max_consecutive_rejections < 1:
            raise ConfigError(
                "observer.max_consecutive_rejections: must be >= 1 "
                f"(got {max_consecutive_rejections!r})"
            )
        if not 0.0 <= pose_latency_uncertainty_s <= 0.5:
            raise ConfigError(
                "observer.pose_latency_uncertainty_s: must be in [0, 0.5] s "
                f"(got {pose_latency_uncertainty_s!r})"
            )
        self.pose_latency_uncertainty_s = float(pose_latency_uncertainty_s)
        self.adapt_pose_noise = bool(adapt_pose_noise)
        self.noise_scale = 1.0
        """The adaptive pose-noise scale (1: the datasheet's noise; see adapt_pose_noise)."""
        self.imu_params = imu
        self.pose_params = pose
        self.imu_rate_hz = float(imu_rate_hz)
        self.pose_latency_s = pose_latency_s
        self.init_duration_s = float(init_duration_s)
        self.degraded_after_s = float(degraded_after_s)
        self.max_consecutive_rejections = int(max_consecutive_rejections)
        self._gate = math.inf if gate_probability is None else float(chi2.ppf(gate_probability, 6))
        dt = 1.0 / self.imu_rate_hz
        # continuous-time densities squared: accel white, gyro white, bias random walks
        self._psd = np.array(
            [
                imu.accel_noise_density_mps2_per_rthz**2,
                imu.gyro_noise_density_radps_per_rthz**2,
                imu.gyro_bias_random_walk_radps2_per_rthz**2,
                imu.accel_bias_random_walk_mps3_per_rthz**2,
            ]
        )
        # pose noise (floored so S stays invertible with a noise-free sensor model)
        sp = max(pose.position_noise_std_m, 1e-4)
        sa = max(math.radians(pose.attitude_noise_std_deg), 1e-4)
        self._r_var = np.array([sp * sp] * 3 + [sa * sa] * 3)
        self._vel_reset_var = 1.0  # (m/s)^2, velocity variance floor after a reset
        H = math.ceil(history_s * self.imu_rate_hz) + 2
        self._t_hist = np.full(H, -math.inf)
        self._x_hist = np.zeros((H, N_NOMINAL))
        self._P_hist = np.zeros((H, N_ERROR, N_ERROR))
        self._u_hist = np.zeros((H, 6))
        self._meta = np.zeros(2, dtype=np.int64)
        alpha = (
            1.0
            if acceleration_cutoff_hz is None
            else 1.0 - math.exp(-2.0 * math.pi * acceleration_cutoff_hz * dt)
        )
        self._aux = np.array([0.0, 0.0, 0.0, alpha, 0.0])
        # initialisation accumulators
        self._initialised = False
        self.init_stationary: bool | None = None
        """Whether the initialisation found the vehicle at rest (None before it)."""
        self._t_first_imu: float | None = None
        self._t_init = math.inf
        self._t_last_imu = -math.inf
        self._init_gyro: list[np.ndarray] = []
        self._init_accel: list[np.ndarray] = []
        self._init_poses: list[PoseSample] = []
        self._last_pose: PoseSample | None = None
        self._last_gyro = np.zeros(3)
        # health counters
        self._accepted = 0
        self._rejected = 0
        self._stale = 0
        self._resets = 0
        self._consecutive_rejections = 0
        self._t_last_accepted = -math.inf
        self._last_nis = math.nan
        self._nis_sum = 0.0

    # ------------------------------------------------------------------ Estimator API

    def on_imu(self, sample: ImuSample) -> None:
        """Propagate with one IMU sample (gyro rad/s B, specific force m/s^2 B)."""
        if self._initialised:
            if imu_step(
                self._t_hist,
                self._x_hist,
                self._P_hist,
                self._u_hist,
                self._meta,
                sample.stamp_s,
                sample.gyro,
                sample.accel,
                self._psd,
                self._aux,
            ):
                self._t_last_imu = sample.stamp_s
            return
        if sample.stamp_s <= self._t_last_imu:
            return
        if self._t_first_imu is None:
            self._t_first_imu = sample.stamp_s
        self._t_last_imu = sample.stamp_s
        self._last_gyro = np.asarray(sample.gyro, dtype=float).copy()
        self._init_gyro.append(self._last_gyro)
        self._init_accel.append(np.asarray(sample.accel, dtype=float).copy())
        if sample.stamp_s - self._t_first_imu >= self.init_duration_s and self._init_poses:
            self._initialise(sample)

    def on_pose(self, sample: PoseSample) -> None:
        """Correct with one pose (position m W, attitude B -> W), late ones replayed."""
        self._last_pose = sample
        if not self._initialised:
            self._init_poses.append(sample)
            return
        t_meas = self._pose_instant(sample)
        if t_meas < self._t_init:
            return  # taken during the initialisation, arrived after it: superseded by it
        force = self._consecutive_rejections >= self.max_consecutive_rejections
        r_var = self._pose_noise_var(t_meas)
        code, nis = pose_correct(
            self._t_hist,
            self._x_hist,
            self._P_hist,
            self._u_hist,
            self._meta,
            t_meas,
            np.asarray(sample.position, dtype=float),
            np.asarray(sample.quat, dtype=float),
            r_var,
            self._psd,
            self._gate,
            force,
            self._vel_reset_var,
        )
        if code == POSE_STALE:
            self._stale += 1
            return
        if self.adapt_pose_noise and code != POSE_RESET and math.isfinite(nis):
            ratio = min(nis, self._gate) / 6.0  # capped: one outlier moves it little
            scale = self.noise_scale * (1.0 + NOISE_ADAPT_RATE * (ratio - 1.0))
            self.noise_scale = min(max(scale, 1.0), NOISE_SCALE_MAX)
        if code == POSE_REJECTED:
            self._rejected += 1
            self._consecutive_rejections += 1
            self._last_nis = nis
            return
        if code == POSE_RESET:
            self._resets += 1
        else:
            self._accepted += 1
            self._last_nis = nis
            self._nis_sum += nis
        self._consecutive_rejections = 0
        self._t_last_accepted = max(self._t_last_accepted, t_meas)

    def _pose_noise_var(self, t_meas: float) -> np.ndarray:
        """Pose noise variances (6,) for a pose of instant t_meas: scaled, plus latency.

        The latency term uses the buffered state at the pose's instant (the last IMU
        stamp at or before it), so a late pose is weighed as the same pose on time.
        """
        r_var = self._r_var * self.noise_scale
        tau = self.pose_latency_uncertainty_s
        if tau > 0.0:
            stamps = np.where(self._t_hist <= t_meas, self._t_hist, -math.inf)
            i = int(np.argmax(stamps)) if np.isfinite(stamps).any() else int(self._meta[0])
            v = self._x_hist[i, X_VEL]
            w = self._u_hist[i, 0:3] - self._x_hist[i, X_BG]
            r_var = r_var + np.repeat([float(v @ v) * tau * tau, float(w @ w) * tau * tau], 3)
        return r_var

    def position_sigma_m(self) -> np.ndarray:
        """Standard deviation of the position estimate per world axis, m (from P).

        Before initialisation: the pose noise. Three of them bound the estimation error
        with 99.7 % probability per axis when the filter is consistent.
        """
        if not self._initialised:
            return np.full(3, math.sqrt(self._r_var[0]))
        P = self._P_hist[self._meta[0]]
        return np.sqrt(np.maximum(np.diag(P)[0:3], 0.0))

    def position_uncertainty_xy_m(self, n_sigma: float = 3.0) -> float:
        """``n_sigma`` times the largest horizontal standard deviation of the position, m.

        The radius the planner's buffer must add so that the true position lies within
        it of the estimate (``sqrt`` of the largest eigenvalue of P's horizontal block).
        """
        if not self._initialised:
            return n_sigma * math.sqrt(self._r_var[0])
        P = self._P_hist[self._meta[0]][0:2, 0:2]
        return n_sigma * math.sqrt(max(_largest_eigenvalue_sym(P), 0.0))

    def _pose_instant(self, sample: PoseSample) -> float:
        """The instant (s) a pose is taken to describe: its stamp, or arrival - latency."""
        if self.pose_latency_s is None:
            return sample.stamp_s
        return sample.arrival_s - self.pose_latency_s

    def estimate(self) -> State:
        """The state at the last IMU stamp.

        position m W, velocity m/s W, quat B -> W, omega = omega_m - b_g rad/s B, and
        acceleration = R (a_m - b_a) + g, m/s^2 W, low-passed at
        ``acceleration_cutoff_hz``. Before initialisation: the last pose (or the origin,
        level), zero velocity and acceleration, the raw gyro.
        """
        if not self._initialised:
            p = self._last_pose
            return State(
                position=np.zeros(3) if p is None else np.array(p.position, dtype=float),
                velocity=np.zeros(3),
                quat=np.array([1.0, 0.0, 0.0, 0.0]) if p is None else np.array(p.quat, float),
                omega=self._last_gyro.copy(),
                acceleration=np.zeros(3),
            )
        head = self._meta[0]
        x = self._x_hist[head]
        return State(
            position=x[X_POS].copy(),
            velocity=x[X_VEL].copy(),
            quat=x[X_QUAT].copy(),
            omega=self._u_hist[head, 0:3] - x[X_BG],
            acceleration=self._aux[0:3].copy(),
        )

    # ------------------------------------------------------------------ diagnostics

    @property
    def initialised(self) -> bool:
        """Whether the ground initialisation has completed."""
        return self._initialised

    @property
    def health(self) -> ObserverHealth:
        """INITIALISING, OK or DEGRADED (see :class:`ObserverHealth`)."""
        if not self._initialised:
            return ObserverHealth.INITIALISING
        if self._t_last_imu - self._t_last_accepted > self.degraded_after_s:
            return ObserverHealth.DEGRADED
        return ObserverHealth.OK

    @property
    def status(self) -> ObserverStatus:
        """Health and counters, as one snapshot."""
        return ObserverStatus(
            health=self.health,
            poses_accepted=self._accepted,
            poses_rejected=self._rejected,
            poses_stale=self._stale,
            resets=self._resets,
            time_since_pose_s=(
                math.inf
                if math.isinf(self._t_last_accepted)
                else self._t_last_imu - self._t_last_accepted
            ),
            last_nis=self._last_nis,
            mean_nis=self._nis_sum / self._accepted if self._accepted else math.nan,
        )

    @property
    def gyro_bias(self) -> np.ndarray:
        """Estimated gyro bias b_g, (3,) rad/s, B (zeros before initialisation)."""
        return self._x_hist[self._meta[0], X_BG].copy()

    @property
    def accel_bias(self) -> np.ndarray:
        """Estimated accelerometer bias b_a, (3,) m/s^2, B (zeros before initialisation)."""
        return self._x_hist[self._meta[0], X_BA].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Error-state covariance (15, 15): dp m, dv m/s, dtheta rad B, db_g, db_a."""
        return self._P_hist[self._meta[0]].copy()

    # ------------------------------------------------------------------ initialisation

    def _initialise(self, sample: ImuSample) -> None:
        """Start the filter from the stationary IMU and the first poses (ground).

        Stationary (gyro spread and specific-force magnitude consistent with rest, poses
        not moving): roll and pitch from the mean specific force (it points along world
        z at rest), yaw and position from the mean of the poses, b_g = mean gyro, v = 0.
        Otherwise (started in flight): the last pose brought forward to now, v from a
        straight-line fit of the last poses, b_g = 0, with wide uncertainties.
        """
        gyro = np.array(self._init_gyro)
        accel = np.array(self._init_accel)
        positions = np.array([p.position for p in self._init_poses])
        n = len(gyro)
        gyro_std = self.imu_params.gyro_noise_density_radps_per_rthz * math.sqrt(self.imu_rate_hz)
        acc_std = self.imu_params.accel_noise_density_mps2_per_rthz * math.sqrt(self.imu_rate_hz)
        f_mean = accel.mean(axis=0)
        sp_nominal = self.pose_params.position_noise_std_m
        stationary = (
            bool(np.all(gyro.std(axis=0) < 3.0 * gyro_std + 0.01))
            and abs(float(np.linalg.norm(f_mean)) - GRAVITY_MPS2) < 0.3
            and bool(np.all(accel.std(axis=0) < 3.0 * acc_std + 0.1))
            and float(np.ptp(positions, axis=0).max()) < 0.05 + 6.0 * sp_nominal
        )
        x = np.zeros(N_NOMINAL)
        P = np.zeros((N_ERROR, N_ERROR))
        sp2, sa2 = self._r_var[0], self._r_var[3]
        ba_var = max(self.imu_params.accel_bias_initial_std_mps2, 1e-3) ** 2
        if stationary:
            yaws = np.array([yaw_of(np.asarray(p.quat, float)) for p in self._init_poses])
            yaw = math.atan2(np.sin(yaws).mean(), np.cos(yaws).mean())
            x[X_POS] = positions.mean(axis=0)
            x[X_QUAT] = quat_from_gravity_and_yaw(f_mean, yaw)
            x[X_BG] = gyro.mean(axis=0)
            m = len(self._init_poses)
            np.fill_diagonal(P[0:3, 0:3], sp2 / m + 1e-6)
            np.fill_diagonal(P[3:6, 3:6], 0.01**2)
            # tilt: accelerometer-bias spread over g; yaw: pose noise over the poses
            tilt_var = (math.sqrt(ba_var) / GRAVITY_MPS2) ** 2 + acc_std**2 / n
            P[6, 6] = P[7, 7] = tilt_var
            P[8, 8] = sa2 / m + tilt_var
            np.fill_diagonal(P[9:12, 9:12], gyro_std**2 / n + 1e-4**2)
        else:
            # moving: velocity from a straight-line fit of the last poses (<= 0.15 s), the
            # last pose brought forward to now with it and with the raw gyro
            last = self._init_poses[-1]
            t_last = self._pose_instant(last)
            recent = [p for p in self._init_poses if t_last - self._pose_instant(p) <= 0.15]
            v0 = np.zeros(3)
            if len(recent) >= 2:
                ts = np.array([self._pose_instant(p) for p in recent])
                ps = np.array([p.position for p in recent])
                v0 = np.polyfit(ts - ts[-1], ps, 1)[0]
            ahead = max(sample.stamp_s - t_last, 0.0)
            x[X_POS] = np.asarray(last.position) + v0 * ahead
            x[X_VEL] = v0
            x[X_QUAT] = quat_multiply(
                np.asarray(last.quat, float), quat_exp(np.asarray(sample.gyro) * ahead)
            )
            np.fill_diagonal(P[0:3, 0:3], sp2 + 0.05**2)
            np.fill_diagonal(P[3:6, 3:6], 1.0)
            np.fill_diagonal(P[6:9, 6:9], sa2 + math.radians(5.0) ** 2)
            np.fill_diagonal(
                P[9:12, 9:12], max(self.imu_params.gyro_bias_initial_std_radps, 1e-3) ** 2
            )
        np.fill_diagonal(P[12:15, 12:15], ba_var)
        self._t_hist[0] = sample.stamp_s
        self._x_hist[0] = x
        self._P_hist[0] = P
        self._u_hist[0, 0:3] = sample.gyro
        self._u_hist[0, 3:6] = sample.accel
        self._meta[:] = (0, 1)
        R = quat_to_rotmat(x[X_QUAT])
        self._aux[0:3] = R @ (np.asarray(sample.accel) - x[X_BA]) + np.array(
            [0.0, 0.0, -GRAVITY_MPS2]
        )
        self._aux[4] = 1.0
        self._initialised = True
        self._t_init = sample.stamp_s
        self.init_stationary = stationary
        self._t_last_accepted = self._pose_instant(self._init_poses[-1])
        self._init_gyro.clear()
        self._init_accel.clear()
        self._init_poses.clear()


def quat_from_gravity_and_yaw(specific_force_b: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Attitude (B -> W) whose body frame sees ``specific_force_b`` as world up, with yaw.

    At rest the accelerometer reads f = R^T (0, 0, g): the unit f is world z in B. The
    shortest rotation taking unit f to z (its axis is horizontal) gives roll and pitch;
    a rotation about world z then sets ``yaw_of`` to ``yaw_rad``.
    """
    f = np.asarray(specific_force_b, dtype=float)
    f = f / np.linalg.norm(f)
    z = np.array([0.0, 0.0, 1.0])
    c = float(f @ z)
    axis = np.cross(f, z)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        q_tilt = np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    else:
        angle = math.atan2(s, c)
        q_tilt = np.concatenate(([math.cos(0.5 * angle)], math.sin(0.5 * angle) * axis / s))
    q = quat_multiply(quat_from_yaw(yaw_rad - yaw_of(q_tilt)), q_tilt)
    return q / np.linalg.norm(q)
