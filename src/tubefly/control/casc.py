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

Gain K from an uncertainty budget the code computes at every step (not in paper, Slotine
& Li sec. 7.1.3): the designer declares bounds of the truth, which are also the
projection bounds of the estimates (thrust gain b from ``b_inv_bounds_ratio``, unknown
drag from ``drag_bounds_per_m``), a disturbance bound ``D_mps2`` and a reaching margin
``eta_mps2``; ``uncertainty_budget`` bounds the model error F at the current state and
estimates, and K = (F + D + eta) / beta_min with beta_min = b_lo b_inv_hat
(``robust_gain``). Then, for every plant inside the declared bounds, s reaches the layer
|s| <= Phi within (|s(0)| - Phi) / eta and never leaves it (docs/adaptation_laws.md,
sec. 8), whatever the adaptation does.

Tube: while |s_i| <= Phi_i, |r~_i| <= Phi_i / lambda (``bound_m``). Phi may be changed at
run time (``set_phi``); it then moves toward the new value at most ``phi_rate_max`` per
second, and K is raised by the shrink rate (``gain_for_moving_layer``).

What the budget does not cover (stated, not hidden): the model (17) per axis assumes
the attitude loop and the ESC deliver the commanded thrust vector (their lag is left to
eta and D), and s is the flight software's, computed on the state estimate: the truth's
error is the estimate's plus the estimation error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from tubefly.errors import ConfigError
from tubefly.params import NominalVehicle
from tubefly.types import GRAVITY_MPS2, Reference, State

DEFAULT_ESC_TIME_CONSTANT_S = 0.025
"""The ESC lag CASC assumes when neither its gains nor the nominal vehicle give one, s."""

GT0 = {"gt": 0.0}  # field metadata read by the factory's validation: value > 0
GE0 = {"ge": 0.0}  # value >= 0


