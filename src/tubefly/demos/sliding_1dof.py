"""One-degree-of-freedom demonstration of the CASC core in :mod:`tubefly.control.sliding`.

Plant, a nonlinear instance of (2) with (7) (Lopez, Slotine, How, ICRA 2018, Sec. IV)::

    x_ddot = a1 |x_dot| x_dot + a2 sin(x) + b u + d(t),     |d| <= D

so ``f_bar = 0``, regressor ``Y = [|x_dot| x_dot, sin(x)]`` and unknowns ``l = a/b``,
``b^-1``. The controller knows only nominal values and bounds (:class:`Model1Dof`). The
reference is a sum of sinusoids (persistently exciting). Closed loop and estimates are
integrated together with fixed-step RK4; the estimate rates are projected onto the
bounds in every stage and the estimates clamped after every step. Phi follows a
rate-limited schedule (piecewise linear in time).

Gain K: a constant, or (``Gains1Dof.K = None``) the state-dependent bound
``K = (F + D + eta) / beta_min`` that makes the layer invariant for every plant within the
bounds, whatever the current estimates: with (13), ``s_dot = b (l - l_hat).Y +
(beta - 1) u0 - beta K sat(s/Phi) + d`` where ``beta = b b_inv_hat >= beta_min = b_lo
b_inv_hat`` and ``u0 = x_ddot_d - lambda x~_dot - f_bar``; F bounds the first two terms.
With a moving Phi, ``gain_for_moving_layer`` is added on top.

Units are generic (x in rad or m, t in s); the demo is dimensionally consistent for any.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import NamedTuple

import numpy as np
from numba import njit

from tubefly.control.sliding import (
    b_inv_rate_composite,
    b_inv_rate_tracking,
    boundary_layer_distance,
    clamp,
    control_bracket,
    control_law,
    gain_for_moving_layer,
    l_rate_composite,
    l_rate_tracking,
    lyapunov_function,
    prediction_error,
    project_rate,
    rate_limit_phi,
    sliding_variable,
    tracking_error,
)
from tubefly.errors import ConfigError


class Adaptation(StrEnum):
    """Which estimates move, and by which law."""

    NONE = "none"
    """No adaptation: estimates stay at the nominal model (boundary-layer SMC (5))."""
    TRACKING = "tracking"
    """Tracking-error laws (10)-(12) with the signs derived from V (9)."""
    COMPOSITE = "composite"
    """Composite laws (14)-(16): tracking terms plus input-space prediction error."""


_MODE_CODE = {Adaptation.NONE: 0, Adaptation.TRACKING: 1, Adaptation.COMPOSITE: 2}


@dataclass(frozen=True)
class SumOfSines:
    """``q(t) = sum_k A_k sin(w_k t + p_k)`` with its first two derivatives.

    ``amplitudes`` (unit of q), ``frequencies`` (rad/s) and ``phases`` (rad) have one
    entry per term. Used for the reference x_d and for the disturbance d.
    """

    amplitudes: tuple[float, ...]
    frequencies: tuple[float, ...]
    phases: tuple[float, ...]

    def __post_init__(self) -> None:
        """Refuse terms of unequal count."""
        if not len(self.amplitudes) == len(self.frequencies) == len(self.phases):
            raise ConfigError("SumOfSines: amplitudes, frequencies, phases differ in length")

    @property
    def bound(self) -> float:
        """Upper bound of ``|q(t)|``: the sum of ``|A_k|``."""
        return float(np.sum(np.abs(self.amplitudes)))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The three tuples as float64 arrays (for the compiled simulation)."""
        return (
            np.asarray(self.amplitudes, dtype=np.float64),
            np.asarray(self.frequencies, dtype=np.float64),
            np.asarray(self.phases, dtype=np.float64),
        )


def random_disturbance(bound: float, seed: int, n_terms: int = 3) -> SumOfSines:
    """Random sum of sinusoids with ``sum |A_k| = bound`` (so ``|d| <= bound``).

    Frequencies uniform in [0.2, 8] rad/s, phases uniform in [0, 2 pi), reproducible
    from ``seed``.
    """
    rng = np.random.default_rng(seed)
    w = rng.uniform(0.1, 1.0, n_terms)
    amps = bound * w / np.sum(w) * rng.choice([-1.0, 1.0], n_terms)
    return SumOfSines(
        tuple(amps.tolist()),
        tuple(rng.uniform(0.2, 8.0, n_terms).tolist()),
        tuple(rng.uniform(0.0, 2.0 * math.pi, n_terms).tolist()),
    )


