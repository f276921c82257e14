"""The error-state observer: its kernels, and flights of the real IMU and pose models.

The truth is kinematic and exact: a smooth figure-eight (5 m/s peak, 35 s at full speed)
after 2 s at rest on the ground and a 4 s smooth take-off; the attitude follows the
acceleration direction (thrust along body z) with a varying yaw. The real sensor models
(``Imu``, ``PoseSensor``) with the default noise of ``vehicles/paper_quad.toml`` measure
it, fed to the observer in the simulation loop's order (IMU, then the poses whose
latency has passed, then ``estimate``). Errors are estimate minus truth; "RMS" is the
root mean square of the error vector's norm.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pytest

from tubefly.bench.observer import bench_observer
from tubefly.errors import ConfigError
from tubefly.estimation.eskf import propagate, propagate_covariance, quat_exp, quat_log
from tubefly.estimation.observer import (
    ErrorStateObserver,
    ObserverHealth,
    quat_from_gravity_and_yaw,
)
from tubefly.params import VehicleParams, load_vehicle
from tubefly.rotation import (
    quat_angle,
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_to_rotmat,
    rotmat_to_quat,
    yaw_of,
)
from tubefly.sensing.imu import Imu
from tubefly.sensing.pose import PoseSensor
from tubefly.types import GRAVITY_MPS2, ImuSample, PoseSample

IMU_HZ = 500.0
POSE_EVERY = 16  # IMU ticks per pose: 31.25 Hz
DURATION_S = 41.0
GROUND_S, RAMP_S = 2.0, 4.0
AMP_X, AMP_Y = 6.0, 3.0
W_FIG = 5.0 / math.hypot(AMP_X, AMP_Y)  # rad/s: 5 m/s peak speed at full phase rate


# ----------------------------------------------------------------------------- truth


def _smooth(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """C^3 smooth step S(u) on [0, 1] and its integral from 0."""
    u = np.clip(u, 0.0, 1.0)
    s = u**4 * (35.0 - 84.0 * u + 70.0 * u**2 - 20.0 * u**3)
    integral = 7.0 * u**5 - 14.0 * u**6 + 10.0 * u**7 - 2.5 * u**8
    return s, integral


def _position(t: np.ndarray) -> np.ndarray:
    """Figure-eight (x, y) with phase rate ramped up smoothly; altitude 1.5 m +- 0.3 m."""
    u = (t - GROUND_S) / RAMP_S
    s, s_int = _smooth(u)
    phase = W_FIG * RAMP_S * s_int + W_FIG * np.maximum(t - GROUND_S - RAMP_S, 0.0)
    return np.stack(
        [
            AMP_X * np.sin(phase),
            0.5 * AMP_Y * np.sin(2.0 * phase),
            s * (1.5 + 0.3 * np.sin(0.5 * phase)),
        ],
        axis=-1,
    )


def _yaw(t: np.ndarray) -> np.ndarray:
    s, _ = _smooth((t - GROUND_S) / RAMP_S)
    return 0.4 + 0.6 * s * np.sin(0.3 * (t - GROUND_S))


def _acceleration(t: np.ndarray) -> np.ndarray:
    h = 1e-3
    return (_position(t + h) - 2.0 * _position(t) + _position(t - h)) / (h * h)


def _rotation(t: np.ndarray) -> np.ndarray:
    """(n, 3, 3) body -> world: body z along a + g_up (thrust), body x toward the yaw."""
    a = _acceleration(t)
    a[:, 2] += GRAVITY_MPS2
    zb = a / np.linalg.norm(a, axis=1, keepdims=True)
    psi = _yaw(t)
    xc = np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=-1)
    yb = np.cross(zb, xc)
    yb /= np.linalg.norm(yb, axis=1, keepdims=True)
    xb = np.cross(yb, zb)
    return np.stack([xb, yb, zb], axis=-1)


@dataclass(frozen=True)
class Truth:
    """Exact kinematic truth at the IMU stamps."""

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    quat: np.ndarray
    omega: np.ndarray


def make_truth() -> Truth:
    t = np.arange(round(DURATION_S * IMU_HZ) + 1) / IMU_HZ
    h = 1e-4
    velocity = (_position(t + h) - _position(t - h)) / (2.0 * h)
    R = _rotation(t)
    R_dot = (_rotation(t + h) - _rotation(t - h)) / (2.0 * h)
    Om = np.einsum("nji,njk->nik", R, R_dot)  # R^T R_dot = [omega x]
    omega = np.stack([Om[:, 2, 1], Om[:, 0, 2], Om[:, 1, 0]], axis=-1)
    quat = np.array([rotmat_to_quat(Ri) for Ri in R])
    return Truth(t, _position(t), velocity, _acceleration(t), quat, omega)


@dataclass(frozen=True)
class SensorData:
    """What the flight software receives, per IMU tick, plus the true IMU biases."""

    imu: list[ImuSample]
    poses: list[list[PoseSample]]  # poses arriving at each tick (after the IMU sample)
    gyro_bias: np.ndarray  # (n, 3) rad/s, true bias of each IMU sample
    accel_bias: np.ndarray  # (n, 3) m/s^2


def measure(truth: Truth, vehicle: VehicleParams, seed: int) -> SensorData:
    rng_imu, rng_pose = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    imu = Imu(vehicle.imu, IMU_HZ, rng_imu)
    pose = PoseSensor(vehicle.pose_sensor, rng_pose)
    samples, poses, bg, ba = [], [], [], []
    for k, t in enumerate(truth.t):
        t = float(t)
        bg.append(imu.gyro_bias.copy())
        ba.append(imu.accel_bias.copy())
        samples.append(imu.sample(t, truth.quat[k], truth.omega[k], truth.acceleration[k]))
        if k % POSE_EVERY == 0:
            pose.measure(t, truth.position[k], truth.quat[k])
        poses.append(pose.arrived(t))
    return SensorData(samples, poses, np.array(bg), np.array(ba))


@dataclass(frozen=True)
class Run:
    """Estimate-minus-truth errors at every IMU tick, and the observer at the end."""

    t: np.ndarray
    position: np.ndarray  # (n, 3) m, estimate
    pos_err: np.ndarray  # (n,) m, norm
    vel_err: np.ndarray  # (n,) m/s, norm
    att_err_deg: np.ndarray  # (n,) deg
    gyro_bias: np.ndarray  # (n, 3) rad/s, estimate
    health: list[ObserverHealth]
    t_init: float
    observer: ErrorStateObserver


PoseFilter = Callable[[PoseSample], PoseSample | None]


def fly(
    observer: ErrorStateObserver,
    truth: Truth,
    data: SensorData,
    pose_filter: PoseFilter | None = None,
) -> Run:
    n = len(truth.t)
    est_p, est_v, est_q = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 4))
    bg = np.empty((n, 3))
    health: list[ObserverHealth] = []
    t_init = math.nan
    for k in range(n):
        observer.on_imu(data.imu[k])
        for sample in data.poses[k]:
            s = sample if pose_filter is None else pose_filter(sample)
            if s is not None:
                observer.on_pose(s)
        est = observer.estimate()
        est_p[k], est_v[k], est_q[k] = est.position, est.velocity, est.quat
        bg[k] = observer.gyro_bias
        health.append(observer.health)
        if math.isnan(t_init) and observer.initialised:
            t_init = float(truth.t[k])
    att = [quat_angle(quat_multiply(quat_conjugate(truth.quat[k]), est_q[k])) for k in range(n)]
    return Run(
        t=truth.t,
        position=est_p,
        pos_err=np.linalg.norm(est_p - truth.position, axis=1),
        vel_err=np.linalg.norm(est_v - truth.velocity, axis=1),
        att_err_deg=np.degrees(np.array(att)),
        gyro_bias=bg,
        health=health,
        t_init=t_init,
        observer=observer,
    )


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def make_observer(vehicle: VehicleParams, **kw) -> ErrorStateObserver:
    """The observer as the flight software builds it: nominal sensor specs only."""
    return ErrorStateObserver(vehicle.imu, vehicle.pose_sensor, imu_rate_hz=IMU_HZ, **kw)


@pytest.fixture(scope="module")
def paper_vehicle() -> VehicleParams:
    return load_vehicle("paper_quad")


@pytest.fixture(scope="module")
def truth() -> Truth:
    return make_truth()


@pytest.fixture(scope="module")
def data(truth: Truth, paper_vehicle: VehicleParams) -> SensorData:
    return measure(truth, paper_vehicle, seed=7)


@pytest.fixture(scope="module")
def nominal_run(truth: Truth, data: SensorData, paper_vehicle: VehicleParams) -> Run:
    return fly(make_observer(paper_vehicle), truth, data)


# ----------------------------------------------------------------------------- the truth


def test_kinematic_truth_is_the_figure_eight_it_claims(truth: Truth) -> None:
    speed = np.linalg.norm(truth.velocity, axis=1)
    assert speed.max() == pytest.approx(5.0, rel=0.01)
    full = truth.t >= GROUND_S + RAMP_S
    assert truth.t[-1] - GROUND_S - RAMP_S >= 30.0 and speed[full].max() > 4.9
    assert np.all(speed[truth.t <= GROUND_S] < 1e-9)
    # the rate is the derivative of the attitude: integrate it over 1 s and compare
    k0, k1 = 5000, 5500
    q = truth.quat[k0].copy()
    for k in range(k0, k1):
        q = quat_multiply(q, quat_exp(0.5 * (truth.omega[k] + truth.omega[k + 1]) / IMU_HZ))
    assert quat_angle(quat_multiply(quat_conjugate(truth.quat[k1]), q)) < 1e-5


# ----------------------------------------------------------------------------- kernels


def test_exp_and_log_are_inverse_and_match_axis_angle() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        axis = rng.normal(size=3)
        rv = axis / np.linalg.norm(axis) * rng.uniform(1e-10, 3.1)  # below pi: unique
        np.testing.assert_allclose(quat_log(quat_exp(rv)), rv, atol=1e-12)
        angle = float(np.linalg.norm(rv))
        np.testing.assert_allclose(quat_exp(rv), quat_from_axis_angle(rv, angle), atol=1e-12)


def _dense_transition(R: np.ndarray, f: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """F = I + A dt written densely, as in docs/observer.md (reference implementation)."""
    skew_f = np.array([[0.0, -f[2], f[1]], [f[2], 0.0, -f[0]], [-f[1], f[0], 0.0]])
    F = np.eye(15)
    F[0:3, 3:6] = np.eye(3) * dt
    F[3:6, 6:9] = -R @ skew_f * dt
    F[3:6, 12:15] = -R * dt
    F[6:9, 6:9] = quat_to_rotmat(quat_exp(w * dt)).T
    F[6:9, 9:12] = -np.eye(3) * dt
    return F


def test_block_sparse_covariance_propagation_equals_dense_product() -> None:
    rng = np.random.default_rng(1)
    dt = 1.0 / IMU_HZ
    A = rng.normal(size=(15, 15))
    P = A @ A.T + np.eye(15)
    x = np.zeros(16)
    x[6:10] = quat_exp(rng.normal(size=3))
    x[10:16] = rng.normal(size=6) * 0.01
    u0 = rng.normal(size=6) + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 9.81])
    u1 = u0 + rng.normal(size=6) * 0.1
    psd = np.array([1e-5, 4e-8, 4e-10, 2.5e-7])
    x1, P1 = np.empty(16), np.empty((15, 15))
    propagate(x, P, u0, u1, dt, psd, x1, P1)
    f = 0.5 * (u0[3:6] + u1[3:6]) - x[13:16]
    w = 0.5 * (u0[0:3] + u1[0:3]) - x[10:13]
    F = _dense_transition(quat_to_rotmat(x[6:10]), f, w, dt)
    Q = np.diag(np.repeat([0.0, psd[0], psd[1], psd[2], psd[3]], 3) * dt)
    np.testing.assert_allclose(P1, F @ P @ F.T + Q, rtol=1e-12, atol=1e-12)
    # and the kernel itself, with the same blocks
    P2 = np.empty((15, 15))
    propagate_covariance(
        P, F[3:6, 6:9].copy(), F[3:6, 12:15].copy(), F[6:9, 6:9].copy(), dt, np.diag(Q).copy(), P2
    )
    np.testing.assert_allclose(P2, P1, rtol=1e-14, atol=1e-14)


def test_propagation_is_exact_for_rest_free_fall_and_constant_rate() -> None:
    dt = 1.0 / IMU_HZ
    P = np.eye(15) * 1e-4
    psd = np.zeros(4)
    q0 = quat_from_axis_angle(np.array([1.0, 2.0, 0.5]), 0.7)
    bias_g, bias_a = np.array([0.01, -0.02, 0.005]), np.array([0.1, 0.0, -0.05])

    def run(u: np.ndarray, n: int, v0: np.ndarray) -> np.ndarray:
        x = np.concatenate([[1.0, 2.0, 3.0], v0, q0, bias_g, bias_a])
        x1, P1 = np.empty(16), np.empty((15, 15))
        for _ in range(n):
            propagate(x, P, u, u, dt, psd, x1, P1)
            x = x1.copy()
        return x

    # at rest the accelerometer reads the gravity reaction (plus bias), the gyro its bias
    g_body = quat_to_rotmat(q0).T @ np.array([0.0, 0.0, GRAVITY_MPS2])
    x = run(np.concatenate([bias_g, g_body + bias_a]), 500, np.zeros(3))
    np.testing.assert_allclose(x[0:6], [1, 2, 3, 0, 0, 0], atol=1e-12)
    # free fall (zero specific force): p = p0 + v0 t - g t^2 / 2, exact
    v0 = np.array([1.0, -0.5, 2.0])
    x = run(np.concatenate([bias_g, bias_a]), 500, v0)
    np.testing.assert_allclose(x[0:3], [2.0, 1.5, 5.0 - 0.5 * GRAVITY_MPS2], atol=1e-10)
    np.testing.assert_allclose(x[3:6], v0 + np.array([0.0, 0.0, -GRAVITY_MPS2]), atol=1e-10)
    # constant body rate: q(T) = q0 (x) Exp(omega T)
    omega = np.array([0.3, -1.2, 2.0])
    x = run(np.concatenate([omega + bias_g, bias_a]), 500, v0)
    expected = quat_multiply(q0, quat_exp(omega * 1.0))
    assert quat_angle(quat_multiply(quat_conjugate(expected), x[6:10])) < 1e-10


def test_gravity_and_yaw_initial_attitude() -> None:
    q = quat_multiply(
        quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 1.1),
        quat_from_axis_angle(np.array([1.0, 1.0, 0.0]), 0.2),
    )
    f = quat_to_rotmat(q).T @ np.array([0.0, 0.0, GRAVITY_MPS2])
    q0 = quat_from_gravity_and_yaw(f, yaw_of(q))
    assert quat_angle(quat_multiply(quat_conjugate(q), q0)) < 1e-12


# ----------------------------------------------------------------------------- interface


def test_refuses_bad_configuration_naming_the_field(paper_vehicle: VehicleParams) -> None:
    for kw, field in [
        ({"imu_rate_hz": 0.0}, "imu_rate_hz"),
        ({"imu_rate_hz": IMU_HZ, "pose_latency_s": -0.01}, "pose_latency_s"),
        ({"imu_rate_hz": IMU_HZ, "gate_probability": 1.0}, "gate_probability"),
        ({"imu_rate_hz": IMU_HZ, "history_s": 0.02}, "history_s"),
        ({"imu_rate_hz": IMU_HZ, "acceleration_cutoff_hz": 0.0}, "acceleration_cutoff_hz"),
    ]:
        with pytest.raises(ConfigError, match=f"observer.{field}"):
            ErrorStateObserver(paper_vehicle.imu, paper_vehicle.pose_sensor, **kw)


def test_before_initialisation_reports_the_last_pose_at_rest(
    paper_vehicle: VehicleParams,
) -> None:
    obs = make_observer(paper_vehicle)
    assert obs.health is ObserverHealth.INITIALISING
    np.testing.assert_array_equal(obs.estimate().position, np.zeros(3))
    q = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.5)
    level_f = quat_to_rotmat(q).T @ np.array([0.0, 0.0, GRAVITY_MPS2])
    obs.on_imu(ImuSample(0.0, level_f, np.zeros(3)))
    obs.on_pose(PoseSample(0.0, 0.03, np.array([1.0, 2.0, 0.0]), q))
    est = obs.estimate()
    assert obs.health is ObserverHealth.INITIALISING and obs.status.poses_accepted == 0
    np.testing.assert_array_equal(est.position, [1.0, 2.0, 0.0])
    np.testing.assert_array_equal(est.velocity, np.zeros(3))
    np.testing.assert_array_equal(est.quat, q)


def test_late_pose_with_replay_equals_the_same_pose_on_time(
    truth: Truth, data: SensorData, paper_vehicle: VehicleParams
) -> None:
    """Correct-at-stamp + replay is exactly the filter that got the pose at its stamp."""
    on_time, late = make_observer(paper_vehicle), make_observer(paper_vehicle)
    by_tick = {round(s.stamp_s * IMU_HZ): s for group in data.poses for s in group}
    t_init = math.inf
    for k in range(round(8.0 * IMU_HZ)):  # through take-off, into the figure-eight
        on_time.on_imu(data.imu[k])
        late.on_imu(data.imu[k])
        if late.initialised and math.isinf(t_init):
            t_init = float(truth.t[k])
        for s in data.poses[k]:
            late.on_pose(s)  # 30 ms late: corrected at its stamp, IMU replayed
            if math.isinf(t_init):
                on_time.on_pose(s)  # identical initialisation
        if k in by_tick and by_tick[k].stamp_s > t_init:
            on_time.on_pose(by_tick[k])  # the same measurement, handed over at its stamp
    a, b = on_time.estimate(), late.estimate()
    assert on_time.status.poses_accepted > 200
    assert late.status.poses_accepted == on_time.status.poses_accepted
    np.testing.assert_allclose(b.position, a.position, atol=1e-12)
    np.testing.assert_allclose(b.velocity, a.velocity, atol=1e-12)
    np.testing.assert_allclose(b.quat, a.quat, atol=1e-12)
    np.testing.assert_allclose(late.covariance, on_time.covariance, rtol=1e-9, atol=1e-18)


# ----------------------------------------------------------------------------- flights


def test_figure_eight_accuracy(nominal_run: Run) -> None:
    r = nominal_run
    assert r.t_init == pytest.approx(0.5, abs=0.01)
    assert r.health[int(0.2 * IMU_HZ)] is ObserverHealth.INITIALISING
    after = r.t >= r.t_init
    fig8 = r.t >= GROUND_S + RAMP_S
    pos, vel, att = rms(r.pos_err[after]), rms(r.vel_err[after]), rms(r.att_err_deg[after])
    print(
        f"\nafter init: position RMS {pos * 100:.2f} cm, velocity RMS {vel * 100:.2f} cm/s, "
        f"attitude RMS {att:.3f} deg; figure-eight only: "
        f"{rms(r.pos_err[fig8]) * 100:.2f} cm, {rms(r.vel_err[fig8]) * 100:.2f} cm/s, "
        f"{rms(r.att_err_deg[fig8]):.3f} deg; max {r.pos_err[after].max() * 100:.2f} cm"
    )
    assert pos < 0.02
    assert vel < 0.05
    assert att < 1.0
    st = r.observer.status
    print(f"status {st}")
    assert all(h is ObserverHealth.OK for h, a in zip(r.health, after, strict=True) if a)
    assert st.poses_stale == 0 and st.resets == 0
    assert st.poses_rejected <= 0.01 * st.poses_accepted  # gate at 0.999: false alarms rare
    # consistency: the mean NIS of a 6-dof chi-square is 6
    assert 4.0 < st.mean_nis < 9.0


def test_gyro_bias_converges(nominal_run: Run, data: SensorData) -> None:
    k = round(10.0 * IMU_HZ)
    est, true = nominal_run.gyro_bias[k], data.gyro_bias[k]
    err = np.abs(est - true)
    # noise floor of the 0.5 s stationary mean, per axis: sigma_g / sqrt(250)
    floor = 0.0002 * math.sqrt(IMU_HZ) / math.sqrt(0.5 * IMU_HZ)
    print(
        f"\ngyro bias at 10 s: true {true}, estimate {est}, error {err} rad/s "
        f"(20 % of |b| = {0.2 * np.linalg.norm(true):.2e}, floor {floor:.1e})"
    )
    assert np.linalg.norm(est - true) <= 0.2 * np.linalg.norm(true)
    assert np.all(err <= np.maximum(0.2 * np.abs(true), 3.0 * floor))


def test_pose_dropout_is_ridden_out_and_recovered(
    truth: Truth, data: SensorData, paper_vehicle: VehicleParams, nominal_run: Run
) -> None:
    """No pose for 1 s at 5 m/s: IMU only, then back to the filter that had every pose.

    "Recovered" is measured two ways: the error back under the normal level (its 99.5th
    percentile over the 5 s before), and the estimate back within 2 mm of the estimate
    of the same filter fed without the dropout (and staying there).
    """
    t0, t1 = 20.0, 21.0
    run = fly(
        make_observer(paper_vehicle), truth, data, lambda s: None if t0 <= s.stamp_s < t1 else s
    )
    t_back = min(s.arrival_s for g in data.poses for s in g if s.stamp_s >= t1)
    during = (run.t >= t0) & (run.t < t_back)
    after = (run.t >= t_back) & (run.t <= t_back + 3.0)
    before = (run.t >= t0 - 5.0) & (run.t < t0)
    normal = float(np.percentile(run.pos_err[before], 99.5))
    peak = float(run.pos_err[during | after].max())
    t_peak = float(run.t[during | after][np.argmax(run.pos_err[during | after])])
    above = after & (run.pos_err > normal)
    back_under = float(run.t[above].max() - t_back) if above.any() else 0.0
    gap = np.linalg.norm(run.position - nominal_run.position, axis=1)
    apart = after & (gap > 0.002)
    rejoined = float(run.t[apart].max() - t_back) if apart.any() else 0.0
    print(
        f"\ndropout {t0}-{t1} s: peak position error {peak * 100:.2f} cm at {t_peak:.3f} s "
        f"(without dropout, same window: {nominal_run.pos_err[during].max() * 100:.2f} cm); "
        f"poses back at {t_back:.3f} s; under the normal level {normal * 100:.2f} cm after "
        f"{back_under:.3f} s; within 2 mm of the no-dropout estimate after {rejoined:.3f} s"
    )
    assert np.all(np.isfinite(run.pos_err))
    assert peak > nominal_run.pos_err[during].max()  # the dropout is visible
    assert gap[run.t >= t_back][0] > 0.002
    assert peak < 0.05
    assert back_under <= 2.0
    assert rejoined <= 2.0
    health = dict(zip(np.round(run.t, 3), run.health, strict=True))
    assert health[20.5] is ObserverHealth.DEGRADED
    assert health[round(t_back + 0.1, 3)] is ObserverHealth.OK
    assert run.observer.status.resets == 0


def test_single_outlier_is_rejected(
    truth: Truth, data: SensorData, paper_vehicle: VehicleParams
) -> None:
    k_out = next(k for k, g in enumerate(data.poses) if g and g[0].stamp_s >= 15.0)

    def shift(obs: ErrorStateObserver) -> tuple[float, int]:
        for k in range(k_out):
            obs.on_imu(data.imu[k])
            for s in data.poses[k]:
                obs.on_pose(s)
        obs.on_imu(data.imu[k_out])
        before, rejected = obs.estimate().position, obs.status.poses_rejected
        bad = data.poses[k_out][0]
        obs.on_pose(replace(bad, position=bad.position + np.array([1.0, 0.0, 0.0])))
        moved = float(np.linalg.norm(obs.estimate().position - before))
        return moved, obs.status.poses_rejected - rejected

    moved, rejected = shift(make_observer(paper_vehicle))
    moved_ungated, _ = shift(make_observer(paper_vehicle, gate_probability=None))
    print(
        f"\n1 m outlier: estimate moved {moved * 100:.3f} cm (gated), "
        f"{moved_ungated * 100:.1f} cm (no gate)"
    )
    assert rejected == 1
    assert moved < 0.02
    assert moved_ungated > 0.05  # the gate, not the filter's stiffness, stopped it


def test_started_in_flight_it_converges(
    truth: Truth, data: SensorData, paper_vehicle: VehicleParams
) -> None:
    """Not on the ground: the moving initialisation (last poses, no gyro-bias mean)."""
    k0 = round(10.0 * IMU_HZ)
    late = Truth(*(getattr(truth, f)[k0:] for f in Truth.__dataclass_fields__))
    cut = SensorData(data.imu[k0:], data.poses[k0:], data.gyro_bias[k0:], data.accel_bias[k0:])
    run = fly(make_observer(paper_vehicle), late, cut)
    assert run.observer.init_stationary is False
    settled = run.t >= run.t_init + 5.0
    print(
        f"\nstarted at 10 s (5 m/s figure-eight): error right after init "
        f"{run.pos_err[run.t >= run.t_init][0] * 100:.1f} cm; after 5 s: position RMS "
        f"{rms(run.pos_err[settled]) * 100:.2f} cm, attitude {rms(run.att_err_deg[settled]):.3f} "
        f"deg, resets {run.observer.status.resets}"
    )
    assert rms(run.pos_err[settled]) < 0.02
    assert rms(run.att_err_deg[settled]) < 1.0


def test_gate_lock_out_is_recovered_by_a_reset(
    truth: Truth, data: SensorData, paper_vehicle: VehicleParams
) -> None:
    """A lasting 0.5 m jump of the pose source (a relocalisation): reset, then follow it."""
    jump = np.array([0.0, 0.5, 0.0])
    run = fly(
        make_observer(paper_vehicle),
        truth,
        data,
        lambda s: replace(s, position=s.position + jump) if s.stamp_s >= 15.0 else s,
    )
    st = run.observer.status
    est_minus_truth = run.pos_err  # against the un-jumped truth: 0.5 m once it follows
    followed = run.t >= 17.0
    print(
        f"\n0.5 m jump at 15 s: resets {st.resets}, rejected {st.poses_rejected}; "
        f"|err - 0.5| RMS after 17 s {rms(est_minus_truth[followed] - 0.5) * 100:.2f} cm"
    )
    assert st.resets >= 1
    assert rms(est_minus_truth[followed] - 0.5) < 0.02


def test_latency_compensation_lowers_the_error(
    truth: Truth, data: SensorData, paper_vehicle: VehicleParams, nominal_run: Run
) -> None:
    lat = paper_vehicle.pose_sensor.latency_s
    assumed = fly(make_observer(paper_vehicle, pose_latency_s=lat), truth, data)
    naive = fly(make_observer(paper_vehicle, pose_latency_s=0.0), truth, data)
    after = truth.t >= nominal_run.t_init
    stamps, comp, none = (rms(r.pos_err[after]) for r in (nominal_run, assumed, naive))
    st = naive.observer.status
    print(
        f"\nposition RMS: stamps {stamps * 100:.2f} cm, assumed latency {lat} s "
        f"{comp * 100:.2f} cm, assumed 0 s {none * 100:.2f} cm "
        f"(accepted {st.poses_accepted}, rejected {st.poses_rejected}, resets {st.resets})"
    )
    assert comp == pytest.approx(stamps, rel=0.02)  # arrival - latency is the stamp here
    assert none > 3.0 * comp


def test_understated_sensor_noise_is_found_out_by_the_noise_scale(
    truth: Truth, paper_vehicle: VehicleParams, nominal_run: Run
) -> None:
    """Sensors twice as noisy as their datasheet (the harsh mismatch): the scale finds it."""
    noisy = paper_vehicle.model_copy(
        update={
            "imu": paper_vehicle.imu.model_copy(
                update={k: 2.0 * v for k, v in paper_vehicle.imu.model_dump().items()}
            ),
            "pose_sensor": paper_vehicle.pose_sensor.model_copy(
                update={"position_noise_std_m": 0.02, "attitude_noise_std_deg": 0.6}
            ),
        }
    )
    data2 = measure(truth, noisy, seed=7)
    adaptive = fly(make_observer(paper_vehicle), truth, data2)  # believes the datasheet
    fixed = fly(make_observer(paper_vehicle, adapt_pose_noise=False), truth, data2)
    a, f = adaptive.observer.status, fixed.observer.status
    print(
        f"\nnoise x2: scale {adaptive.observer.noise_scale:.2f}, rejected {a.poses_rejected} "
        f"(fixed R: {f.poses_rejected}, resets {f.resets}); consistent sensors: scale "
        f"{nominal_run.observer.noise_scale:.2f}"
    )
    assert nominal_run.observer.noise_scale < 1.5  # consistent sensors: the datasheet's R
    assert 2.5 < adaptive.observer.noise_scale < 8.0  # about 4 = 2^2
    assert a.poses_rejected < 0.2 * f.poses_rejected and a.resets == 0
    after = truth.t >= adaptive.t_init
    assert rms(adaptive.pos_err[after]) < 0.03


def test_step_is_fast() -> None:
    res = bench_observer(repeats=50)
    print(f"\n{res}")
    assert res["observer_step_us"] <= 10.0


def test_the_largest_eigenvalue_is_eigvalsh_s_to_the_bit() -> None:
    from tubefly.estimation.observer import _largest_eigenvalue_sym

    rng = np.random.default_rng(5)
    for _ in range(500):
        m = rng.normal(size=(15, 15)) * 10.0 ** rng.uniform(-6, 2)
        P = m @ m.T
        block = P[0:2, 0:2]  # a strided view, as the observer passes it
        assert _largest_eigenvalue_sym(block) == float(np.linalg.eigvalsh(block)[-1])
    bad = np.array([[np.nan, 0.0], [0.0, 1.0]])
    got = _largest_eigenvalue_sym(bad)  # not finite: eigvalsh itself answers
    want = float(np.linalg.eigvalsh(bad)[-1])
    assert got == want or (np.isnan(got) and np.isnan(want))