@dataclass(frozen=True)
class CascGains:
    """CASC design parameters (paper symbols where they exist).

    Build validated ones through ``tubefly.control.factory.make_flight_controller``
    (lists and scalars are coerced there; per-axis fields accept one number for all).

    lam: lambda (3), 1/s: 3, the authors' value (RTIP.md).  phi: boundary-layer thickness
    Phi (5), m/s: 0.5, the authors' Phi_min.  phi_rate_max: |dPhi/dt| limit, m/s^2 (not in
    paper).

    Robustness gain K (5)/(13), m/s^2, per axis: with ``budget_gain`` = 1 (default) the
    budget's K = (F + D + eta) / beta_min, state-dependent, recomputed every step
    (module docstring; ``sliding.uncertainty_budget``), never below ``K``; with
    ``budget_gain`` = 0 the constant ``K`` (no guarantee unless K dominates the budget);
    a value > 1 multiplies the budget's K (margin). ``K``: 3.2, 3.2, 1.2 = D + eta, what
    the paper's K >= D asks of an exact model.  D_mps2: declared bound of the disturbance
    per world axis, m/s^2 (not in paper): 3.0 horizontally (the paper's 2.5 m/s^2
    crosswind with 20 % margin), 1.0 vertically (assumed).  eta_mps2: reaching margin
    eta, m/s^2 (not in paper): 0.2, so the layer is reached within (|s(0)| - Phi) / 0.2 s.

    Declared bounds of the truth, which are the projection bounds of the estimates too
    (not in paper): b_inv_bounds_ratio: b_inv_hat in (lo, hi) = (0.8, 2) times the nominal
    b^-1, i.e. the true thrust gain b in [1/hi, 1/lo] = [0.5, 1.25] times the nominal one
    (the true throttle map is convex, so its secant b grows with the throttle; measured
    over world-1 flights, 1st-99th percentile of the collective: 0.69-0.91 of nominal for
    the paper mismatch, 0.53-0.70 for ``harsh``; the paper mismatch would pass 1.25 only
    near full throttle).  drag_bounds_per_m: the unknown drag c - c_nominal in
    [0, 0.12] 1/m per axis (the truth: 0.05, 0.05, 0.10).
    bandwidth_max_radps: the boundary layer's bandwidth limit per axis, rad/s (not in
    paper; Slotine & Li sec. 7.2: below the unmodelled dynamics): Phi is kept at least
    K / bandwidth_max, so the loop inside the layer (pole K/Phi) stays below the attitude
    loop's 15 rad/s: 10, 10, 8 (measured on world 1: with K/Phi at 24 rad/s the vehicle
    lost attitude control; at 14 rad/s it did in aggressive stops with low collective
    thrust, where the mixer saturates; with 10 horizontally and 8 vertically the layer
    held in 68 of 80 world-1 flights and 80 of 80 on ``track``, paper and ``harsh``
    mismatch: docs/adaptation_laws.md, sec. 11). Phi grows at once when K asks (safe:
    |s| <= Phi stays true) and shrinks back at ``phi_rate_max``; the tube (``bound_m``)
    follows, so the planner's buffer does. The budget's K is held at its recent peak and
    falls at most bandwidth_max * phi_rate_max, so that K/Phi stays at the limit instead
    of following the noise of the velocity error. 0: no limit. The price is stated: at
    hover with the nominal estimates the budget's K (6.4 m/s^2 horizontally) already
    needs Phi = 0.64 m/s, so the authors' Phi = 0.5 m/s is not reached.

    Adaptation rates: gamma_b, gamma_pb of b^-1 (12)/(16); gamma_c, gamma_pc of l = c/b
    (10)/(14). The composite proof (docs/adaptation_laws.md, sec. 4) needs one ratio
    rho = gamma_pb / gamma_b = gamma_pc / gamma_c (here 6). Rates chosen from time
    constants: the prediction law moves b^-1 as d(b~)/dt = -gamma_pb |r_ddot - f_bar|^2 b~,
    about 1/(0.03 * 96) = 0.35 s at hover; drag l as 1/(gamma_pc |v|^4), about 0.8 s at
    5 m/s; the tracking rates (gamma_pb / 6, gamma_pc / 6) act only outside the layer.
    prediction_filter_s: time constant of the prediction-error filter (not in paper).
    esc_time_constant_s: the actuator lag CASC assumes, s (not in paper): the thrust
    follows the command through a first-order lag of this time constant (the ESC and
    rotor for throttles; whatever lies behind a wrench command otherwise; 0: none); None:
    the nominal vehicle's ``esc_time_constant_s`` (0.025 s if it has none).
    """

    lam: np.ndarray = field(default_factory=lambda: np.full(3, 3.0), metadata=GT0)
    K: np.ndarray = field(default_factory=lambda: np.array([3.2, 3.2, 1.2]), metadata=GT0)
    phi: np.ndarray = field(default_factory=lambda: np.full(3, 0.5), metadata=GT0)
    phi_rate_max: float = field(default=0.6, metadata=GT0)
    D_mps2: np.ndarray = field(default_factory=lambda: np.array([3.0, 3.0, 1.0]), metadata=GE0)
    eta_mps2: float = field(default=0.2, metadata=GT0)
    budget_gain: float = field(default=1.0, metadata=GE0)
    bandwidth_max_radps: np.ndarray = field(
        default_factory=lambda: np.array([10.0, 10.0, 8.0]), metadata=GE0
    )
    gamma_b: float = field(default=5e-3, metadata=GE0)
    gamma_pb: float = field(default=0.03, metadata=GE0)
    gamma_c: float = field(default=2e-3 / 6.0, metadata=GE0)
    gamma_pc: float = field(default=2e-3, metadata=GE0)
    b_inv_bounds_ratio: tuple[float, float] = field(default=(0.8, 2.0), metadata=GT0)
    drag_bounds_per_m: tuple[float, float] = field(default=(0.0, 0.12), metadata=GE0)
    prediction_filter_s: float = field(default=0.05, metadata=GE0)
    esc_time_constant_s: float | None = field(default=None, metadata=GE0)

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
        if 0.0 < self.budget_gain < 1.0:
            raise ConfigError(
                f"{prefix}.budget_gain: 0 (constant K) or >= 1 (the budget's K, times this "
                f"margin); below 1 the layer is not invariant (got {self.budget_gain:g})"
            )

    def composite_ratio(self) -> float | None:
        """The composite ratio rho = gamma_pb / gamma_b = gamma_pc / gamma_c, or None if unequal.

        The composite Lyapunov argument (docs/adaptation_laws.md, sec. 4) holds for one
        ratio; the invariance of the layer (the budget's K) holds for any rates.
        """
        if self.gamma_b <= 0.0 or self.gamma_c <= 0.0:
            return None
        rho_b, rho_c = self.gamma_pb / self.gamma_b, self.gamma_pc / self.gamma_c
        return rho_b if math.isclose(rho_b, rho_c, rel_tol=1e-9) else None

    def hover_gain(self) -> np.ndarray:
        """The budget's K (m/s^2, per axis) at hover with the nominal estimates.

        The horizontal axes see only D + eta there, the vertical one the thrust-gain
        uncertainty on gravity too: (eps g + D + eta) / beta_min with beta_min = lo_b and
        eps = max(hi_b - 1, 1 - lo_b), lo_b, hi_b the bounds of b relative to nominal.
        """
        lo_b, hi_b = 1.0 / self.b_inv_bounds_ratio[1], 1.0 / self.b_inv_bounds_ratio[0]
        eps = max(hi_b - 1.0, 1.0 - lo_b)
        F = np.array([0.0, 0.0, eps * GRAVITY_MPS2])
        K = (F + np.asarray(self.D_mps2, dtype=float) + self.eta_mps2) / lo_b
        if self.budget_gain == 0.0:
            return np.asarray(self.K, dtype=float)
        return np.maximum(np.asarray(self.K, dtype=float), self.budget_gain * K)

    def layer_pole_radps(self) -> np.ndarray:
        """The boundary layer's pole K/Phi per axis at hover, rad/s (inside the layer).

        K from :meth:`hover_gain`, capped by ``bandwidth_max_radps`` (which makes Phi
        grow instead); in flight K grows with speed and acceleration, up to the cap.
        """
        pole = self.hover_gain() / np.asarray(self.phi, dtype=float)
        cap = np.asarray(self.bandwidth_max_radps, dtype=float)
        return np.where(cap > 0.0, np.minimum(pole, cap), pole)

    def fastest_pole_radps(self) -> tuple[str, float]:
        """(name, rad/s) of the fastest closed-loop pole: lambda or K/Phi (boundary layer)."""
        poles = {
            "lam": float(np.max(self.lam)),
            "K/phi": float(np.max(self.layer_pole_radps())),
        }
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
K_USED = slice(40, 43)  # robustness gain applied (the budget's, moving-layer term included)
COLLECTIVE = 43  # collective command the mixer applied last (NaN: not reported)
K_HOLD = slice(44, 47)  # the budget's K, held at its recent peak (decaying), m/s^2
N_CASC_STATE = 47


