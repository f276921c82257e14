"""CASC as the quadrotor position loop (paper Sec. IV-C and VI).

Per world axis i, with the throttle vector u = delta * z_body (collective throttle along
the thrust direction), eq. (17) reads

    r_ddot_i = b u_i - c_i |r_dot| r_dot_i - g_i + d_i,

which is (2) with the drag as the linearly parameterised part (7): regressor
Y_i = -|r_dot| r_dot_i, coefficient a_i = c_i, known part f_bar = -g (plus any nominal
drag), and b the thrust gain shared by the three axes (m/s^2 per unit throttle). CASC
estimates b^-1 (one scalar, ``b_inv_hat``) and l_i = c_i / b (``l_hat``, so the drag
estimate is c_hat_i = l_hat_i / b_inv_hat), adapted from the tracking error (10)-(12)
and from the prediction error of the measured acceleration (14)-(16), with the signs
derived in docs/adaptation_laws.md (see ``tubefly.control.sliding``).

The prediction error uses filtered signals (not in paper): the applied throttle vector
is passed through the nominal ESC lag (the thrust follows the command with that lag),
then the measured acceleration, the regressor and the lagged input all go through one
first-order low-pass (``prediction_filter_s``); filtering both sides of the linear model
u = b^-1 (r_ddot - f_bar) - l . Y by the same filter keeps it exact for constant
parameters, and removes most of the acceleration noise.

Tube: while |s_i| <= Phi_i, |r~_i| <= Phi_i / lambda (``bound_m``). Phi may be changed at
run time (``set_phi``); it then moves toward the new value at most ``phi_rate_max`` per
second, and K is raised by the shrink rate (``gain_for_moving_layer``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from tubefly.control.sliding import (
    b_inv_rate_composite,
    boundary_layer_distance,
    control_bracket,
    control_law,
    euler_step,
    gain_for_moving_layer,
    l_rate_composite,
    prediction_error,
    rate_limit_phi,
    sliding_variable,
    tracking_error,
)
from tubefly.errors import ConfigError
from tubefly.params import NominalVehicle
from tubefly.types import GRAVITY_MPS2, Reference, State

GT0 = {"gt": 0.0}  # field metadata read by the factory's validation: value > 0
GE0 = {"ge": 0.0}  # value >= 0


@dataclass(frozen=True)
class CascGains:
    """CASC design parameters (paper symbols where they exist).

    Build validated ones through ``tubefly.control.factory.make_flight_controller``
    (lists and scalars are coerced there; per-axis fields accept one number for all).

    lam: lambda (3), 1/s: 3, the authors' value (RTIP.md).  K: robustness gain (5), m/s^2,
    per axis: the uncertainty budget D + F + eta = 2.5 (the paper's crosswind bound) +
    0.5 (residual model error once adapted) + 0.2 = 3.2.  phi: boundary-layer thickness
    Phi (5), m/s: 0.5, the authors' Phi_min.  phi_rate_max: |dPhi/dt| limit, m/s^2 (not in
    paper).  gamma_b, gamma_pb: adaptation rates of b^-1 (12)/(16); gamma_c, gamma_pc: of
    l = c/b (10)/(14).  b_inv_bounds_ratio: projection bounds of b_inv_hat relative to the
    nominal b^-1 (not in paper).  Rates chosen from time constants: the prediction law
    moves b^-1 as d(b~)/dt = -gamma_pb |r_ddot - f_bar|^2 b~, about 1/(0.03 * 96) = 0.35 s
    at hover; drag l as 1/(gamma_pc |v|^4), about 0.8 s at 5 m/s; the tracking rates
    move b^-1 by ~10 %/s and l fully in ~1 s for |s_Delta| = 0.1 m/s.
    drag_bounds_per_m: projection bounds of the drag estimate.
    beta_min: lower bound of b * b_inv_hat used by the moving-layer gain (not in paper).
    prediction_filter_s: time constant of the prediction-error filter (not in paper).
    esc_time_constant_s: the actuator lag CASC assumes, s (not in paper): the thrust
    follows the command through a first-order lag of this time constant (the ESC and
    rotor for throttles; whatever lies behind a wrench command otherwise; 0: none).
    """

    lam: np.ndarray = field(default_factory=lambda: np.full(3, 3.0), metadata=GT0)
    K: np.ndarray = field(default_factory=lambda: np.full(3, 3.2), metadata=GT0)
    phi: np.ndarray = field(default_factory=lambda: np.full(3, 0.5), metadata=GT0)
    phi_rate_max: float = field(default=0.6, metadata=GT0)
    gamma_b: float = field(default=5e-3, metadata=GE0)
    gamma_pb: float = field(default=0.03, metadata=GE0)
    gamma_c: float = field(default=1e-3, metadata=GE0)
    gamma_pc: float = field(default=2e-3, metadata=GE0)
    b_inv_bounds_ratio: tuple[float, float] = field(default=(0.5, 2.5), metadata=GT0)
    drag_bounds_per_m: tuple[float, float] = field(default=(0.0, 0.5), metadata=GE0)
    beta_min: float = field(default=0.5, metadata=GT0)
    prediction_filter_s: float = field(default=0.05, metadata=GE0)
    esc_time_constant_s: float = field(default=0.025, metadata=GE0)

    def check(self, prefix: str = "gains") -> None:
        """Refuse inconsistent combinations with a one-line :class:`ConfigError`."""
        lo, hi = self.b_inv_bounds_ratio
        if not lo <= 1.0 <= hi:
            raise ConfigError(
                f"{prefix}.b_inv_bounds_ratio: must hold the nominal value, lo <= 1 <= hi "
                f"(got ({lo:g}, {hi:g}))"
            )
        lo, hi = self.drag_bounds_per_m
        if lo > hi:
            raise ConfigError(
                f"{prefix}.drag_bounds_per_m: lo must be <= hi (got ({lo:g}, {hi:g}))"
            )
        if self.beta_min > 1.0:
            raise ConfigError(
                f"{prefix}.beta_min: a lower bound of b * b_inv_hat, must be in (0, 1] "
                f"(got {self.beta_min:g})"
            )

    def fastest_pole_radps(self) -> tuple[str, float]:
        """(name, rad/s) of the fastest closed-loop pole: lambda or K/Phi (boundary layer)."""
        poles = {"lam": float(np.max(self.lam)), "K/phi": float(np.max(self.K / self.phi))}
        name = max(poles, key=poles.__getitem__)
        return name, poles[name]


# The controller state is one flat vector (estimates, filters, boundary layer), passed in
# and returned by the compiled step; these slices name its parts.
B_INV = 0  # b_inv_hat, throttle per m/s^2
L_HAT = slice(1, 4)  # l_hat = c / b per axis
PHI = slice(4, 7)  # boundary-layer thickness Phi, m/s
PHI_TARGET = slice(7, 10)  # Phi asked for by set_phi
PHI_DOT = slice(10, 13)  # its current rate, m/s^2
BOUND = slice(13, 16)  # guaranteed tube z, m
U = slice(16, 19)  # throttle vector of the last command
U_LAGGED = slice(19, 22)  # it, through the nominal ESC lag
ACCEL_F = slice(22, 25)  # filtered r_ddot - f_bar
Y_F = slice(25, 28)  # filtered regressor
U_F = slice(28, 31)  # filtered lagged input
S = slice(31, 34)  # sliding variable (3)
U_R = slice(34, 37)  # bracket of (13) of the last command
E_P = slice(37, 40)  # prediction error
N_CASC_STATE = 40


@njit(cache=True)
def casc_step(
    state: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    quat: np.ndarray,
    acceleration: np.ndarray,
    ref_position: np.ndarray,
    ref_velocity: np.ndarray,
    ref_acceleration: np.ndarray,
    dt: float,
    lam: np.ndarray,
    K: np.ndarray,
    drag_nominal: np.ndarray,
    rates: np.ndarray,
    limits: np.ndarray,
    filters: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """One CASC step, pure: (state, estimate, reference) -> (specific thrust a, next state).

    rates: (gamma_b, gamma_pb, gamma_c, gamma_pc, phi_rate_max, beta_min); limits:
    (b_inv_lo, b_inv_hi, l_lo, l_hi); filters: (prediction filter s, ESC lag s).
    dt = 0 marks the first call: the filters start where the prediction error is zero.
    """
    x = state.copy()
    gamma_b, gamma_pb, gamma_c, gamma_pc, phi_rate_max, beta_min = (
        rates[0],
        rates[1],
        rates[2],
        rates[3],
        rates[4],
        rates[5],
    )
    speed = math.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
    # regressor of (7): f - f_bar = c . Y, Y_i = -|v| v_i; nominal drag goes in f_bar
    Y = (-speed * velocity).reshape(3, 1)
    f_bar = drag_nominal * Y[:, 0]
    f_bar[2] -= GRAVITY_MPS2
    l_hat = x[L_HAT].reshape(3, 1)
    if dt > 0.0:
        # composite adaptation (14)-(16) over the last period, with filtered signals
        qw, qx, qy, qz = quat[0], quat[1], quat[2], quat[3]
        z_body = np.array(
            [2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)]
        )
        u_applied = (x[U] @ z_body) * z_body  # collective throttle along body z
        x[U_LAGGED] += (dt / (filters[1] + dt)) * (u_applied - x[U_LAGGED])
        alpha = dt / (filters[0] + dt)
        x[ACCEL_F] += alpha * ((acceleration - f_bar) - x[ACCEL_F])
        x[Y_F] += alpha * (Y[:, 0] - x[Y_F])
        x[U_F] += alpha * (x[U_LAGGED] - x[U_F])
        Y_f = x[Y_F].reshape(3, 1)
        e_p = prediction_error(l_hat, Y_f, x[B_INV], x[ACCEL_F], 0.0, x[U_F])
        s_delta = boundary_layer_distance(x[S], x[PHI])
        b_rate = np.sum(
            b_inv_rate_composite(x[U_R], s_delta, x[ACCEL_F], 0.0, e_p, gamma_b, gamma_pb)
        )
        l_rate = l_rate_composite(Y_f, s_delta, e_p, gamma_c, gamma_pc)
        x[B_INV] = euler_step(x[B_INV], b_rate, dt, limits[0], limits[1])
        l_hat = euler_step(l_hat, l_rate, dt, limits[2], limits[3])
        x[L_HAT] = l_hat[:, 0]
        x[E_P] = e_p
        # rate-limited Phi, and the exact step of the tube z_dot = -lambda z + Phi
        phi0 = x[PHI].copy()
        phi, phi_dot = rate_limit_phi(phi0, x[PHI_TARGET], phi_rate_max, dt)
        z_inf0 = phi0 / lam - phi_dot / lam**2
        x[BOUND] = z_inf0 + phi_dot * dt / lam + (x[BOUND] - z_inf0) * np.exp(-lam * dt)
        x[PHI] = phi
        x[PHI_DOT] = phi_dot
    else:
        x[ACCEL_F] = acceleration - f_bar
        x[Y_F] = Y[:, 0]
        x[U_F] = x[B_INV] * x[ACCEL_F] - x[L_HAT] * Y[:, 0]
        x[U_LAGGED] = x[U_F]
    # (3), (5)/(13) with the moving-layer gain
    x_err, x_err_dot = tracking_error(position, velocity, ref_position, ref_velocity)
    s = sliding_variable(x_err, x_err_dot, lam)
    K_eff = gain_for_moving_layer(K, x[PHI_DOT], beta_min)
    u_r = control_bracket(ref_acceleration, x_err_dot, f_bar, s, x[PHI], K_eff, lam)
    u = control_law(l_hat, Y, x[B_INV], u_r)
    x[S] = s
    x[U_R] = u_r
    x[U] = u
    return u / x[B_INV], x  # desired specific thrust a = b_hat u


class CascPositionLoop:
    """CASC position loop; implements the :class:`~tubefly.control.stack.PositionLoop` contract.

    A thin wrapper of the pure :func:`casc_step`: it keeps the state vector between calls.
    ``thrust_per_command_N`` is the nominal force of one rotor per unit of its command
    (``NominalVehicle.command_map``; default: the throttle map), so that b^-1 is in
    command units per m/s^2.
    """

    name = "casc"

    def __init__(
        self,
        nominal: NominalVehicle,
        gains: CascGains | None = None,
        *,
        thrust_per_command_N: float | None = None,
    ) -> None:
        self.gains = g = gains or CascGains()
        self.mass = nominal.mass_kg
        if thrust_per_command_N is None:
            thrust_per_command_N = nominal.command_map("throttles")[0]
        self.thrust_per_command_N = float(thrust_per_command_N)
        self.b_inv_nominal = nominal.mass_kg / (4.0 * self.thrust_per_command_N)
        self.drag_nominal = np.asarray(nominal.drag_coefficient_per_m, dtype=float)
        lo, hi = g.b_inv_bounds_ratio
        b_lo, b_hi = lo * self.b_inv_nominal, hi * self.b_inv_nominal
        # l = c / b = c * b^-1: bounds from those of c and b^-1
        self._limits = np.array(
            [b_lo, b_hi, g.drag_bounds_per_m[0] * b_hi, g.drag_bounds_per_m[1] * b_hi]
        )
        self._rates = np.array(
            [g.gamma_b, g.gamma_pb, g.gamma_c, g.gamma_pc, g.phi_rate_max, g.beta_min]
        )
        self._filters = np.array([g.prediction_filter_s, g.esc_time_constant_s])
        self._lam = np.asarray(g.lam, dtype=float)
        self._K = np.asarray(g.K, dtype=float)
        self.state = np.zeros(N_CASC_STATE)
        self.reset()

    def reset(self) -> None:
        """Back to the state at construction.

        Nominal estimates, filters cleared, Phi (and the Phi asked for by ``set_phi``)
        back to the gains' value.
        """
        g = self.gains
        self.state = np.zeros(N_CASC_STATE)
        self.state[B_INV] = self.b_inv_nominal
        self.state[PHI] = g.phi
        self.state[PHI_TARGET] = g.phi
        self.state[BOUND] = g.phi / g.lam

    # -- tube interface -----------------------------------------------------------------
    def bound_m(self) -> np.ndarray:
        """Guaranteed per-axis tracking-error bound, m.

        Phi / lambda for a constant Phi. With a moving Phi, |s| <= Phi(t) bounds |x~| by
        z, z_dot = -lambda z + Phi(t) (from (3): x~_dot = -lambda x~ + s), which lags
        Phi/lambda: above it while Phi shrinks, below it while Phi grows.
        """
        return self.state[BOUND].copy()

    def set_phi(self, phi: np.ndarray | float) -> None:
        """New boundary-layer thickness (m/s); approached at most ``phi_rate_max``."""
        self.state[PHI_TARGET] = np.broadcast_to(np.asarray(phi, dtype=float), (3,))

    @property
    def phi(self) -> np.ndarray:
        """Boundary-layer thickness Phi now, m/s, per axis."""
        return self.state[PHI].copy()

    @property
    def phi_dot(self) -> np.ndarray:
        """Its rate of change, m/s^2."""
        return self.state[PHI_DOT].copy()

    @property
    def b_inv_hat(self) -> float:
        """Estimate of the thrust gain b^-1, throttle per m/s^2."""
        return float(self.state[B_INV])

    @property
    def drag_hat(self) -> np.ndarray:
        """Drag estimate c_hat = c_nominal + l_hat / b_inv_hat, 1/m, per world axis."""
        return self.drag_nominal + self.state[L_HAT] / self.state[B_INV]

    @property
    def thrust_per_throttle_hat(self) -> float:
        """The rotor thrust map the mixer uses, N per unit command (throttle) per rotor."""
        return self.mass / (4.0 * self.b_inv_hat)

    @property
    def thrust_gain_ratio_hat(self) -> float:
        """Estimated true thrust gain relative to the nominal one, b_hat / b_nominal.

        0.8 once CASC has learnt a vehicle that makes 20 % less thrust than nominal; the
        command is then scaled by its inverse (1.25).
        """
        return self.b_inv_nominal / self.b_inv_hat

    def step(
        self, t_s: float, est: State, ref: Reference, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Eq. (13) and the composite laws (14)-(16); returns (a, a_dot, a_ddot, k_hat).

        ``dt_s = 0`` marks the first call (filters initialised). ``est.acceleration``
        None is read as zeros here (the flight controller estimates it instead).
        """
        acceleration = est.acceleration
        if acceleration is None:
            acceleration = np.zeros(3)
        a, self.state = casc_step(
            self.state,
            est.position,
            est.velocity,
            est.quat,
            acceleration,
            ref.position,
            ref.velocity,
            ref.acceleration,
            dt_s,
            self._lam,
            self._K,
            self.drag_nominal,
            self._rates,
            self._limits,
            self._filters,
        )
        return a, ref.jerk, ref.snap, self.thrust_per_throttle_hat

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Logged signals: s, Phi, bound, estimates, prediction error."""
        x = self.state
        return {
            "casc_s_mps": x[S].copy(),
            "casc_phi_mps": x[PHI].copy(),
            "casc_bound_m": x[BOUND].copy(),
            "casc_b_inv_hat_throttle_per_mps2": x[B_INV : B_INV + 1].copy(),
            "casc_drag_hat_per_m": self.drag_hat,
            "casc_prediction_error_throttle": x[E_P].copy(),
        }
