"""R-TIP motion primitives: closed-form, per-axis, jerk- and acceleration-limited.

Lopez & How, "Aggressive 3-D collision avoidance for high-speed navigation" (ICRA 2017),
the Relaxed-constraint Triple Integrator Planner (R-TIP) that Lopez, Slotine, How (ICRA
2018, Sec. VII-A) fly as their local planner. The facts used here are those of
``RTIP.md`` ("The primitive"): each axis changes its velocity from ``(v0, a0)`` to
``(v_f, 0)`` on its own, in closed form, in at most three constant-jerk phases (so the
position is a cubic in time on each phase), and coasts at ``v_f`` afterwards; the three
axes are **not** time-synchronised (the relaxation).

Profile of one axis (all SI: m, m/s, m/s^2, m/s^3, s; world frame W)
----------------------------------------------------------------------
With ``j`` the jerk magnitude and ``dv = v_f - v0``:

- ``dv_ramp = a0 |a0| / (2 j)`` is the velocity change of ramping ``a0`` straight to 0.
- ``sigma = sign(dv - dv_ramp)`` is the side the acceleration must go to (RTIP.md writes
  ``sign(v_f - v0)``; the two agree unless ``a0`` alone would overshoot ``v_f``, where
  only ``sigma`` gives a valid profile, so ``sigma`` is used).
- Two phases (jerk ``+sigma j`` then ``-sigma j``) peak at
  ``a_p = sigma sqrt(sigma j dv + a0^2 / 2)``; from the constant-jerk identity
  ``Delta v = (a_end^2 - a_start^2) / (2 J)`` summed over both phases.
- If ``|a_p| > a_max``: three phases, the middle one coasting at ``a_p = sigma a_max``
  for ``(dv - dv_1 - dv_3) / a_p``.
- One phase: the degenerate case ``dv = dv_ramp`` (RTIP.md's "the current acceleration
  alone carries the axis to v_f"), where the first phase has zero length. It comes out of
  the same formula, exactly, so no tolerance is needed to detect it.
- An ``|a0| > a_max`` (never produced by these primitives, only if a caller passes one)
  is first ramped back to ``a_max`` at ``j``; the profile then stays within the limits.

RTIP.md: "a softer j, 5 m/s^3, when |v_f - v0| is small relative to v_max". It gives no
threshold; :func:`solve_velocity_change` uses ``j_soft`` when ``|dv| <= soft_dv`` **and**
``|a0| <= sqrt(j_soft |dv|)`` (assumed: the second condition keeps the softer jerk from
overshooting when a large ``a0`` is left over from a previous primitive; without it a
small ``dv`` with ``a0 = 8 m/s^2`` would ramp for 1.6 s and overshoot by 6 m/s).

Representation
--------------
A profile is a sequence of constant-jerk **segments**: start times (relative, s), the
state ``(p, v, a)`` at each start, and the jerk of each; the last segment has zero jerk
and lasts forever (the coast). Arrays have shape ``(..., S)`` for S segments, so one
array holds one axis, three axes ``(3, S)`` or a batch of candidates ``(n, 3, S)``.
Snap is zero everywhere except at the segment joins (jerk is piecewise constant).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from tubefly.arrays import copy_into

# ----------------------------------------------------------------------------- solver


@dataclass(frozen=True, slots=True)
class AxisLimits:
    """Limits of one velocity change (the same on each axis: R-TIP's relaxed constraints).

    Attributes:
        j_max: jerk magnitude, m/s^3 (RTIP.md: 10).
        a_max: acceleration magnitude, m/s^2 (RTIP.md: 8).
        j_soft: the softer jerk for small velocity changes, m/s^3 (RTIP.md: 5); ``None``
            to always use ``j_max``.
        soft_dv: ``|v_f - v0|`` at or below which ``j_soft`` is used, m/s (assumed; the
            planner passes ``0.2 v_max``).
    """

    j_max: float
    a_max: float
    j_soft: float | None = None
    soft_dv: float = 0.0


@njit(cache=True)
def _solve_axis(
    v0: float, a0: float, vf: float, j_max: float, a_max: float, j_soft: float, soft_dv: float
) -> tuple[float, float, float, float, float]:
    """Closed form of one axis: ``(t1, t2, t3, j1, j3)`` (s, m/s^3; phase 2 has no jerk).

    ``j_soft <= 0`` disables the softer jerk. See the module docstring for the formulas.
    """
    dv = vf - v0
    j = j_max
    if (
        j_soft > 0.0
        and soft_dv > 0.0
        and abs(dv) <= soft_dv
        and abs(a0) <= math.sqrt(j_soft * abs(dv))
    ):
        j = j_soft
    dv_ramp = a0 * abs(a0) / (2.0 * j)
    sigma = 1.0 if dv - dv_ramp >= 0.0 else -1.0
    # two-phase peak acceleration (non-negative radicand analytically; clip rounding)
    a_p = sigma * math.sqrt(max(sigma * j * dv + 0.5 * a0 * a0, 0.0))
    three = abs(a_p) > a_max
    if three:
        a_p = sigma * a_max
    j1 = j if a_p >= a0 else -j
    t1 = abs(a_p - a0) / j
    t3 = abs(a_p) / j
    j3 = -j if a_p > 0.0 else j
    t2 = 0.0
    if three:
        dv1 = a0 * t1 + 0.5 * j1 * t1 * t1
        dv3 = a_p * abs(a_p) / (2.0 * j)
        t2 = max((dv - dv1 - dv3) / a_p, 0.0)
    if t1 <= 0.0:
        j1 = 0.0
    if t3 <= 0.0:
        j3 = 0.0
    return t1, t2, t3, j1, j3


@njit(cache=True)
def _solve_batch(
    v0: np.ndarray,
    a0: np.ndarray,
    vf: np.ndarray,
    j_max: float,
    a_max: float,
    j_soft: float,
    soft_dv: float,
    durations: np.ndarray,
    jerks: np.ndarray,
) -> None:
    for k in range(v0.shape[0]):
        t1, t2, t3, j1, j3 = _solve_axis(v0[k], a0[k], vf[k], j_max, a_max, j_soft, soft_dv)
        durations[k, 0], durations[k, 1], durations[k, 2] = t1, t2, t3
        jerks[k, 0], jerks[k, 1], jerks[k, 2] = j1, 0.0, j3


def solve_velocity_change(
    v0: np.ndarray | float,
    a0: np.ndarray | float,
    vf: np.ndarray | float,
    *,
    limits: AxisLimits,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form phases of the change from ``(v0, a0)`` to ``(vf, 0)``, per axis.

    Args:
        v0: initial velocity, m/s, any shape (broadcast with ``a0`` and ``vf``).
        a0: initial acceleration, m/s^2.
        vf: terminal velocity, m/s.
        limits: jerk and acceleration limits.

    Returns:
        ``(durations, jerks)``, each of shape ``broadcast + (3,)``: the three phases'
        lengths (s, >= 0; zero-length phases are simply skipped) and constant jerks
        (m/s^3, 0 on the middle phase and on zero-length ones). After them the axis
        coasts at ``vf`` with zero acceleration.
    """
    v0, a0, vf = np.broadcast_arrays(
        np.asarray(v0, dtype=float), np.asarray(a0, dtype=float), np.asarray(vf, dtype=float)
    )
    shape = v0.shape
    m = int(np.prod(shape))
    durations, jerks = np.empty((m, 3)), np.empty((m, 3))
    j_soft = -1.0 if limits.j_soft is None else float(limits.j_soft)
    _solve_batch(
        np.array(v0, dtype=float).reshape(m),
        np.array(a0, dtype=float).reshape(m),
        np.array(vf, dtype=float).reshape(m),
        float(limits.j_max),
        float(limits.a_max),
        j_soft,
        float(limits.soft_dv),
        durations,
        jerks,
    )
    return durations.reshape((*shape, 3)), jerks.reshape((*shape, 3))


def phase_count(durations: np.ndarray, tol_s: float = 1e-9) -> np.ndarray:
    """Number of phases longer than ``tol_s`` (s), per axis: 0 (already there) to 3."""
    return np.sum(np.asarray(durations) > tol_s, axis=-1)


# ------------------------------------------------------------------------- segments


@dataclass(frozen=True, slots=True)
class Segments:
    """Piecewise-constant-jerk profiles, one per leading index.

    Attributes (all of shape ``(..., S)``, world frame W):
        t: segment start times, s, relative to the profile's origin; non-decreasing,
            ``t[..., 0] == 0``; the last segment lasts forever.
        p: position at each segment start, m.
        v: velocity at each segment start, m/s.
        a: acceleration at each segment start, m/s^2.
        j: jerk on each segment, m/s^3 (0 on the last).
    """

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray

    @property
    def duration(self) -> np.ndarray:
        """Start of the final coast (end of the last phase), s, shape ``(...)``."""
        return self.t[..., -1]

    def translated(self, delta_m: np.ndarray) -> Segments:
        """The same profiles shifted in position by ``delta_m`` (shape ``(...)``), m."""
        return Segments(self.t, self.p + np.asarray(delta_m)[..., None], self.v, self.a, self.j)

    def expand(self, axis: int) -> Segments:
        """Insert a broadcast axis into the leading shape (for time grids)."""
        ax = axis if axis >= 0 else axis - 1
        return Segments(*(np.expand_dims(x, ax) for x in (self.t, self.p, self.v, self.a, self.j)))

    def evaluate(self, t_rel: np.ndarray | float) -> tuple[np.ndarray, ...]:
        """Position, velocity, acceleration and jerk at relative times ``t_rel`` (s).

        ``t_rel`` broadcasts against the leading shape ``(...)``. Times before 0 give the
        initial state (zero jerk). Exact: the sum of the closed-form cubic increments of
        the completed segments and of the current one.
        """
        t = np.asarray(t_rel, dtype=float)[..., None]
        end = np.concatenate([self.t[..., 1:], np.full((*self.t.shape[:-1], 1), np.inf)], -1)
        tau = np.clip(t - self.t, 0.0, end - self.t)
        tau2 = tau * tau
        p = self.p[..., 0] + np.sum(
            self.v * tau + 0.5 * self.a * tau2 + self.j * tau2 * tau / 6.0, -1
        )
        v = self.v[..., 0] + np.sum(self.a * tau + 0.5 * self.j * tau2, -1)
        a = self.a[..., 0] + np.sum(self.j * tau, -1)
        active = (t >= self.t) & (t < end)
        jerk = np.sum(np.where(active, self.j, 0.0), -1)
        return p, v, a, jerk

    def speed_bound(self) -> np.ndarray:
        """Upper bound of ``|v|`` over all times, per axis (shape ``(...)``), m/s.

        The extremes of a velocity that is piecewise quadratic in time lie at segment
        starts or where the acceleration crosses zero inside a segment; all of them are
        evaluated.
        """
        v_abs = np.abs(self.v)
        dur = np.diff(self.t, axis=-1)
        jj = self.j[..., :-1]
        safe_j = np.where(jj == 0.0, 1.0, jj)
        tau = -self.a[..., :-1] / safe_j
        inside = (jj != 0.0) & (tau > 0.0) & (tau < dur)
        v_star = self.v[..., :-1] + 0.5 * self.a[..., :-1] * tau
        interior = np.where(inside, np.abs(v_star), 0.0)
        return np.maximum(v_abs.max(-1), interior.max(-1, initial=0.0))

    def accel_bound(self) -> np.ndarray:
        """Upper bound of ``|a|`` over all times, per axis (shape ``(...)``), m/s^2.

        The acceleration is piecewise linear in time: its extremes lie at segment starts.
        """
        return np.abs(self.a).max(-1)


@njit(cache=True)
def _advance(p: float, v: float, a: float, d: float, jk: float) -> tuple[float, float, float]:
    """State ``(p, v, a)`` after ``d`` s at constant jerk ``jk`` (the cubic's increments)."""
    return (
        p + v * d + 0.5 * a * d * d + jk * d * d * d / 6.0,
        v + a * d + 0.5 * jk * d * d,
        a + jk * d,
    )


@njit(cache=True)
def _integrate_batch(
    p0: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    durations: np.ndarray,
    jerks: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
) -> None:
    n_ph = durations.shape[1]
    for r in range(p0.shape[0]):
        t[r, 0], p[r, 0], v[r, 0], a[r, 0] = 0.0, p0[r], v0[r], a0[r]
        for k in range(n_ph):
            d, jk = durations[r, k], jerks[r, k]
            j[r, k] = jk
            t[r, k + 1] = t[r, k] + d
            p[r, k + 1], v[r, k + 1], a[r, k + 1] = _advance(p[r, k], v[r, k], a[r, k], d, jk)
        j[r, n_ph] = 0.0
        if abs(a[r, n_ph]) < 1e-9:
            a[r, n_ph] = 0.0


@njit(cache=True)
def stop_distance_nb(u0: float, a0: float, j_max: float, a_max: float) -> float:
    """Distance to rest from speed ``u0`` (m/s) and acceleration ``a0`` (m/s^2), m.

    The final position of R-TIP's velocity change to ``(0, 0)`` at ``j_max`` and
    ``a_max`` (no softer jerk), from 0: the compiled twin of
    ``velocity_change_segments(0, u0, a0, 0, limits=...).p[-1]``, the same operations in
    the same order (the collision check's backups call it per grid point).
    """
    t1, t2, t3, j1, j3 = _solve_axis(u0, a0, 0.0, j_max, a_max, -1.0, 0.0)
    p, v, a = _advance(0.0, u0, a0, t1, j1)
    p, v, a = _advance(p, v, a, t2, 0.0)
    p, v, a = _advance(p, v, a, t3, j3)
    return p


def integrate_phases(
    p0: np.ndarray | float,
    v0: np.ndarray | float,
    a0: np.ndarray | float,
    durations: np.ndarray,
    jerks: np.ndarray,
) -> Segments:
    """Segments of the profile that starts at ``(p0, v0, a0)`` and applies the phases.

    ``durations`` and ``jerks`` have shape ``(..., P)`` (s, m/s^3); ``p0, v0, a0`` shape
    ``(...)``. The result has ``S = P + 1`` segments, the last a zero-jerk coast; a final
    acceleration below 1e-9 m/s^2 (rounding) is set to exactly zero.
    """
    durations = np.asarray(durations, dtype=float)
    jerks = np.asarray(jerks, dtype=float)
    lead = durations.shape[:-1]
    n_ph = durations.shape[-1]
    m = int(np.prod(lead))
    p0, v0, a0 = (
        np.array(np.broadcast_to(np.asarray(x, dtype=float), lead)).reshape(m) for x in (p0, v0, a0)
    )
    out = [np.empty((m, n_ph + 1)) for _ in range(5)]
    _integrate_batch(
        p0,
        v0,
        a0,
        np.array(durations).reshape(m, n_ph),
        np.array(jerks).reshape(m, n_ph),
        *out,
    )
    return Segments(*(x.reshape((*lead, n_ph + 1)) for x in out))


@njit(cache=True)
def evaluate_segments_scalar(
    t_rel: float,
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
) -> np.ndarray:
    """``(4, 3)`` array of p, v, a, jerk of a 3-axis profile at one relative time (s).

    The compiled twin of :meth:`Segments.evaluate` for arrays of shape ``(3, S)``, for
    the 500 Hz reference (tests check that both agree).
    """
    out = np.zeros((4, 3))
    _evaluate_into(t_rel, t, p, v, a, j, out.reshape(1, 12), 0)
    return out


@njit(cache=True, inline="always")
def _evaluate_into(
    t_rel: float,
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    out: np.ndarray,
    row: int,
) -> None:
    """:func:`evaluate_segments_scalar` into ``out[row, 0:12]`` (p, v, a, jerk; 3 each)."""
    n_seg = t.shape[1]
    for i in range(3):
        k = 0
        while k + 1 < n_seg and t_rel >= t[i, k + 1]:
            k += 1
        tau = t_rel - t[i, k]
        if tau < 0.0:
            tau = 0.0
        jk = j[i, k] if t_rel >= t[i, k] else 0.0
        out[row, i] = p[i, k] + v[i, k] * tau + 0.5 * a[i, k] * tau * tau + jk * tau**3 / 6.0
        out[row, 3 + i] = v[i, k] + a[i, k] * tau + 0.5 * jk * tau * tau
        out[row, 6 + i] = a[i, k] + jk * tau
        out[row, 9 + i] = jk


@njit(cache=True)
def evaluate_segments_rows(
    t_rel: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    out: np.ndarray,
    first: int,
) -> None:
    """:func:`evaluate_segments_scalar` at each of ``t_rel`` (s), into rows ``first`` on.

    Row ``first + r`` of ``out`` gets p, v, a, jerk (3 each, columns 0-11) at
    ``t_rel[r]``: the reference table of a control window in one call.
    """
    for r in range(t_rel.shape[0]):
        _evaluate_into(t_rel[r], t, p, v, a, j, out, first + r)


@njit(cache=True)
def positions_speeds_at(
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    cand: np.ndarray,
    t_rel: np.ndarray,
) -> np.ndarray:
    """Positions and speeds of batch members ``cand`` (m,) at relative times ``t_rel`` (s).

    The segment arrays have shape ``(n, 3, S)`` (a candidate batch). Returns (m, 4):
    x, y, z (m, W) and |v| (m/s). Compiled: the collision check evaluates thousands of
    such points per cycle.
    """
    m = cand.shape[0]
    out = np.empty((m, 4))
    for r in range(m):
        position_speed_into(t, p, v, a, j, cand[r], t_rel[r], out, r)
    return out


@njit(cache=True, inline="always")
def position_speed_into(
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    c: int,
    tr: float,
    out: np.ndarray,
    row: int,
) -> None:
    """x, y, z (m) and |v| (m/s) of batch member c at relative time tr into ``out[row]``."""
    speed2 = 0.0
    for i in range(3):
        out[row, i], vi = _axis_at(t, p, v, a, j, c, i, tr)
        speed2 += vi * vi
    out[row, 3] = math.sqrt(speed2)


@njit(cache=True)
def _axis_at(
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    c: int,
    i: int,
    tr: float,
) -> tuple[float, float]:
    """Position (m) and velocity (m/s) of axis i of batch member c at relative time tr."""
    n_seg = t.shape[2]
    k = 0
    while k + 1 < n_seg and tr >= t[c, i, k + 1]:
        k += 1
    tau = tr - t[c, i, k]
    if tau < 0.0:
        tau = 0.0
    ak, jk = a[c, i, k], j[c, i, k]
    pos = p[c, i, k] + v[c, i, k] * tau + 0.5 * ak * tau * tau + jk * tau**3 / 6.0
    return pos, v[c, i, k] + ak * tau + 0.5 * jk * tau * tau


@njit(cache=True)
def positions_at(
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    cand: np.ndarray,
    t_rel: np.ndarray,
) -> np.ndarray:
    """Positions (m, 3), m, W, of batch members ``cand`` at relative times ``t_rel`` (s)."""
    return positions_speeds_at(t, p, v, a, j, cand, t_rel)[:, :3].copy()


# ------------------------------------------------------------------------ primitives


def velocity_change_segments(
    p0: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    vf: np.ndarray,
    *,
    limits: AxisLimits,
) -> Segments:
    """Segments (shape ``broadcast + (4,)``) of R-TIP's per-axis velocity change.

    Three phases then the coast at ``vf``; shapes broadcast, e.g. a start state ``(3,)``
    against terminal velocities ``(n, 3)`` of n candidates gives a batch ``(n, 3, 4)``.
    """
    arrays = [np.asarray(x, dtype=np.float64) for x in (p0, v0, a0, vf)]
    shape = np.broadcast_shapes(*(x.shape for x in arrays))
    if all(x.shape == shape[len(shape) - x.ndim :] for x in arrays):
        # each input repeats along the leading axes (a start state against a batch of
        # terminal velocities): the compiled kernel indexes it modulo its size
        m = math.prod(shape)
        j_soft = -1.0 if limits.j_soft is None else float(limits.j_soft)
        flat = [np.ascontiguousarray(x).reshape(-1) for x in arrays]
        out = velocity_change_flat(
            *flat, m, float(limits.j_max), float(limits.a_max), j_soft, float(limits.soft_dv)
        )
        return Segments(*(x.reshape((*shape, 4)) for x in out))
    p0, v0, a0, vf = np.broadcast_arrays(*arrays)
    durations, jerks = solve_velocity_change(v0, a0, vf, limits=limits)
    return integrate_phases(p0, v0, a0, durations, jerks)


@njit(cache=True)
def velocity_change_flat(
    p0: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    vf: np.ndarray,
    m: int,
    j_max: float,
    a_max: float,
    j_soft: float,
    soft_dv: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`velocity_change_segments` of m axes, inputs indexed modulo their size.

    The operations of :func:`solve_velocity_change` then :func:`integrate_phases`, in
    the same order: ``(t, p, v, a, j)``, each (m, 4).
    """
    t = np.empty((m, 4))
    p = np.empty((m, 4))
    v = np.empty((m, 4))
    a = np.empty((m, 4))
    j = np.empty((m, 4))
    for r in range(m):
        pr, vr, ar = p0[r % p0.size], v0[r % v0.size], a0[r % a0.size]
        t1, t2, t3, j1, j3 = _solve_axis(vr, ar, vf[r % vf.size], j_max, a_max, j_soft, soft_dv)
        t[r, 0], p[r, 0], v[r, 0], a[r, 0] = 0.0, pr, vr, ar
        k = 0
        for d, jk in ((t1, j1), (t2, 0.0), (t3, j3)):
            j[r, k] = jk
            t[r, k + 1] = t[r, k] + d
            p[r, k + 1], v[r, k + 1], a[r, k + 1] = _advance(p[r, k], v[r, k], a[r, k], d, jk)
            k += 1
        j[r, 3] = 0.0
        if abs(a[r, 3]) < 1e-9:
            a[r, 3] = 0.0
    return t, p, v, a, j


def rest_to_rest_phases(
    distance_m: float, *, speed_mps: float, j_max: float, a_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """Phases ``(durations (7,), jerks (7,))`` of a jerk-limited rest-to-rest move.

    Accelerate from rest to the cruise speed (R-TIP's velocity change), coast, decelerate
    to rest, covering ``distance_m`` (signed, m). A symmetric S-curve from rest has mean
    velocity ``v_c / 2``, so each half covers ``v_c T(v_c) / 2`` with ``T = 2 sqrt(v_c/j)``
    (two phases) or ``v_c / a + a / j`` (three); if the two halves are longer than the
    move, the cruise speed ``v_c`` is lowered to the value that makes them fit (closed
    form in both regimes). Used for the take-off climb.
    """
    sign = 1.0 if distance_m >= 0.0 else -1.0
    half = 0.5 * abs(distance_m)
    if half == 0.0:
        return np.zeros(7), np.zeros(7)
    vc = speed_mps

    def half_distance(v: float) -> float:
        t_acc = 2.0 * math.sqrt(v / j_max) if v <= a_max**2 / j_max else v / a_max + a_max / j_max
        return 0.5 * v * t_acc

    if half_distance(vc) > half:
        v_knee = a_max**2 / j_max
        if half_distance(v_knee) >= half:
            vc = (half * half * j_max) ** (1.0 / 3.0)  # half = v sqrt(v / j)
        else:  # half = v^2 / (2 a) + v a / (2 j)
            b = a_max / j_max
            vc = 0.5 * (-b + math.sqrt(b * b + 8.0 * half / a_max)) * a_max
    lim = AxisLimits(j_max=j_max, a_max=a_max)
    d_up, j_up = solve_velocity_change(0.0, 0.0, sign * vc, limits=lim)
    d_dn, j_dn = solve_velocity_change(sign * vc, 0.0, 0.0, limits=lim)
    coast = max(abs(distance_m) - 2.0 * half_distance(vc), 0.0) / vc
    durations = np.concatenate([d_up, [coast], d_dn])
    jerks = np.concatenate([j_up, [0.0], j_dn])
    return durations, jerks


@dataclass(frozen=True, slots=True)
class Primitive:
    """A 3-axis primitive: three independent per-axis profiles from one start state.

    Attributes:
        t0_s: absolute start time, s (simulation clock).
        segments: per-axis profiles, arrays of shape ``(3, S)``, times relative to
            ``t0_s``, positions in W.
        kind: what it is for: ``"cruise"`` (velocity change toward ``direction``),
            ``"stop"`` (emergency or goal stop), ``"takeoff"``, ``"hold"``.
        direction: unit terminal-velocity direction in W (zeros for stop, take-off, hold).
    """

    t0_s: float
    segments: Segments
    kind: str = "cruise"
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))

    # ------------------------------------------------------------- constructors
    @classmethod
    def velocity_change(
        cls,
        t0_s: float,
        p0: np.ndarray,
        v0: np.ndarray,
        a0: np.ndarray,
        vf: np.ndarray,
        *,
        limits: AxisLimits,
    ) -> Primitive:
        """R-TIP's primitive: each axis from ``(v0, a0)`` to ``(vf, 0)``, then coast.

        ``p0`` m, ``v0`` m/s, ``a0`` m/s^2, ``vf`` m/s, all (3,) in W.
        """
        vf = np.asarray(vf, dtype=float)
        n = float(np.linalg.norm(vf))
        direction = vf / n if n > 0.0 else np.zeros(3)
        seg = velocity_change_segments(p0, v0, a0, vf, limits=limits)
        return cls(float(t0_s), seg, "cruise", direction)

    @classmethod
    def stop(
        cls,
        t0_s: float,
        p0: np.ndarray,
        v0: np.ndarray,
        a0: np.ndarray,
        *,
        a_stop: float,
        j_max: float,
    ) -> Primitive:
        """Stop per axis: each axis to zero velocity at ``a_stop`` (m/s^2), jerk ``j_max``.

        RTIP.md's emergency stop. Per axis, like every R-TIP primitive (so each axis may
        use up to ``a_stop``, and the path curves slightly when the axes stop at
        different times); not along the velocity direction, which would need per-axis
        limits scaled by ``|v_i|/|v|`` and would leave an axis with little velocity but
        some acceleration almost unable to cancel it. The planner uses it for the goal
        stop and at rest; its emergency stops follow a checked path (:class:`PathStop`).
        """
        seg = velocity_change_segments(
            p0, v0, a0, np.zeros(3), limits=AxisLimits(j_max=j_max, a_max=a_stop)
        )
        return cls(float(t0_s), seg, "stop", np.zeros(3))

    @classmethod
    def takeoff(
        cls,
        t0_s: float,
        p0: np.ndarray,
        altitude_m: float,
        *,
        wait_s: float,
        speed_mps: float,
        j_max: float,
        a_max: float,
    ) -> Primitive:
        """Wait ``wait_s`` (s) at ``p0``, then climb vertically to z = ``altitude_m`` (m).

        The climb is a jerk-limited rest-to-rest S-curve (:func:`rest_to_rest_phases`)
        at up to ``speed_mps``; x and y hold still.
        """
        p0 = np.asarray(p0, dtype=float)
        dz, jz = rest_to_rest_phases(
            altitude_m - p0[2], speed_mps=speed_mps, j_max=j_max, a_max=a_max
        )
        durations = np.zeros((3, 8))
        jerks = np.zeros((3, 8))
        durations[:, 0] = wait_s
        durations[2, 1:] = dz
        jerks[2, 1:] = jz
        seg = integrate_phases(p0, np.zeros(3), np.zeros(3), durations, jerks)
        return cls(float(t0_s), seg, "takeoff", np.zeros(3))

    @classmethod
    def hold(cls, t0_s: float, p0: np.ndarray) -> Primitive:
        """Stay at ``p0`` (m, W) with zero velocity and acceleration."""
        seg = integrate_phases(
            np.asarray(p0, dtype=float),
            np.zeros(3),
            np.zeros(3),
            np.zeros((3, 1)),
            np.zeros((3, 1)),
        )
        return cls(float(t0_s), seg, "hold", np.zeros(3))

    # --------------------------------------------------------------- evaluation
    @property
    def end_s(self) -> float:
        """Absolute time after which every axis coasts (or rests), s."""
        return self.t0_s + float(self.segments.duration.max())

    def evaluate(self, t_s: np.ndarray | float) -> tuple[np.ndarray, ...]:
        """p, v, a, jerk at absolute time(s) ``t_s``: arrays of shape ``t.shape + (3,)``."""
        t = np.asarray(t_s, dtype=float) - self.t0_s
        return self.segments.evaluate(t[..., None])

    def state(self, t_s: float) -> np.ndarray:
        """``(4, 3)``: position m, velocity m/s, acceleration m/s^2, jerk m/s^3 at t (s).

        Compiled scalar path (:func:`evaluate_segments_scalar`).
        """
        s = self.segments
        return evaluate_segments_scalar(float(t_s) - self.t0_s, s.t, s.p, s.v, s.a, s.j)

    def translated(self, delta_m: np.ndarray) -> Primitive:
        """The same primitive shifted by ``delta_m`` ((3,) m, W)."""
        return Primitive(self.t0_s, self.segments.translated(delta_m), self.kind, self.direction)


def stopping_distance_along(
    speed_mps: float, accel_mps2: float = 0.0, *, a_stop: float, j_max: float
) -> float:
    """Distance to rest from ``speed_mps`` and tangential ``accel_mps2``, jerk-limited, m.

    The final position of :func:`solve_velocity_change` from ``(v, a)`` to ``(0, 0)``.
    From ``(v, 0)`` it is ``v T / 2`` (mean speed ``v / 2`` over the symmetric S-curve of
    length ``T = 2 sqrt(v / j)``, or ``v / a + a / j`` in three phases).
    """
    return float(stop_distance_nb(float(speed_mps), float(accel_mps2), float(j_max), float(a_stop)))


@njit(cache=True)
def linspace_np(start: float, stop: float, num: int) -> np.ndarray:
    """``np.linspace(start, stop, num)``, compiled with numpy's operations in its order.

    ``k * step + start`` with ``step = (stop - start) / (num - 1)`` (``k / div * delta``
    when the step underflows to 0), the last point set to ``stop``; numba's own
    linspace rounds differently, and the arc-length table must not.
    """
    y = np.empty(num)
    div = num - 1
    delta = stop - start
    if div > 0:
        step = delta / div
        for k in range(num):
            y[k] = (k / div) * delta if step == 0.0 else k * step
    else:
        for k in range(num):
            y[k] = k * delta
    for k in range(num):
        y[k] += start
    if num > 1:
        y[num - 1] = stop
    return y


@njit(cache=True)
def sum_np(x: np.ndarray) -> float:
    """``np.sum(x)`` of a 1-D float array of at most 128 values, compiled in numpy's order.

    numpy's pairwise summation, added to the identity 0.0: fewer than 8 values in order
    (from -0.0), up to 128 in eight interleaved partial sums combined as a tree, then the
    rest in order; a plain loop rounds differently. (numpy splits longer arrays in
    halves, recursively: not compiled here, as numba's cache does not load recursive
    kernels.)
    """
    n = x.shape[0]
    if n > 128:
        raise ValueError("sum_np: at most 128 values")
    if n < 8:
        res = -0.0
        for i in range(n):
            res += x[i]
        return 0.0 + res
    r = x[:8].copy()
    i = 8
    while i < n - n % 8:
        for k in range(8):
            r[k] += x[i + k]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += x[i]
        i += 1
    return 0.0 + res


@njit(cache=True)
def _arc_table(
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    sig0: float,
    span: float,
    dist: float,
    n: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Arc length (m) along a primitive ((1, 3, S) segments) at n times from ``sig0``, s.

    Over ``span`` s, doubled (at most five times) until the table covers ``dist`` m:
    ``(arc (k,), sigma (k,))``, the chord sums of :meth:`PathStop.along`. The table ends
    at its first point past ``dist`` (with a margin for the rounding of the travelled
    distance): the stop never reads further, and ``np.interp`` reads the same two points
    of it as of the whole table (k = n when no point is past).
    """
    arc = np.zeros(n)
    sig = np.empty(n)
    pts = np.empty((n, 3))
    past = dist * (1.0 + 1e-9) + 1e-9
    used = n
    for _ in range(6):  # tabulate until the table covers the stopping distance
        y = linspace_np(0.0, span, n)
        for k in range(n):
            sig[k] = sig0 + y[k]
            for i in range(3):
                pts[k, i] = _axis_at(t, p, v, a, j, 0, i, sig[k])[0]
            if k > 0:
                dx = pts[k, 0] - pts[k - 1, 0]
                dy = pts[k, 1] - pts[k - 1, 1]
                dz = pts[k, 2] - pts[k - 1, 2]
                arc[k] = arc[k - 1] + math.sqrt(dx * dx + dy * dy + dz * dz)
            if arc[k] > past:
                used = k + 1
                break
        if used < n or arc[n - 1] >= dist:
            break
        span *= 2.0
    return arc[:used].copy(), sig[:used].copy()


@njit(cache=True)
def _stop_along(
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    sig0: float,
    u0: float,
    a_t0: float,
    j_max: float,
    a_stop: float,
    n: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pieces of :meth:`PathStop.along`: speed rows (5, 3, 4), arc table, sigmas.

    The path speed from ``(u0, a_t0)`` to rest (R-TIP's velocity change, repeated on the
    three rows of a profile), and :func:`_arc_table` over a span of twice the stopping
    distance at the start speed (at least 0.5 m/s) plus 0.1 s.
    """
    prof = velocity_change_flat(
        np.zeros(1),
        np.full(1, u0),
        np.full(1, a_t0),
        np.zeros(1),
        np.int64(1),
        j_max,
        a_stop,
        -1.0,
        0.0,
    )
    rows = np.empty((5, 3, 4))
    for f in range(5):
        for r in range(3):
            copy_into(rows[f, r], prof[f][0])
    dist = prof[1][0, 3]
    span = 2.0 * dist / max(u0, 0.5) + 0.1
    arc, sig = _arc_table(t, p, v, a, j, sig0, span, dist, n)
    return rows, arc, sig


_ARC_TABLE = 1025
"""Points of the arc-length table of a :class:`PathStop` (its path parameter is
interpolated from it: 1025 keeps the reference consistent with its derivatives to
second order at 500 Hz, where 257 did not on turning paths)."""


STOP_JERK_FEEDFORWARD_MAX = 60.0
"""Largest jerk feed-forward of a :class:`PathStop`, m/s^3 (3x the stops' jerk limit:
the path's curvature adds to it; see :meth:`PathStop.state`)."""


@dataclass(frozen=True)
class PathStop:
    """Emergency stop **along** a primitive's path: the same path, slowed to rest.

    The speed along the path, u(t), follows R-TIP's jerk-limited velocity change from
    the current speed and tangential acceleration ``(u0, a_t0)`` to rest (limits
    ``a_stop``, ``j_max``); the travelled distance s(t) is its position, so the stop
    covers exactly :func:`stopping_distance_along` of path. The base primitive's point
    at arc length s is found from a table of its arc length over its own time (the path
    parameter sigma). By the chain rule, with ``q1, q2, q3`` the base's velocity,
    acceleration and jerk at sigma::

        sigma_1 = u / |q1|,  sigma_2 = (du - (q1 . q2 / |q1|) sigma_1^2) / |q1|
        v = q1 sigma_1,  a = q2 sigma_1^2 + q1 sigma_2,
        j = q3 sigma_1^3 + 3 q2 sigma_1 sigma_2 + q1 sigma_3

    with ``sigma_3 ~ ddu / |q1|`` (the terms in the change of ``|q1|`` are left out of
    the jerk, a feed-forward). At the start ``sigma_1 = 1, sigma_2 = 0``: position,
    velocity and acceleration continue the base's. The vehicle stays on the path that
    was collision-checked, unlike a per-axis stop (:meth:`Primitive.stop`), which keeps
    going straight where the path turns.

    Attributes:
        t0_s: absolute time the stop starts, s.
        base: the primitive whose path is followed.
        speed: (3, S) segments of the path speed (rows equal; position = travelled, m).
        arc_m: (K,) arc length table along the base from the start, m.
        sigma_s: (K,) base relative time at those arc lengths, s.
        offset_m: (3,) translation added to the base's positions, m (reference shifts).
        kind: ``"stop"``.
        direction: zeros.
    """

    t0_s: float
    base: Primitive
    speed: Segments
    arc_m: np.ndarray
    sigma_s: np.ndarray
    offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    kind: str = "stop"
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def along(cls, base: Primitive, t0_s: float, *, a_stop: float, j_max: float) -> PathStop:
        """Stop along ``base`` from ``t0_s`` (s) at ``a_stop`` (m/s^2) and ``j_max``."""
        st = base.state(t0_s)
        u0 = math.sqrt(float(st[1].dot(st[1])))  # np.linalg.norm's arithmetic
        a_t0 = float(st[1] @ st[2]) / u0 if u0 > 1e-9 else 0.0
        seg = base.segments
        rows, arc, sig = _stop_along(
            seg.t[None], seg.p[None], seg.v[None], seg.a[None], seg.j[None], t0_s - base.t0_s,
            u0, a_t0, float(j_max), float(a_stop), _ARC_TABLE,
        )  # fmt: skip
        return cls(float(t0_s), base, Segments(*rows), arc, sig)

    @property
    def end_s(self) -> float:
        """Absolute time at which the vehicle is at rest, s."""
        return self.t0_s + float(self.speed.duration.max())

    def _speed(self, t_s: float) -> np.ndarray:
        g = self.speed
        return evaluate_segments_scalar(float(t_s) - self.t0_s, g.t, g.p, g.v, g.a, g.j)[:, 0]

    def sigma_at(self, t_s: float) -> float:
        """The path parameter (the base's relative time, s) at absolute time ``t_s``."""
        return float(np.interp(self._speed(t_s)[0], self.arc_m, self.sigma_s))

    def path_length_bound(self, from_s: float | None = None) -> float:
        """Path length still to go from ``from_s`` (default: the start) to rest, m."""
        t = self.t0_s if from_s is None else from_s
        return max(float(self.speed.p[0, -1]) - float(self._speed(t)[0]), 0.0)

    def state(self, t_s: float) -> np.ndarray:
        """``(4, 3)``: position m, velocity m/s, acceleration m/s^2, jerk m/s^3 at t (s)."""
        s, u, du, ddu = self._speed(t_s)
        sig = float(np.interp(s, self.arc_m, self.sigma_s))
        b = self.base.state(self.base.t0_s + sig)
        sp = max(math.sqrt(float(b[1].dot(b[1]))), 1e-9)  # np.linalg.norm's arithmetic
        s1 = u / sp
        s2 = (du - float(b[1] @ b[2]) / sp * s1 * s1) / sp
        out = np.empty((4, 3))
        out[0] = b[0] + self.offset_m
        out[1] = b[1] * s1
        out[2] = b[2] * s1 * s1 + b[1] * s2
        out[3] = b[3] * s1**3 + 3.0 * b[2] * s1 * s2 + b[1] * ddu / sp
        # the jerk leaves out the change of |q1|, which dominates where the base is
        # nearly at rest (a stop just after a start from rest): there the formula gave
        # 500 m/s^3 while the acceleration changed at 30 m/s^3, and the attitude loop,
        # fed 70 rad/s of desired rate, lost the vehicle (thicket, seed 33, steps wind).
        # A feed-forward only: capped at STOP_JERK_FEEDFORWARD_MAX
        norm = math.sqrt(float(out[3].dot(out[3])))
        if norm > STOP_JERK_FEEDFORWARD_MAX:
            out[3] *= STOP_JERK_FEEDFORWARD_MAX / norm
        return out

    def evaluate(self, t_s: np.ndarray | float) -> tuple[np.ndarray, ...]:
        """p, v, a, jerk at absolute time(s) ``t_s``: arrays of shape ``t.shape + (3,)``."""
        t = np.asarray(t_s, dtype=float)
        states = np.array([self.state(x) for x in t.reshape(-1)]).reshape((*t.shape, 4, 3))
        return tuple(np.moveaxis(states, -2, 0))

    def translated(self, delta_m: np.ndarray) -> PathStop:
        """The same stop shifted by ``delta_m`` ((3,) m, W)."""
        return PathStop(
            self.t0_s,
            self.base,
            self.speed,
            self.arc_m,
            self.sigma_s,
            self.offset_m + np.asarray(delta_m, dtype=float),
        )
