"""Steps 4-6 of the cycle: sample directions, cost them, build their primitives.

RTIP.md ("Candidate directions", "The primitive"); frames: world W, SI units.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tubefly.planning.config import PlannerConfig
from tubefly.planning.primitives import (
    Segments,
    positions_at,
    positions_speeds_at,
    velocity_change_flat,
    velocity_change_segments,
)
from tubefly.rotation import wrap_angle


def sample_directions(yaw_rad: float, config: PlannerConfig) -> np.ndarray:
    """Candidate unit directions, (n_azimuth * n_elevation, 3), world frame W.

    RTIP.md: ``d = [cos(theta) cos(phi), sin(theta) cos(phi), sin(phi)]`` with theta on a
    linspace over +-hfov/2 and phi over +-vfov/2, rotated into the world by the heading
    ``yaw_rad`` (rad) of the camera (level frame; see the module docstring). Rows run
    over phi fastest.
    """
    th, cos_ph, sin_ph = _direction_grid(config)
    az = th + yaw_rad
    return _directions(np.cos(az), np.sin(az), cos_ph, sin_ph)


_GRIDS: dict[int, tuple[PlannerConfig, tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}


def _direction_grid(config: PlannerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(theta, cos phi, sin phi)`` of :func:`sample_directions`, once per config."""
    hit = _GRIDS.get(id(config))
    if hit is None or hit[0] is not config:
        th = np.linspace(-0.5, 0.5, config.n_azimuth) * math.radians(config.hfov_deg)
        ph = np.linspace(-0.5, 0.5, config.n_elevation) * math.radians(config.vfov_deg)
        if config.n_azimuth == 1:
            th = np.zeros(1)
        if config.n_elevation == 1:
            ph = np.zeros(1)
        if len(_GRIDS) > 64:
            _GRIDS.clear()
        hit = _GRIDS[id(config)] = (config, (th, np.cos(ph), np.sin(ph)))
    return hit[1]


@njit(cache=True)
def _directions(
    cos_th: np.ndarray, sin_th: np.ndarray, cos_ph: np.ndarray, sin_ph: np.ndarray
) -> np.ndarray:
    """The unit directions from the cosines and sines of their angles, (n_th * n_ph, 3)."""
    n_th, n_ph = cos_th.shape[0], cos_ph.shape[0]
    out = np.empty((n_th * n_ph, 3))
    for i in range(n_th):
        for k in range(n_ph):
            out[i * n_ph + k, 0] = cos_th[i] * cos_ph[k]
            out[i * n_ph + k, 1] = sin_th[i] * cos_ph[k]
            out[i * n_ph + k, 2] = sin_ph[k]
    return out


def goal_candidate(
    goal_dir: np.ndarray, yaw_rad: float, config: PlannerConfig
) -> np.ndarray | None:
    """The goal's candidate direction (unit, W) when its azimuth is in view, else None.

    RTIP.md: "If the goal direction itself is inside the field of view it is added first,
    at cost 0." Inside: azimuth relative to ``yaw_rad`` within +-hfov/2, elevation within
    +-vfov/2; then the direction itself is returned. Not in RTIP.md: with the azimuth in
    view and the elevation outside, the direction with its elevation clamped to +-vfov/2.
    The camera cannot pitch to it, so a goal close below or above the vehicle, in front
    of it, was never in view, and turning in place toward it (at rest near the goal)
    changed nothing: the safety sweep had vehicles at rest 1.2 m from the goal, 0.5 m
    above it, until the timeout.
    """
    az = wrap_angle(math.atan2(goal_dir[1], goal_dir[0]) - yaw_rad)
    if abs(az) > 0.5 * math.radians(config.hfov_deg) + 1e-9:
        return None
    horizontal = math.hypot(goal_dir[0], goal_dir[1])
    el = math.atan2(goal_dir[2], horizontal)
    half = 0.5 * math.radians(config.vfov_deg)
    if abs(el) <= half + 1e-9:
        return np.asarray(goal_dir, dtype=float)
    el = math.copysign(half, el)
    heading = math.atan2(goal_dir[1], goal_dir[0]) if horizontal > 0.0 else yaw_rad
    return np.array(
        [math.cos(el) * math.cos(heading), math.cos(el) * math.sin(heading), math.sin(el)]
    )