@dataclass(frozen=True)
class Plant1Dof:
    """True coefficients, unknown to the controller."""

    a1: float = -0.5
    """Coefficient of ``|x_dot| x_dot`` (quadratic drag when negative), 1/unit of x."""
    a2: float = 3.0
    """Coefficient of ``sin(x)``, unit of x / s^2 (destabilising when positive)."""
    b: float = 2.4
    """Input gain b > 0, unit of x / s^2 per unit of u."""


@dataclass(frozen=True)
class Model1Dof:
    """What the controller knows: nominal coefficients and bounds of the true ones."""

    a_bar: tuple[float, float] = (-0.3, 2.0)
    """Nominal (a1, a2); the initial ``l_hat = a_bar / b_bar``."""
    b_bar: float = 1.8
    """Nominal b; the initial ``b_inv_hat = 1 / b_bar``."""
    a_lo: tuple[float, float] = (-1.0, 1.0)
    """Lower bounds of (a1, a2)."""
    a_hi: tuple[float, float] = (-0.1, 5.0)
    """Upper bounds of (a1, a2)."""
    b_lo: float = 1.5
    """Lower bound of b (> 0: b of known sign, Assumption 4)."""
    b_hi: float = 3.0
    """Upper bound of b."""

    def l_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of ``l = a/b`` implied by the bounds of a and b (b > 0)."""
        lo, hi = np.asarray(self.a_lo), np.asarray(self.a_hi)
        corners_lo = np.minimum(lo / self.b_lo, lo / self.b_hi)
        corners_hi = np.maximum(hi / self.b_lo, hi / self.b_hi)
        return corners_lo, corners_hi


@dataclass(frozen=True)
class Gains1Dof:
    """Controller gains, each with its paper symbol."""

    lam: float = 4.0
    """lambda of (3), 1/s."""
    phi: float = 0.1
    """Initial boundary-layer thickness Phi (unit of s)."""
    phi_final: float | None = None
    """Target Phi after ``phi_switch_time`` (not in paper); None keeps Phi constant."""
    phi_switch_time: float = 0.0
    """Time at which the Phi target switches to ``phi_final``, s (not in paper)."""
    phi_dot_max: float = 0.5
    """Max |Phi_dot| of the rate limiter (not in paper), unit of Phi per s."""
    moving_layer_gain: bool = True
    """Add ``max(0, -Phi_dot)/beta_min`` to K (not in paper; Slotine & Li sec. 7.2)."""
    K: float | None = None
    """Robustness gain K of (5)/(13); None: the state-dependent bound (module docstring)."""
    eta: float = 0.1
    """Reaching margin eta (Slotine & Li), used by the bound K; unit of s per s."""
    gamma: tuple[float, float] = (2.0, 2.0)
    """Adaptation rates gamma_1, gamma_2 of (10)-(11), (14)-(15)."""
    gamma_b: float = 0.5
    """Adaptation rate gamma_b of (12), (16)."""
    rho: float = 2.0
    """Prediction-to-tracking ratio (not in paper): gamma_p = rho gamma, gamma_pb = rho
    gamma_b, so that the composite laws keep V (9) non-increasing."""


class _Params(NamedTuple):
    """Flat parameter record for the compiled loop (numba accepts named tuples)."""

    a: np.ndarray  # (2,) true a1, a2
    b: float  # true b
    l_lo: np.ndarray  # (1, 2)
    l_hi: np.ndarray  # (1, 2)
    b_inv_lo: float
    b_inv_hi: float
    b_lo: float
    b_hi: float
    ref_amp: np.ndarray
    ref_w: np.ndarray
    ref_p: np.ndarray
    dist_amp: np.ndarray
    dist_w: np.ndarray
    dist_p: np.ndarray
    D: float
    lam: float
    K: float  # < 0: use the state-dependent bound
    eta: float
    moving_layer_gain: bool
    gamma: np.ndarray  # (1, 2)
    gamma_b: float
    rho: float


@njit(cache=True)
def _sum_of_sines(A: np.ndarray, w: np.ndarray, p: np.ndarray, t: float) -> tuple:
    """Value, first and second derivative of a sum of sinusoids at time t."""
    q = 0.0
    q_dot = 0.0
    q_ddot = 0.0
    for k in range(A.shape[0]):
        arg = w[k] * t + p[k]
        q += A[k] * math.sin(arg)
        q_dot += A[k] * w[k] * math.cos(arg)
        q_ddot -= A[k] * w[k] * w[k] * math.sin(arg)
    return q, q_dot, q_ddot


@njit(cache=True)
def _robust_gain(prm: _Params, l_hat: np.ndarray, b_inv_hat: float, Y: np.ndarray, u0: float):
    """State-dependent K with ``beta K >= F + D + eta`` for every plant within the bounds.

    With (13), ``s_dot = b (l - l_hat).Y + (beta - 1) u0 - beta K sat(s/Phi) + d``, where
    ``beta = b b_inv_hat`` and ``u0 = x_ddot_d - lambda x~_dot - f_bar``. F bounds the first
    two terms over the bounds; dividing by ``beta_min = b_lo b_inv_hat`` gives K.
    """
    dl = np.maximum(np.abs(prm.l_hi - l_hat), np.abs(l_hat - prm.l_lo))
    F = prm.b_hi * np.sum(dl * np.abs(Y))
    eps = max(abs(prm.b_hi * b_inv_hat - 1.0), abs(prm.b_lo * b_inv_hat - 1.0))
    F += eps * abs(u0)
    beta_min = prm.b_lo * b_inv_hat
    return (F + prm.D + prm.eta) / beta_min, beta_min


@njit(cache=True)
def _rhs(t: float, z: np.ndarray, phi: float, phi_dot: float, prm: _Params, mode: int):
    """Closed-loop derivative of ``z = [x, x_dot, l1_hat, l2_hat, b_inv_hat]``.

    Returns ``(z_dot, outputs)`` with outputs ``[u, s, K_eff, e_p, d, x_err]``.
    """
    x = z[0:1]
    v = z[1:2]
    l_hat = z[2:4].reshape((1, 2))
    b_inv_hat = z[4:5]
    xd, vd, ad = _sum_of_sines(prm.ref_amp, prm.ref_w, prm.ref_p, t)
    d = _sum_of_sines(prm.dist_amp, prm.dist_w, prm.dist_p, t)[0]
    f_bar = np.zeros(1)
    phi_a = np.full(1, phi)

    x_err, x_err_dot = tracking_error(x, v, np.full(1, xd), np.full(1, vd))
    s = sliding_variable(x_err, x_err_dot, lam=prm.lam)  # (3)
    Y = np.empty((1, 2))
    Y[0, 0] = abs(v[0]) * v[0]
    Y[0, 1] = math.sin(x[0])

    u0 = ad - prm.lam * x_err_dot[0] - f_bar[0]
    if prm.K < 0.0:
        K, beta_min = _robust_gain(prm, l_hat, b_inv_hat[0], Y, u0)
    else:
        K, beta_min = prm.K, prm.b_lo * b_inv_hat[0]
    if prm.moving_layer_gain:
        K = gain_for_moving_layer(K, phi_dot, beta_min=min(beta_min, 1.0))
    # (13): u = -l_hat.Y + b_inv_hat [x_ddot_d - lambda x~_dot - f_bar - K sat(s/Phi)]
    u_r = control_bracket(np.full(1, ad), x_err_dot, f_bar, s, phi=phi_a, K=K, lam=prm.lam)
    u = control_law(l_hat, Y, b_inv_hat, u_r)

    # True plant, (2) with (7).
    acc = prm.a[0] * Y[0, 0] + prm.a[1] * Y[0, 1] + prm.b * u[0] + d
    acc_a = np.full(1, acc)

    s_delta = boundary_layer_distance(s, phi_a)  # (8)
    e_p = prediction_error(l_hat, Y, b_inv_hat, acc_a, f_bar, u)
    l_dot = np.zeros((1, 2))
    b_dot = np.zeros(1)
    if mode == 1:
        l_dot = l_rate_tracking(Y, s_delta, gamma=prm.gamma)  # (10)-(11)
        b_dot = b_inv_rate_tracking(u_r, s_delta, gamma_b=prm.gamma_b)  # (12)
    elif mode == 2:
        l_dot = l_rate_composite(Y, s_delta, e_p, prm.gamma, prm.rho * prm.gamma)  # (14)-(15)
        b_dot = b_inv_rate_composite(
            u_r, s_delta, acc_a, f_bar, e_p, prm.gamma_b, prm.rho * prm.gamma_b
        )  # (16)
    l_dot = project_rate(l_hat, l_dot, prm.l_lo, prm.l_hi)
    b_dot = project_rate(b_inv_hat, b_dot, prm.b_inv_lo, prm.b_inv_hi)

    z_dot = np.empty(5)
    z_dot[0] = v[0]
    z_dot[1] = acc
    z_dot[2] = l_dot[0, 0]
    z_dot[3] = l_dot[0, 1]
    z_dot[4] = b_dot[0]
    out = np.empty(6)
    out[0] = u[0]
    out[1] = s[0]
    out[2] = K
    out[3] = e_p[0]
    out[4] = d
    out[5] = x_err[0]
    return z_dot, out


@njit(cache=True)
def _simulate(
    z0: np.ndarray,
    prm: _Params,
    mode: int,
    n_steps: int,
    dt: float,
    phi0: float,
    phi_final: float,
    phi_switch_time: float,
    phi_dot_max: float,
):
    """Fixed-step RK4 of the closed loop; returns state, outputs, Phi, V per sample."""
    Z = np.empty((n_steps + 1, 5))
    OUT = np.empty((n_steps + 1, 6))
    PHI = np.empty(n_steps + 1)
    V = np.empty(n_steps + 1)
    l_true = (prm.a / prm.b).reshape((1, 2))
    b_arr = np.full(1, prm.b)
    z = z0.copy()
    phi = phi0
    for k in range(n_steps + 1):
        t = k * dt
        target = phi_final if t >= phi_switch_time else phi0
        phi_next, phi_dot = rate_limit_phi(phi, target, phi_dot_max, dt)
        k1, out = _rhs(t, z, phi, phi_dot, prm, mode)
        Z[k] = z
        OUT[k] = out
        PHI[k] = phi
        s_delta = boundary_layer_distance(np.full(1, out[1]), np.full(1, phi))
        V[k] = lyapunov_function(
            s_delta,
            z[2:4].reshape((1, 2)) - l_true,
            prm.gamma,
            b_arr,
            z[4:5] - 1.0 / prm.b,
            np.full(1, prm.gamma_b),
            b_arr,
        )  # (9)
        if k == n_steps:
            break
        h = dt
        k2 = _rhs(t + 0.5 * h, z + 0.5 * h * k1, phi + 0.5 * h * phi_dot, phi_dot, prm, mode)[0]
        k3 = _rhs(t + 0.5 * h, z + 0.5 * h * k2, phi + 0.5 * h * phi_dot, phi_dot, prm, mode)[0]
        k4 = _rhs(t + h, z + h * k3, phi_next, phi_dot, prm, mode)[0]
        z = z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        z[2:4] = clamp(z[2:4], prm.l_lo[0], prm.l_hi[0])
        z[4] = min(max(z[4], prm.b_inv_lo), prm.b_inv_hi)
        phi = phi_next
    return Z, OUT, PHI, V


@dataclass(frozen=True)
class Demo1DofResult:
    """Sampled closed loop of :func:`simulate_1dof`; arrays have one row per sample."""

    adaptation: Adaptation
    t: np.ndarray
    """(N,) time, s."""
    x: np.ndarray
    """(N,) state x."""
    x_dot: np.ndarray
    """(N,) state x_dot."""
    x_d: np.ndarray
    """(N,) reference x_d."""
    x_err: np.ndarray
    """(N,) tracking error x~ = x - x_d."""
    s: np.ndarray
    """(N,) sliding variable (3)."""
    phi: np.ndarray
    """(N,) boundary-layer thickness Phi."""
    lam: float
    """lambda of (3), 1/s."""
    K: np.ndarray
    """(N,) gain K actually applied (with the moving-layer term)."""
    u: np.ndarray
    """(N,) control input (13)."""
    d: np.ndarray
    """(N,) disturbance d."""
    e_p: np.ndarray
    """(N,) input-space prediction error e_p = u_hat - u."""
    estimates: np.ndarray
    """(N, 3) estimates [l1_hat, l2_hat, b_inv_hat]."""
    truth: np.ndarray
    """(3,) true [a1/b, a2/b, 1/b]."""
    V: np.ndarray
    """(N,) Lyapunov function (9) (uses the truth)."""
    names: tuple[str, str, str] = field(default=("a1/b", "a2/b", "1/b"))
    """Names of the estimate columns."""

    def relative_error(self) -> np.ndarray:
        """(N, 3) ``|estimate - truth| / |truth|``."""
        return np.abs(self.estimates - self.truth) / np.abs(self.truth)

    def time_to_within(self, rel_tol: float = 0.05) -> float:
        """First time after which every estimate stays within ``rel_tol`` of the truth.

        ``inf`` if the last sample is still outside.
        """
        outside = ~np.all(self.relative_error() <= rel_tol, axis=1)  # NaN counts as outside
        if outside[-1]:
            return math.inf
        idx = np.nonzero(outside)[0]
        return 0.0 if idx.size == 0 else float(self.t[idx[-1] + 1])

    def entry_index(self) -> int | None:
        """First sample with ``|s| <= Phi``, or None if s never enters the layer."""
        idx = np.nonzero(np.abs(self.s) <= self.phi)[0]
        return int(idx[0]) if idx.size else None


def simulate_1dof(
    *,
    adaptation: Adaptation | str = Adaptation.COMPOSITE,
    dt: float = 1e-3,
    T: float = 20.0,
    seed: int = 0,
    plant: Plant1Dof | None = None,
    model: Model1Dof | None = None,
    gains: Gains1Dof | None = None,
    reference: SumOfSines | None = None,
    disturbance: SumOfSines | None = None,
    disturbance_bound: float = 0.5,
    x0: float = 0.3,
    x_dot0: float = 0.0,
) -> Demo1DofResult:
    """Simulate the 1-DOF plant under the CASC of :mod:`tubefly.control.sliding`.

    Args:
        adaptation: ``"none"``, ``"tracking"`` or ``"composite"`` (:class:`Adaptation`).
        dt: RK4 step, s.
        T: duration, s.
        seed: seeds the random disturbance (unused if ``disturbance`` is given).
        plant: true coefficients (default :class:`Plant1Dof`).
        model: nominal values and bounds known to the controller.
        gains: controller gains (:class:`Gains1Dof`).
        reference: x_d(t); default ``1.0 sin(0.9 t) + 0.5 sin(2.1 t) + 0.25 sin(3.7 t)``.
        disturbance: d(t); default ``random_disturbance(disturbance_bound, seed)``.
        disturbance_bound: D, the bound of |d| known to the controller (used by K).
        x0: initial x.
        x_dot0: initial x_dot.

    Raises:
        ConfigError: unknown mode, non-positive gains or bounds, a true coefficient
            outside the bounds, or a disturbance larger than D.
    """
    try:
        mode = Adaptation(adaptation)
    except ValueError:
        allowed = ", ".join(m.value for m in Adaptation)
        raise ConfigError(f"adaptation: must be one of {allowed} (got {adaptation!r})") from None
    plant = plant or Plant1Dof()
    model = model or Model1Dof()
    gains = gains or Gains1Dof()
    if reference is None:
        reference = SumOfSines((1.0, 0.5, 0.25), (0.9, 2.1, 3.7), (0.0, 0.0, 0.0))
    if disturbance is None:
        disturbance = random_disturbance(disturbance_bound, seed)
    _validate(plant, model, gains, disturbance, disturbance_bound, dt, T)

    l_lo, l_hi = model.l_bounds()
    a = np.array([plant.a1, plant.a2])
    ref_amp, ref_w, ref_p = reference.arrays()
    dist_amp, dist_w, dist_p = disturbance.arrays()
    prm = _Params(
        a=a,
        b=float(plant.b),
        l_lo=l_lo.reshape((1, 2)),
        l_hi=l_hi.reshape((1, 2)),
        b_inv_lo=1.0 / model.b_hi,
        b_inv_hi=1.0 / model.b_lo,
        b_lo=float(model.b_lo),
        b_hi=float(model.b_hi),
        ref_amp=ref_amp,
        ref_w=ref_w,
        ref_p=ref_p,
        dist_amp=dist_amp,
        dist_w=dist_w,
        dist_p=dist_p,
        D=float(disturbance_bound),
        lam=float(gains.lam),
        K=-1.0 if gains.K is None else float(gains.K),
        eta=float(gains.eta),
        moving_layer_gain=bool(gains.moving_layer_gain),
        gamma=np.asarray(gains.gamma, dtype=np.float64).reshape((1, 2)),
        gamma_b=float(gains.gamma_b),
        rho=float(gains.rho),
    )
    l0 = np.clip(np.asarray(model.a_bar) / model.b_bar, l_lo, l_hi)
    b_inv0 = min(max(1.0 / model.b_bar, prm.b_inv_lo), prm.b_inv_hi)
    z0 = np.array([x0, x_dot0, l0[0], l0[1], b_inv0])
    n_steps = round(T / dt)
    phi_final = gains.phi if gains.phi_final is None else gains.phi_final
    Z, OUT, PHI, V = _simulate(
        z0,
        prm,
        _MODE_CODE[mode],
        n_steps,
        float(dt),
        float(gains.phi),
        float(phi_final),
        float(gains.phi_switch_time),
        float(gains.phi_dot_max),
    )
    t = np.arange(n_steps + 1) * dt
    return Demo1DofResult(
        adaptation=mode,
        t=t,
        x=Z[:, 0],
        x_dot=Z[:, 1],
        x_d=Z[:, 0] - OUT[:, 5],
        x_err=OUT[:, 5],
        s=OUT[:, 1],
        phi=PHI,
        lam=float(gains.lam),
        K=OUT[:, 2],
        u=OUT[:, 0],
        d=OUT[:, 4],
        e_p=OUT[:, 3],
        estimates=Z[:, 2:5].copy(),
        truth=np.array([plant.a1 / plant.b, plant.a2 / plant.b, 1.0 / plant.b]),
        V=V,
    )


def _validate(
    plant: Plant1Dof,
    model: Model1Dof,
    gains: Gains1Dof,
    disturbance: SumOfSines,
    D: float,
    dt: float,
    T: float,
) -> None:
    """Refuse settings under which the demo's guarantees do not apply."""
    checks = [
        ("dt", dt > 0.0, dt),
        ("T", T > 0.0, T),
        ("model.b_lo", 0.0 < model.b_lo < model.b_hi, model.b_lo),
        ("plant.b", model.b_lo <= plant.b <= model.b_hi, plant.b),
        ("plant.a1", model.a_lo[0] <= plant.a1 <= model.a_hi[0], plant.a1),
        ("plant.a2", model.a_lo[1] <= plant.a2 <= model.a_hi[1], plant.a2),
        ("gains.lam", gains.lam > 0.0, gains.lam),
        ("gains.phi", gains.phi > 0.0, gains.phi),
        ("gains.phi_final", gains.phi_final is None or gains.phi_final > 0.0, gains.phi_final),
        ("gains.phi_dot_max", gains.phi_dot_max > 0.0, gains.phi_dot_max),
        ("gains.K", gains.K is None or gains.K >= 0.0, gains.K),
        ("gains.eta", gains.eta > 0.0, gains.eta),
        ("gains.gamma", min(gains.gamma) > 0.0, gains.gamma),
        ("gains.gamma_b", gains.gamma_b > 0.0, gains.gamma_b),
        ("gains.rho", gains.rho >= 0.0, gains.rho),
        ("disturbance", disturbance.bound <= D * (1.0 + 1e-12) + 1e-12, disturbance.bound),
    ]
    for name, ok, value in checks:
        if not ok:
            raise ConfigError(f"{name}: out of range or inconsistent with the bounds (got {value})")
