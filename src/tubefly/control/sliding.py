"""Generic sliding-control core of the CASC (composite adaptive sliding controller).

Lopez, Slotine, How, "Robust Collision Avoidance via Sliding Control", ICRA 2018,
Section IV, eqs. (2)-(16). Plant (2) with the linearly parameterised part (7)::

    x_ddot = f_bar(x) + a . Y(x, x_dot) + b u + d,     |d| <= D,  b > 0 unknown

``f_bar`` is the known (nominal) part of f, ``Y`` the regressor of its unknown part,
``a`` its unknown coefficients. The controller estimates ``l = a / b`` (``l_hat``) and
``b^-1`` (``b_inv_hat``).

Every function is a pure, numba-compiled (``@njit(cache=True)``) map from estimates and
signals to a value or a rate, so that a position loop can call it from its own njit code.
Nothing is stored between calls. Shapes:

* per-axis signals (x~, s, Phi, K, u_r, u, s_Delta, e_p): float64 arrays ``(n_axes,)`` or
  scalars (the elementwise functions accept both);
* regressor ``Y`` and estimate ``l_hat``: ``(n_axes, n_params)`` (``n_params`` unknown
  coefficients per axis; the quadrotor drag has ``n_params = 1``);
* ``b_inv_hat``: ``(n_axes,)`` for one estimate per axis, or a scalar shared by all axes.
  For a shared estimate (the quadrotor thrust gain) its rate is the **sum over axes** of the
  per-axis rates returned here, because V (9) then sums ``s_Delta_i^2 / 2`` over the axes.

Sign conventions (derived in ``docs/adaptation_laws.md``; the printed (10)-(12), (14)-(16)
differ, see there): x~ = x - x_d;

* ``l_hat_dot     = +gamma   Y s_Delta``      (tracking, from V (9))
* ``b_inv_hat_dot = -gamma_b u_r s_Delta``    (tracking, u_r = bracket of (13), with -f_bar)
* ``l_hat_dot    += +gamma_p Y e_p``          (prediction, gradient of e_p^2 / 2)
* ``b_inv_hat_dot += -gamma_pb (x_ddot - f_bar) e_p``
* ``e_p = b_inv_hat (x_ddot - f_bar) - l_hat . Y - u``  (predicted minus applied input)

Gains cannot be keyword-only (numba does not support it), but name them at call sites
(``sliding_variable(e, e_dot, lam=2.0)`` works in njit code too). Each docstring gives
the paper symbol of each gain, or says "not in paper".
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numba import njit

#: A float64 array (elementwise functions: any shape) or a Python float.
F: TypeAlias = "np.ndarray | float"
#: A float64 array of the shape given in the docstring.
Arr: TypeAlias = np.ndarray

# --------------------------------------------------------------------------------------
# Sliding variable, saturation, distance to the boundary layer: (3), (5), (8)
# --------------------------------------------------------------------------------------


@njit(cache=True)
def tracking_error(x: F, x_dot: F, x_d: F, x_d_dot: F) -> tuple[F, F]:
    """Tracking errors ``x~ = x - x_d`` and ``x~_dot = x_dot - x_d_dot`` (Sec. IV-A).

    Args: state ``x``, ``x_dot`` and reference ``x_d``, ``x_d_dot``, per axis (m, m/s
    for the quadrotor). Returns ``(x_err, x_err_dot)``.
    """
    return x - x_d, x_dot - x_d_dot


@njit(cache=True)
def sliding_variable(x_err: F, x_err_dot: F, lam: F) -> F:
    """Eq. (3): ``s = x~_dot + lambda x~``.

    ``lam`` is the paper's lambda > 0 (1/s), the bandwidth of the sliding surface.
    """
    return x_err_dot + lam * x_err


@njit(cache=True)
def sat(z: F) -> F:
    """Saturation ``sat(z) = z`` for ``|z| <= 1``, ``sign(z)`` otherwise (Sec. IV-C)."""
    return np.minimum(np.maximum(z, -1.0), 1.0)


@njit(cache=True)
def boundary_layer_distance(s: F, phi: F) -> F:
    """Eq. (8): ``s_Delta = s - Phi sat(s / Phi)``, zero inside the boundary layer.

    ``phi`` is the paper's boundary-layer thickness Phi > 0 (same unit as ``s``).
    ``s_Delta`` is the signed distance of s from the layer ``|s| <= Phi``; it is what
    makes the tracking adaptation laws stop inside the layer (the natural dead zone).
    Computed as ``s - clip(s, -Phi, Phi)``, equal to (8) for Phi > 0 but exactly zero
    inside the layer (no rounding from ``Phi (s / Phi)``).
    """
    return s - np.minimum(np.maximum(s, -phi), phi)


@njit(cache=True)
def tube_half_width(phi: F, lam: F) -> F:
    """Tracking-error bound ``Phi / lambda`` guaranteed while ``|s| <= Phi`` (Sec. IV-C).

    From (3): ``x~_dot = -lambda x~ + s``, so ``|s| <= Phi`` makes ``|x~| <= Phi/lambda``
    invariant and attractive. This is the tube the planner inflates obstacles by.
    """
    return phi / lam


# --------------------------------------------------------------------------------------
# Control law (5) / (13)
# --------------------------------------------------------------------------------------


@njit(cache=True)
def control_bracket(x_ddot_d: F, x_err_dot: F, f_bar: F, s: F, phi: F, K: F, lam: F) -> F:
    """Bracket of (5) and (13): ``u_r = x_ddot_d - lambda x~_dot - f_bar - K sat(s/Phi)``.

    Printed (13) reads ``- lambda x_dot``; it must be ``- lambda x~_dot`` as in (4)-(5)
    (otherwise ``s_dot`` picks up ``-lambda x_d_dot`` and (6) does not hold).

    Args:
        x_ddot_d: reference acceleration, per axis.
        x_err_dot: x~_dot, per axis.
        f_bar: known (nominal) part of f, per axis (gravity for the quadrotor).
        s: sliding variable (3), per axis.
        phi: boundary-layer thickness Phi, per axis or scalar.
        K: robustness gain K (paper symbol), per axis or scalar; with a moving Phi pass
            ``gain_for_moving_layer(K, phi_dot, beta_min)``.
        lam: lambda (paper symbol).

    ``u_r`` is also the regressor of the b^-1 adaptation law (see ``b_inv_rate_tracking``).
    """
    return x_ddot_d - lam * x_err_dot - f_bar - K * sat(s / phi)


@njit(cache=True)
def control_law(l_hat: Arr, Y: Arr, b_inv_hat: F, u_r: Arr) -> Arr:
    """Eq. (13) (CASC): ``u = -l_hat . Y + b_inv_hat u_r``, one input per axis.

    Args:
        l_hat: estimate of a/b, shape ``(n_axes, n_params)``.
        Y: regressor of (7), ``f - f_bar = a . Y``, shape ``(n_axes, n_params)``
            (the paper's ``[g(x_dot), h(x)]``).
        b_inv_hat: estimate of 1/b, shape ``(n_axes,)`` or a shared scalar.
        u_r: bracket of (13), ``control_bracket(...)``, shape ``(n_axes,)``.

    With ``l_hat = 0`` and ``b_inv_hat = b_bar^-1`` this is the boundary-layer law (5).
    Returns u, shape ``(n_axes,)``.
    """
    return -np.sum(l_hat * Y, axis=1) + b_inv_hat * u_r


# --------------------------------------------------------------------------------------
# Uncertainty budget: the K that makes the boundary layer invariant (Sec. IV-C)
# --------------------------------------------------------------------------------------


@njit(cache=True)
def uncertainty_budget(
    Y: Arr, u0: Arr, l_hat: Arr, b_inv_hat: F, a_lo: F, a_hi: F, b_lo: float, b_hi: float
) -> tuple[Arr, F]:
    """Model-error bound F per axis and ``beta_min``, for every plant within the bounds.

    Not in paper (Slotine & Li, Applied Nonlinear Control, sec. 7.1.3, with the adaptive
    parameterisation of Sec. IV-C). With (13) applied to (2)/(7),

        s_dot = (a - b l_hat).Y + (beta - 1) u0 - beta K sat(s/Phi) + d,

    where ``beta = b b_inv_hat`` and ``u0 = x_ddot_d - lambda x~_dot - f_bar`` (the bracket
    of (13) without ``-K sat``). For every ``a`` in ``[a_lo, a_hi]`` and ``b`` in
    ``[b_lo, b_hi]`` (``b_lo > 0``, Assumption 4) the first two terms are bounded by

        F = sum_j max_corners |a_j - b l_hat_j| |Y_j| + max(|b_hi b_inv_hat - 1|,
            |b_lo b_inv_hat - 1|) |u0|,

    (|a - b l| is convex in (a, b), so its maximum over the box is at a corner) and
    ``beta >= beta_min = b_lo b_inv_hat``. The estimates are known to the controller, so F
    is evaluated at the current ones; the truth is only known to lie in the box.

    Args: Y, l_hat ``(n_axes, n_params)``; u0 ``(n_axes,)``; b_inv_hat shared scalar or
    ``(n_axes,)``; a_lo, a_hi: bounds of a, broadcast to l_hat; b_lo, b_hi: bounds of b.
    Returns ``(F (n_axes,), beta_min)``.
    """
    lo = b_lo * l_hat
    hi = b_hi * l_hat
    err = np.maximum(
        np.maximum(np.abs(a_lo - lo), np.abs(a_lo - hi)),
        np.maximum(np.abs(a_hi - lo), np.abs(a_hi - hi)),
    )
    eps = np.maximum(np.abs(b_hi * b_inv_hat - 1.0), np.abs(b_lo * b_inv_hat - 1.0))
    F = np.sum(err * np.abs(Y), axis=1) + eps * np.abs(u0)
    return F, b_lo * b_inv_hat


@njit(cache=True)
def robust_gain(F_bound: Arr, D: F, eta: F, beta_min: F) -> Arr:
    """The budget's K: ``K = (F + D + eta) / beta_min`` (Slotine & Li sec. 7.1.3).

    With ``|d| <= D`` and F, beta_min from :func:`uncertainty_budget`, outside the layer
    ``s_dot sgn(s) <= F + D - beta K <= -eta``: the layer ``|s| <= Phi`` is reached within
    ``(|s(0)| - Phi) / eta`` and then never left (invariant), whatever the adaptation does,
    as long as the estimates stay in their projection bounds. eta (not in paper): the
    reaching margin, m/s^2 for the quadrotor.
    """
    return (F_bound + D + eta) / beta_min


# --------------------------------------------------------------------------------------
# Tracking-error adaptation (10)-(12), derived from V (9)
# --------------------------------------------------------------------------------------


@njit(cache=True)
def l_rate_tracking(Y: Arr, s_delta: Arr, gamma: F) -> Arr:
    """Eqs. (10)-(11), signs derived from V (9): ``l_hat_dot = +gamma Y s_Delta``.

    With (13) applied to (2), ``s_dot = b[(a/b - l_hat).Y + (b_inv_hat - 1/b) u_r]
    - K sat(s/Phi) + d``. In ``V_dot`` the term ``b (l_hat - a/b) . (gamma^-1 l_hat_dot -
    Y s_Delta)`` vanishes only for ``+gamma Y s_Delta``. The printed ``-gamma g s_Delta``
    is this law under the opposite convention x~ = x_d - x (s -> -s); combined with (13),
    which uses x~ = x - x_d, it would make ``V_dot`` positive.

    Args: Y ``(n_axes, n_params)``; s_Delta (8) ``(n_axes,)``; gamma = the paper's
    gamma_1, gamma_2 (> 0), scalar or ``(n_axes, n_params)``. Returns ``(n_axes, n_params)``.
    Zero inside the boundary layer (dead zone), since ``s_Delta = 0`` there.
    """
    return gamma * Y * s_delta.reshape((-1, 1))


@njit(cache=True)
def b_inv_rate_tracking(u_r: Arr, s_delta: Arr, gamma_b: F) -> Arr:
    """Eq. (12), sign derived from V (9): ``b_inv_hat_dot = -gamma_b u_r s_Delta``.

    ``u_r`` is the whole bracket of (13), including ``-f_bar`` (gravity for the
    quadrotor); printed (12) omits it and has the opposite overall sign (see
    ``l_rate_tracking``). In ``V_dot`` the term ``b (b_inv_hat - 1/b)(gamma_b^-1
    b_inv_hat_dot + u_r s_Delta)`` vanishes for this law.

    Args: u_r ``(n_axes,)``; s_Delta ``(n_axes,)``; gamma_b (paper symbol, > 0).
    Returns the per-axis rates ``(n_axes,)``; for a b^-1 shared by all axes, sum them.
    """
    return -gamma_b * u_r * s_delta


# --------------------------------------------------------------------------------------
# Prediction-error adaptation and composite laws (14)-(16)
# --------------------------------------------------------------------------------------


@njit(cache=True)
def prediction_error(l_hat: Arr, Y: Arr, b_inv_hat: F, x_ddot_meas: Arr, f_bar: F, u: Arr) -> Arr:
    """Input-space prediction error ``e_p = u_hat - u`` used by (14)-(16) (not as printed).

    Dividing (2) by b: ``u = b^-1 (x_ddot - f_bar) - (a/b) . Y - b^-1 d``, which is linear
    in the unknowns (a/b, b^-1). The estimates predict the applied input as
    ``u_hat = b_inv_hat (x_ddot_meas - f_bar) - l_hat . Y``, so (for d = 0)
    ``e_p = (b_inv_hat - 1/b)(x_ddot - f_bar) - (l_hat - a/b) . Y``.

    Relation to the paper's ``e_p = x_ddot - x_ddot_p``: with the model's predicted
    acceleration ``x_ddot_p = f_bar + b_hat (u + l_hat . Y)``, ``b_hat = 1/b_inv_hat``,
    this ``e_p`` equals ``b_inv_hat (x_ddot - x_ddot_p)``: the same error, scaled by
    ``b_inv_hat > 0`` so that it is linear in the estimates.

    Args: l_hat, Y ``(n_axes, n_params)``; b_inv_hat ``(n_axes,)`` or scalar; measured
    acceleration x_ddot_meas, f_bar and applied u ``(n_axes,)``. Returns ``(n_axes,)``.
    """
    return b_inv_hat * (x_ddot_meas - f_bar) - np.sum(l_hat * Y, axis=1) - u


@njit(cache=True)
def l_rate_prediction(Y: Arr, e_p: Arr, gamma_p: F) -> Arr:
    """Prediction part of (14)-(15): gradient descent on ``e_p^2 / 2``.

    ``d e_p / d l_hat = -Y``, so ``l_hat_dot = -gamma_p e_p (-Y) = +gamma_p Y e_p``.
    gamma_p is the paper's gamma_{p_i} (> 0), scalar or ``(n_axes, n_params)``.
    Returns ``(n_axes, n_params)``.
    """
    return gamma_p * Y * e_p.reshape((-1, 1))


@njit(cache=True)
def b_inv_rate_prediction(x_ddot_meas: Arr, f_bar: F, e_p: Arr, gamma_pb: F) -> Arr:
    """Prediction part of (16): ``b_inv_hat_dot = -gamma_pb (x_ddot - f_bar) e_p``.

    ``d e_p / d b_inv_hat = x_ddot - f_bar``. The printed regressor ``x_ddot_p`` equals
    ``x_ddot - f_bar`` up to the prediction error itself (once f_bar and l_hat . Y are
    put into the printed ``x_ddot_p = b_hat kappa``). gamma_pb is the paper's gamma_{p_b}.
    Returns per-axis rates ``(n_axes,)``; for a shared b^-1, sum them.
    """
    return -gamma_pb * (x_ddot_meas - f_bar) * e_p


@njit(cache=True)
def l_rate_composite(Y: Arr, s_delta: Arr, e_p: Arr, gamma: F, gamma_p: F) -> Arr:
    """Eqs. (14)-(15), signs derived: ``l_hat_dot = Y (gamma s_Delta + gamma_p e_p)``.

    Sum of ``l_rate_tracking`` and ``l_rate_prediction``. With ``gamma_p = rho gamma`` and
    ``gamma_pb = rho gamma_b`` (one ratio rho > 0, not in paper) and d = 0, V (9) obeys
    ``V_dot <= -K |s_Delta| - rho b e_p^2``.
    """
    return l_rate_tracking(Y, s_delta, gamma) + l_rate_prediction(Y, e_p, gamma_p)


@njit(cache=True)
def b_inv_rate_composite(
    u_r: Arr, s_delta: Arr, x_ddot_meas: Arr, f_bar: F, e_p: Arr, gamma_b: F, gamma_pb: F
) -> Arr:
    """Eq. (16), signs derived: ``-gamma_b u_r s_Delta - gamma_pb (x_ddot - f_bar) e_p``.

    Sum of ``b_inv_rate_tracking`` and ``b_inv_rate_prediction``; per-axis rates.
    """
    return b_inv_rate_tracking(u_r, s_delta, gamma_b) + b_inv_rate_prediction(
        x_ddot_meas, f_bar, e_p, gamma_pb
    )


# --------------------------------------------------------------------------------------
# Lyapunov function (9)
# --------------------------------------------------------------------------------------


@njit(cache=True)
def lyapunov_function(
    s_delta: Arr, l_err: Arr, gamma: Arr, b_l: Arr, b_inv_err: Arr, gamma_b: Arr, b_b: Arr
) -> float:
    """Eq. (9), summed over axes; needs the truth, so it is for analysis and tests only.

    ``V = sum_i s_Delta_i^2/2 + sum_i b_i/2 sum_j l~_ij^2/gamma_ij
    + sum_k b_k/2 b~inv_k^2/gamma_b_k``.

    Args:
        s_delta: (8), ``(n_axes,)``.
        l_err: ``l_hat - a/b``, ``(n_axes, n_params)``.
        gamma: gamma_1, gamma_2, ... ``(n_axes, n_params)``.
        b_l: true b of each axis, ``(n_axes,)``.
        b_inv_err: ``b_inv_hat - 1/b``, ``(m,)`` with m = n_axes (per-axis estimates)
            or 1 (one shared estimate).
        gamma_b: gamma_b, ``(m,)``.
        b_b: true b belonging to each b^-1 estimate, ``(m,)``.
    """
    v = 0.5 * np.sum(s_delta * s_delta)
    v += 0.5 * np.sum(b_l * np.sum(l_err * l_err / gamma, axis=1))
    v += 0.5 * np.sum(b_b * b_inv_err * b_inv_err / gamma_b)
    return v


# --------------------------------------------------------------------------------------
# Projection onto known bounds, explicit Euler step (not in paper)
# --------------------------------------------------------------------------------------


@njit(cache=True)
def project_rate(theta: F, theta_dot: F, lo: F, hi: F) -> F:
    """Projected rate: zero the components of ``theta_dot`` that push out of [lo, hi].

    Not in paper (standard parameter projection, Slotine & Li sec. 8.7 / Ioannou & Sun).
    At ``theta >= hi`` an outward (positive) rate is stopped, at ``theta <= lo`` a negative
    one; inside, the rate is unchanged. If the true value lies in [lo, hi], each stopped
    component would have moved the estimate away from it, so projection can only lower
    V (9): the Lyapunov argument of the unprojected law still holds.
    Use ``lo > 0`` for b_inv_hat (b of known sign). Any shape; lo, hi broadcast.
    """
    out_hi = (theta >= hi) & (theta_dot > 0.0)
    out_lo = (theta <= lo) & (theta_dot < 0.0)
    return np.where(out_hi | out_lo, 0.0 * theta_dot, theta_dot)


@njit(cache=True)
def clamp(theta: F, lo: F, hi: F) -> F:
    """Clamp ``theta`` into [lo, hi] elementwise (not in paper)."""
    return np.minimum(np.maximum(theta, lo), hi)


@njit(cache=True)
def euler_step(theta: F, theta_dot: F, dt: float, lo: F, hi: F) -> F:
    """One explicit Euler step of an estimate with projection (not in paper).

    ``theta_next = clamp(theta + dt * project_rate(theta, theta_dot, lo, hi), lo, hi)``,
    so the estimate never leaves [lo, hi] whatever the step (dt in s).
    """
    return clamp(theta + dt * project_rate(theta, theta_dot, lo, hi), lo, hi)


# --------------------------------------------------------------------------------------
# Time-varying boundary layer (Slotine & Li, Applied Nonlinear Control, sec. 7.2)
# --------------------------------------------------------------------------------------


@njit(cache=True)
def rate_limit_phi(phi: F, phi_target: F, phi_dot_max: F, dt: float) -> tuple[F, F]:
    """Move Phi toward ``phi_target`` with ``|Phi_dot| <= phi_dot_max`` (not in paper).

    Args: current Phi, target Phi (e.g. from the obstacle-count law of Fig. 3b), max rate
    (unit of Phi per s, > 0), step dt (s). Returns ``(phi_next, phi_dot)``, with
    ``phi_dot = (phi_next - phi) / dt`` constant over the step (Phi is piecewise linear).
    """
    step = np.minimum(np.maximum(phi_target - phi, -phi_dot_max * dt), phi_dot_max * dt)
    return phi + step, step / dt


@njit(cache=True)
def gain_for_moving_layer(K: F, phi_dot: F, beta_min: F) -> F:
    """K to use with a moving Phi: ``K_eff = K + max(0, -Phi_dot) / beta_min``.

    Not in paper; Slotine & Li, Applied Nonlinear Control, sec. 7.2. The layer
    ``|s| <= Phi(t)`` stays attractive and invariant if, outside it,
    ``d|s|/dt <= Phi_dot - eta``. There ``s_dot sgn(s) <= F + D - beta K_eff`` with
    ``beta = b b_inv_hat >= beta_min`` and F the bound of the model error, so it suffices
    that ``beta K_eff >= F + D + eta - Phi_dot``. Given K with ``beta_min K >= F + D + eta``
    (the constant-Phi condition), this K_eff meets it. Gain is added only while Phi
    shrinks; while Phi grows the admissible reduction ``-Phi_dot`` is not taken, so the
    margin is kept and ``K_eff >= K > 0`` (the feedback never changes sign).

    ``beta_min`` (not in paper) is a lower bound of ``b b_inv_hat`` with
    ``0 < beta_min <= 1`` (1 if b is known; cap a larger bound at 1). Then also, for the
    adaptive laws, ``d(s_Delta^2/2)/dt = s_Delta (s_dot - Phi_dot sgn(s))`` outside the
    layer gives ``V_dot <= -(K - D)|s_Delta|`` for V (9) with a moving Phi.
    """
    return K + np.maximum(0.0, -phi_dot) / beta_min