def direction_costs(
    dirs: np.ndarray,
    goal_dir: np.ndarray,
    last_dir: np.ndarray | None,
    config: PlannerConfig,
) -> np.ndarray:
    """R-TIP's cost of unit directions ``dirs`` ((n, 3), W) against the goal, (n,).

    RTIP.md: ``acos(d_xy . g_xy)^2 + (W acos(d_v . g_v))^2 + 0.05 acos(d . last)^2``, the
    2-D projections normalised, W = ``vertical_weight``; the vertical angle is taken as
    the difference of elevation angles (module docstring). ``last_dir`` is the current
    primitive's direction (None: no such term).
    """
    g = np.ascontiguousarray(goal_dir, dtype=np.float64)
    # the exact arithmetic compiled; the dot products (BLAS) and the inverse trigonometric
    # functions stay numpy's, whose last bits numba's libm calls do not always match
    hxy, dxy, gxy = _projections(dirs, g)
    horiz = np.arccos(np.minimum(np.maximum(dxy @ gxy, -1.0), 1.0))
    el_d = np.arctan2(dirs[:, 2], hxy)
    el_g = math.atan2(g[2], math.hypot(g[0], g[1]))
    if last_dir is None:
        return _cost_sum(horiz, el_d, el_g, config.vertical_weight, horiz, 0.0, False)
    dots = dirs @ np.asarray(last_dir, dtype=float)
    last = np.arccos(np.minimum(np.maximum(dots, -1.0), 1.0))
    return _cost_sum(horiz, el_d, el_g, config.vertical_weight, last, config.last_weight, True)