@njit(cache=True)
def _outside_layer(x: np.ndarray) -> bool:
    """|s_i| > Phi_i on some axis, read from the CASC state vector ``x``."""
    for i in range(3):
        if abs(x[S.start + i]) > x[PHI.start + i]:
            return True
    return False


@njit(cache=True)
def _layer_excess(x: np.ndarray, i: int) -> float:
    """s_Delta of axis i: how far s_i lies outside [-Phi_i, Phi_i] (0 inside), eq. (14)."""
    s_i, phi_i = x[S.start + i], x[PHI.start + i]
    return s_i - np.minimum(np.maximum(s_i, -phi_i), phi_i)


@njit(cache=True)
def _clip(v: float, lo: float, hi: float) -> float:
    """np.minimum(np.maximum(v, lo), hi) on scalars (numpy's NaN rules)."""
    return np.minimum(np.maximum(v, lo), hi)


@njit(cache=True)
def _euler(theta: float, rate: float, dt: float, lo: float, hi: float) -> float:
    """sliding.euler_step on scalars: project_rate, the step, the clamp."""
    if (theta >= hi and rate > 0.0) or (theta <= lo and rate < 0.0):
        rate = 0.0 * rate
    return _clip(theta + dt * rate, lo, hi)


@njit(cache=True)
def casc_update(
    x: np.ndarray,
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
    budget: np.ndarray,
    a_out: np.ndarray,
) -> None:
    """:func:`casc_step` in place: the state ``x`` updated, the specific thrust in ``a_out``.

    The same operations on each axis as the array expressions of :func:`casc_step` and
    the ``sliding`` laws it calls (eqs. (3), (5), (8), (10)-(16)), in their order, as
    scalar loops: the flight loop's hot path, without its thirty-odd temporary arrays
    (``tests/unit/test_casc.py`` checks the two against each other bit for bit).
    """
    gamma_b, gamma_pb, gamma_c, gamma_pc, phi_rate_max = (
        rates[0],
        rates[1],
        rates[2],
        rates[3],
        rates[4],
    )
    speed = math.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
    # regressor of (7), Y_i = -|v| v_i, and the nominal f
    Y = (-speed * velocity[0], -speed * velocity[1], -speed * velocity[2])
    f_bar = (drag_nominal[0] * Y[0], drag_nominal[1] * Y[1], drag_nominal[2] * Y[2] - GRAVITY_MPS2)
    b0 = B_INV
    l0, af0, yf0, uf0, ul0 = L_HAT.start, ACCEL_F.start, Y_F.start, U_F.start, U_LAGGED.start
    if dt > 0.0:
        # composite adaptation (14)-(16) over the last period, with filtered signals
        qw, qx, qy, qz = quat[0], quat[1], quat[2], quat[3]
        z_body = (2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy))
        collective = x[COLLECTIVE]
        if not np.isfinite(collective):  # not reported: u . z_B (numpy's dot, its bits)
            collective = np.dot(x[U], np.array(z_body))
        c_esc = dt / (filters[1] + dt)
        alpha = dt / (filters[0] + dt)
        for i in range(3):
            x[ul0 + i] += c_esc * (collective * z_body[i] - x[ul0 + i])
            x[af0 + i] += alpha * ((acceleration[i] - f_bar[i]) - x[af0 + i])
            x[yf0 + i] += alpha * (Y[i] - x[yf0 + i])
            x[uf0 + i] += alpha * (x[ul0 + i] - x[uf0 + i])
        b_inv = x[b0]
        b_rate = 0.0
        for i in range(3):
            e_p = b_inv * (x[af0 + i] - 0.0) - (0.0 + x[l0 + i] * x[yf0 + i]) - x[uf0 + i]
            x[E_P.start + i] = e_p
            b_rate += -gamma_b * x[U_R.start + i] * _layer_excess(x, i) + (
                -gamma_pb * (x[af0 + i] - 0.0) * e_p
            )
        x[b0] = _euler(b_inv, b_rate, dt, limits[0], limits[1])
        for i in range(3):
            yf = x[yf0 + i]
            l_rate = gamma_c * yf * _layer_excess(x, i) + gamma_pc * yf * x[E_P.start + i]
            x[l0 + i] = _euler(x[l0 + i], l_rate, dt, limits[2], limits[3])
    else:
        for i in range(3):
            x[af0 + i] = acceleration[i] - f_bar[i]
            x[yf0 + i] = Y[i]
        for i in range(3):
            x[uf0 + i] = x[b0] * x[af0 + i] - x[l0 + i] * Y[i]
            x[ul0 + i] = x[uf0 + i]
    x[COLLECTIVE] = np.nan
    # (3); K from the budget (F + D + eta) / beta_min (sliding.uncertainty_budget)
    b_inv = x[b0]
    b_lo, b_hi, a_lo, a_hi = budget[0], budget[1], budget[2], budget[3]
    eps = np.maximum(np.abs(b_hi * b_inv - 1.0), np.abs(b_lo * b_inv - 1.0))
    beta_min = b_lo * b_inv
    # s (3) into x[S] and the K in use into x[K_USED] (the moving-layer gain below
    # replaces it); nothing in between reads either
    for i in range(3):
        x_err = position[i] - ref_position[i]
        x_err_dot = velocity[i] - ref_velocity[i]
        x[S.start + i] = x_err_dot + lam[i] * x_err
        u0 = ref_acceleration[i] - lam[i] * x_err_dot - f_bar[i]
        l_i = x[l0 + i]
        lo, hi = b_lo * l_i, b_hi * l_i
        err = np.maximum(
            np.maximum(np.abs(a_lo - lo), np.abs(a_lo - hi)),
            np.maximum(np.abs(a_hi - lo), np.abs(a_hi - hi)),
        )
        F_i = (0.0 + err * np.abs(Y[i])) + eps * np.abs(u0)
        K_use = K[i]
        if budget[5] > 0.0:
            K_b = budget[5] * ((F_i + budget[6 + i] + budget[4]) / beta_min)
            # held at its recent peak, falling at most omega_max * phi_rate_max
            if dt > 0.0 and budget[9 + i] > 0.0:
                K_b = max(K_b, x[K_HOLD.start + i] - budget[9 + i] * phi_rate_max * dt)
            x[K_HOLD.start + i] = K_b
            K_use = np.maximum(K[i], K_b)
        x[K_USED.start + i] = K_use
    # Phi: rate-limited toward its target, never thinner than K / omega_max
    # the exact step of the tube z_dot = -lambda z + Phi, Phi linear over the step (for
    # dt > 0); the power and the exponential as the array expressions evaluate them
    lam2 = lam**2
    decay = np.exp(-lam * dt)
    limit = phi_rate_max * dt
    for i in range(3):
        phi0, target = x[PHI.start + i], x[PHI_TARGET.start + i]
        omega_max = budget[9 + i]
        if omega_max > 0.0:
            floor = x[K_USED.start + i] / omega_max
            target = max(target, floor)
            phi0 = max(phi0, floor)
        b = BOUND.start + i
        if dt > 0.0:
            step = np.minimum(np.maximum(target - phi0, -phi_rate_max * dt), limit)
            phi_dot = step / dt
            z_inf0 = phi0 / lam[i] - phi_dot / lam2[i]
            x[b] = z_inf0 + phi_dot * dt / lam[i] + (x[b] - z_inf0) * decay[i]
            x[PHI.start + i] = phi0 + step
            x[PHI_DOT.start + i] = phi_dot
        else:
            x[b] = np.maximum(x[b], phi0 / lam[i])
            x[PHI.start + i] = phi0
    # (5)/(13) with the moving-layer gain (sliding.gain_for_moving_layer)
    for i in range(3):
        K_eff = x[K_USED.start + i] + np.maximum(0.0, -x[PHI_DOT.start + i]) / beta_min
        z = x[S.start + i] / x[PHI.start + i]
        sat = np.minimum(np.maximum(z, -1.0), 1.0)
        x_err_dot = velocity[i] - ref_velocity[i]
        u_r = ref_acceleration[i] - lam[i] * x_err_dot - f_bar[i] - K_eff * sat
        u = -(0.0 + x[l0 + i] * Y[i]) + b_inv * u_r
        x[U_R.start + i] = u_r
        x[U.start + i] = u
        x[K_USED.start + i] = K_eff
        a_out[i] = u / b_inv  # desired specific thrust a = b_hat u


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
    budget: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """One CASC step, pure: (state, estimate, reference) -> (specific thrust a, next state).

    rates: (gamma_b, gamma_pb, gamma_c, gamma_pc, phi_rate_max); limits: (b_inv_lo,
    b_inv_hi, l_lo, l_hi); filters: (prediction filter s, ESC lag s); budget: (b_lo, b_hi,
    a_lo, a_hi, eta, budget_gain, D_x, D_y, D_z, omega_x, omega_y, omega_z), the declared
    bounds of the truth (b in m/s^2 per unit command, a = c - c_nominal in 1/m) and of the
    disturbance (m/s^2), and the boundary layer's bandwidth limit per axis (rad/s, 0:
    none).
    ``K`` is the floor of the gain (the gain itself when budget_gain = 0).
    dt = 0 marks the first call: the filters start where the prediction error is zero.
    The work is :func:`casc_update`'s, on a copy of the state.
    """
    x = state.copy()
    a = np.empty(3)
    casc_update(
        x, position, velocity, quat, acceleration, ref_position, ref_velocity,
        ref_acceleration, dt, lam, K, drag_nominal, rates, limits, filters, budget, a,
    )  # fmt: skip
    return a, x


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
        bi_lo, bi_hi = lo * self.b_inv_nominal, hi * self.b_inv_nominal
        a_lo, a_hi = g.drag_bounds_per_m
        # l = a / b = a * b^-1: bounds from those of a (the unknown drag) and b^-1
        self._limits = np.array(
            [bi_lo, bi_hi, min(a_lo * bi_lo, a_lo * bi_hi), max(a_hi * bi_lo, a_hi * bi_hi)]
        )
        self._rates = np.array([g.gamma_b, g.gamma_pb, g.gamma_c, g.gamma_pc, g.phi_rate_max])
        esc = g.esc_time_constant_s
        if esc is None:
            esc = nominal.esc_time_constant_s
        self.esc_time_constant_s = DEFAULT_ESC_TIME_CONSTANT_S if esc is None else float(esc)
        self._filters = np.array([g.prediction_filter_s, self.esc_time_constant_s])
        self._lam = np.asarray(g.lam, dtype=float)
        self._K = np.asarray(g.K, dtype=float)
        # the declared bounds of the truth: b in [1/bi_hi, 1/bi_lo], a in [a_lo, a_hi]
        self._budget = np.array(
            [
                1.0 / bi_hi,
                1.0 / bi_lo,
                a_lo,
                a_hi,
                g.eta_mps2,
                g.budget_gain,
                *g.D_mps2,
                *g.bandwidth_max_radps,
            ]
        )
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
        self.state[COLLECTIVE] = np.nan

    def note_applied(self, collective: float) -> None:
        """The collective command (per rotor, mean of the four) the mixer applied.

        After the mixer's limits (throttle in [0, 1], the priority of the moments), it
        may differ from the one CASC asked for; the prediction error (14)-(16) is then
        computed with what was applied. Not calling it: the commanded one is used.
        """
        self.state[COLLECTIVE] = collective

    def budget(self) -> dict[str, float]:
        """The uncertainty budget's declared terms, flat, as a flight's summary states them.

        D horizontally and vertically (m/s^2), eta (m/s^2), the bounds of the true thrust
        gain relative to nominal, the upper bound of the unknown drag (1/m), and the gain
        at hover with the nominal estimates, horizontal and vertical (m/s^2).
        """
        g = self.gains
        lo, hi = g.b_inv_bounds_ratio
        K = g.hover_gain()
        return {
            "budget_D_xy_mps2": float(max(g.D_mps2[0], g.D_mps2[1])),
            "budget_D_z_mps2": float(g.D_mps2[2]),
            "budget_eta_mps2": float(g.eta_mps2),
            "budget_thrust_gain_ratio_min": round(1.0 / hi, 6),
            "budget_thrust_gain_ratio_max": round(1.0 / lo, 6),
            "budget_drag_max_per_m": float(g.drag_bounds_per_m[1]),
            "budget_K_hover_xy_mps2": round(float(max(K[0], K[1])), 4),
            "budget_K_hover_z_mps2": round(float(K[2]), 4),
        }

    def reaching_time_s(self, s0: np.ndarray) -> float:
        """Bound on the time for s to reach the layer from s0 (m/s, per axis), s.

        max_i max(0, |s0_i| - Phi_i) / eta (0 if inside; inf with ``budget_gain`` = 0,
        where nothing is guaranteed).
        """
        g = self.gains
        excess = float(np.max(np.maximum(np.abs(s0) - np.asarray(g.phi), 0.0)))
        if g.budget_gain == 0.0:
            return 0.0 if excess == 0.0 else math.inf
        return excess / g.eta_mps2

    # -- tube interface -----------------------------------------------------------------
    def outside_layer(self) -> bool:
        """Whether the sliding variable has left its boundary layer: |s_i| > Phi_i on some axis.

        Computed on the flight software's estimate (s of the last command). Inside the
        layer the tube bound holds; outside it, the premise of the bound (a disturbance
        within the design D) is gone (not in paper; :mod:`tubefly.sim.faults` uses it).
        """
        return _outside_layer(self.state)

    def bound_m(self) -> np.ndarray:
        """Guaranteed per-axis tracking-error bound, m.

        Phi / lambda for a constant Phi. With a moving Phi, |s| <= Phi(t) bounds |x~| by
        z, z_dot = -lambda z + Phi(t) (from (3): x~_dot = -lambda x~ + s), which lags
        Phi/lambda: above it while Phi shrinks, below it while Phi grows.
        """
        return self.state[BOUND].copy()

    def set_phi(self, phi: np.ndarray | float) -> None:
        """New boundary-layer thickness (m/s); approached at most ``phi_rate_max``."""
        if isinstance(phi, float):  # one value (a depth frame's, each frame)
            self.state[PHI_TARGET] = phi
        else:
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
            self._budget,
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
            "casc_K_mps2": x[K_USED].copy(),
        }