@njit(cache=True)
def _projections(dirs: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Horizontal norms (n,) and unit horizontal projections (n, 2) of ``dirs``, and of g."""
    n = dirs.shape[0]
    hxy = np.empty(n)
    dxy = np.empty((n, 2))
    for i in range(n):
        hxy[i] = np.hypot(dirs[i, 0], dirs[i, 1])
        m = max(hxy[i], 1e-12)
        dxy[i, 0], dxy[i, 1] = dirs[i, 0] / m, dirs[i, 1] / m
    gm = max(np.hypot(g[0], g[1]), 1e-12)
    return hxy, dxy, np.array([g[0] / gm, g[1] / gm])


@njit(cache=True)
def _cost_sum(
    horiz: np.ndarray,
    el_d: np.ndarray,
    el_g: float,
    w: float,
    last: np.ndarray,
    w_last: float,
    with_last: bool,
) -> np.ndarray:
    """``horiz^2 + (w (el_d - el_g))^2 [+ w_last last^2]``, each direction, (n,)."""
    out = np.empty(horiz.shape[0])
    for i in range(horiz.shape[0]):
        v = w * (el_d[i] - el_g)
        out[i] = horiz[i] * horiz[i] + v * v
        if with_last:
            out[i] = out[i] + w_last * (last[i] * last[i])
    return out


def build_candidates(
    state: np.ndarray,
    dirs: np.ndarray,
    config: PlannerConfig,
    *,
    speed_mps: float | np.ndarray | None = None,
) -> Segments:
    """Primitives of all candidates from one start state: a batch ``(n, 3, 4)``.

    RTIP.md: terminal velocity ``v_f = v_max d``, each axis solved independently in closed
    form (:func:`~tubefly.planning.primitives.velocity_change_segments`). ``state`` is the
    reference ``(p, v, a)`` as a (>= 3, 3) array (m, m/s, m/s^2, W); times are relative
    to the cycle. ``speed_mps`` replaces ``v_max``: one speed (the goal approach,
    :func:`approach_speed`) or one per direction (:func:`direction_speeds`).
    """
    speed = config.v_max_mps if speed_mps is None else np.asarray(speed_mps, dtype=float)
    fast = state.shape[1:] == (3,) and dirs.shape[1:] == (3,) and state.flags.c_contiguous
    if fast and np.ndim(speed) == 1 and len(speed) == len(dirs) and dirs.dtype == np.float64:
        # one speed per direction (the planner's case): the whole batch in one kernel
        return Segments(
            *_speed_batch(
                state[0], state[1], state[2], np.ascontiguousarray(dirs), speed,
                config.j_max_mps3, config.a_max_mps2, config.j_soft_mps3,
                config.soft_dv_fraction * config.v_max_mps,
            )
        )  # fmt: skip
    vf = (speed[:, None] if np.ndim(speed) == 1 else speed) * dirs
    if state.shape[1:] != (3,) or vf.shape[1:] != (3,) or not state.flags.c_contiguous:
        return velocity_change_segments(state[0], state[1], state[2], vf, limits=config.limits)
    # the start state (3,) against n terminal velocities: the compiled kernel directly
    n = vf.shape[0]
    out = velocity_change_flat(
        state[0], state[1], state[2], np.ascontiguousarray(vf).reshape(-1), 3 * n,
        config.j_max_mps3, config.a_max_mps2, config.j_soft_mps3,
        config.soft_dv_fraction * config.v_max_mps,
    )  # fmt: skip
    return Segments(*(x.reshape(n, 3, 4) for x in out))


@njit(cache=True)
def _speed_batch(
    p0: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    dirs: np.ndarray,
    speeds: np.ndarray,
    j_max: float,
    a_max: float,
    j_soft: float,
    soft_dv: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`build_candidates` with one speed per direction: ``(t, p, v, a, j)`` (n, 3, 4).

    The terminal velocities ``speeds[i] * dirs[i]`` ((n,) m/s, (n, 3) unit), then
    :func:`~tubefly.planning.primitives.velocity_change_flat` from ``(p0, v0, a0)``.
    """
    n = dirs.shape[0]
    vf = np.empty(3 * n)
    for i in range(n):
        for k in range(3):
            vf[3 * i + k] = speeds[i] * dirs[i, k]
    t, p, v, a, j = velocity_change_flat(p0, v0, a0, vf, 3 * n, j_max, a_max, j_soft, soft_dv)
    return (
        t.reshape((n, 3, 4)),
        p.reshape((n, 3, 4)),
        v.reshape((n, 3, 4)),
        a.reshape((n, 3, 4)),
        j.reshape((n, 3, 4)),
    )


def approach_speed(goal_distance_m: float, config: PlannerConfig) -> float:
    """Terminal speed of the candidates at ``goal_distance_m`` (m) from the goal, m/s.

    Not in RTIP.md, which cruises at ``v_max`` until the goal stop: a vehicle that
    reaches the goal's neighbourhood from the side then circles it at 5 m/s, unable to
    turn onto it within its field of view. Here the speed follows a braking curve,
    ``sqrt(v_creep^2 + 2 a d)`` with ``a = goal_approach_decel_mps2`` and d the distance
    beyond half the goal radius, capped at ``v_max``: the vehicle slows toward the goal,
    whatever side it comes from, and creeps (``goal_creep_speed_mps``) at its edge.
    """
    d = max(goal_distance_m - 0.5 * config.goal_radius_m, 0.0)
    v = math.sqrt(config.goal_creep_speed_mps**2 + 2.0 * config.goal_approach_decel_mps2 * d)
    return min(config.v_max_mps, v)


def direction_speeds(
    dirs: np.ndarray, goal_dir: np.ndarray, cruise_mps: float, config: PlannerConfig
) -> np.ndarray:
    """Terminal speed of each candidate direction ((n, 3) unit, W), m/s: (n,).

    Not in RTIP.md, which flies every candidate at ``v_max``: a vehicle that had to turn
    away from the goal (out of a pocket of poles) flew on at 5 m/s, turning at the
    yaw-rate limit on a 5 m radius, and went back tens of metres before its field of
    view came round to the goal again (world 1, seed 7: 28 m). Here a direction whose
    horizontal angle from the goal exceeds ``away_angles_deg[0]`` is flown slower, down
    to ``away_speed_mps`` from ``away_angles_deg[1]`` on (linear in the cosine): the
    vehicle turns round where it is. Toward the goal the speed is ``cruise_mps``.
    """
    g_xy = np.asarray(goal_dir, dtype=float)[:2]
    # the dot products stay numpy's (BLAS), whose last bits a compiled loop may not match
    dots = dirs[:, :2] @ g_xy
    g_norm = math.sqrt(float(g_xy.dot(g_xy)))  # np.linalg.norm's arithmetic
    full, away = (math.cos(math.radians(a)) for a in config.away_angles_deg)
    slow = min(config.away_speed_mps, cruise_mps)
    return _away_speeds(dirs, dots, g_norm, full, away, slow, float(cruise_mps))


@njit(cache=True)
def _away_speeds(
    dirs: np.ndarray,
    dots: np.ndarray,
    g_norm: float,
    cos_full: float,
    cos_away: float,
    slow_mps: float,
    cruise_mps: float,
) -> np.ndarray:
    """:func:`direction_speeds` from the horizontal dot products ``dots`` (n,), m/s.

    The horizontal cosine of each direction with the goal's (1 where either is
    vertical), mapped linearly from ``cos_away`` (``slow_mps``) to ``cos_full``
    (``cruise_mps``) and clamped between: the numpy code's arithmetic, in its order.
    """
    n = dirs.shape[0]
    out = np.empty(n)
    for i in range(n):
        norm = math.sqrt(dirs[i, 0] * dirs[i, 0] + dirs[i, 1] * dirs[i, 1]) * g_norm
        cos = dots[i] / norm if norm > 1e-9 else 1.0
        frac = (cos - cos_away) / (cos_full - cos_away)
        if frac < 0.0:
            frac = 0.0
        elif frac > 1.0:
            frac = 1.0
        out[i] = slow_mps + frac * (cruise_mps - slow_mps)
    return out


def subset_segments(seg: Segments, idx: np.ndarray) -> Segments:
    """The primitives ``idx`` of a batch, as a smaller batch."""
    return Segments(seg.t[idx], seg.p[idx], seg.v[idx], seg.a[idx], seg.j[idx])


def segment_positions(seg: Segments, cand: np.ndarray, t_rel: np.ndarray) -> np.ndarray:
    """Positions ((m, 3), m, W) of candidates ``cand`` at relative times ``t_rel`` (s)."""
    return positions_at(seg.t, seg.p, seg.v, seg.a, seg.j, cand.astype(np.int64), t_rel)


def segment_positions_speeds(seg: Segments, cand: np.ndarray, t_rel: np.ndarray) -> np.ndarray:
    """Positions and speeds ((m, 4): x, y, z m, |v| m/s) of ``cand`` at ``t_rel`` (s)."""
    return positions_speeds_at(seg.t, seg.p, seg.v, seg.a, seg.j, cand.astype(np.int64), t_rel)
