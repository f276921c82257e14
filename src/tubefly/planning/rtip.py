"""The R-TIP local planner, in named steps, that never commits to what it has not certified.

Lopez & How, "Aggressive 3-D collision avoidance for high-speed navigation", ICRA 2017
(R-TIP), flown as the local planner of Lopez, Slotine, How, "Robust Collision Avoidance
via Sliding Control", ICRA 2018, Sec. VII-A, at 5 m/s. The facts implemented here are
those of ``RTIP.md``; each step cites the fact it implements, and every deviation says
why. The safety design is ``SAFETY.md``'s. Frames: world W (x toward the goal, y left,
z up); SI units.

The invariant (``SAFETY.md``): at every instant the vehicle is committed to a reference
whose whole remainder, ending at rest, lies in space observed free, at least the buffer
(radius + tube) from every obstacle point the map holds, inside the geofence. True at
take-off (at rest), kept at every switch: a cruise primitive is adopted only together
with its **backup**, a stop along its own path from a branch time on that ends inside
its certified length (:func:`~tubefly.planning.check.check_primitives`,
``backup_t_rel``); the reference flies the backup from the branch time unless a later
cycle certified a new primitive first. With the tube holding, a collision then needs a
wrong map (:mod:`tubefly.sim.failure` says which).

One planning cycle (:meth:`RtipPlanner.on_cloud`, once per depth frame):

1. **map**: the cloud's points join the persistent map and its depth image the record
   of free space (:class:`~tubefly.planning.map.PlannerMap`; RTIP.md's four-cloud
   memory, :class:`~tubefly.planning.memory.CloudMemory`, is ``map = "clouds"``).
2. **reference state**: the planner's own reference (p, v, a, j) at the cloud time; if
   the state estimate is more than 0.5 m from it, the reference (and its backup) is
   shifted by the jump and a replan is forced (:meth:`RtipPlanner._shift_if_jumped`).
3. **goal capture**: stop along the path when the stopping distance reaches the goal
   distance; near the goal with the goal out of view, stop and turn toward it.
4. **sample directions** over the field of view (:func:`sample_directions`), and the
   goal direction (the guide's, below) when its azimuth is inside it, its elevation
   clamped to the view (:func:`goal_candidate`; RTIP.md: when it is inside it).
5. **cost** them against the goal (:func:`direction_costs`), the guide's direction.
6. **primitive** of each (:func:`build_candidates`), slower near the goal
   (:func:`approach_speed`).
7. **check** against the map by (batched) sphere tracing, cut at the first sample not
   observed free and at the geofence (the world box and the altitude band), with each
   one's backup (:func:`check_primitives`), in cost order and in batches, stopping at
   the first free one (:meth:`RtipPlanner._search`).
8. **select** (:func:`candidate_costs`): keep the current primitive while its plan is
   still clear (:meth:`RtipPlanner.plan_clear`), the distance flown on it is below
   ``mem_distance``, its branch is more than ``replan_lead_s`` away and no new candidate
   beats it; otherwise the first free feasible candidate (feasible: its backup fits);
   otherwise the least finite cost; otherwise the plan in force goes on (its backup is
   certified: ``blocked`` tells the Phi law to thin the layer). Only when new points
   fall inside the buffer the committed plan was certified with is there an
   **emergency stop** (R-TIP's, along the path with the most room); a buffer that grew
   since (CASC's tube widens with its budget's K as the vehicle accelerates) only makes
   the search look for a new plan under the larger buffer (measured on world 1, 100
   flights: the uncertified stops that growth caused fell from 19 to 2, and with them
   the collision one of them led to).
9. **yaw** toward the direction of motion, rate-limited (:func:`yaw_segment`); when
   stuck at rest on a stop, turn in place to look for a way out.

Deviations from RTIP.md, and why
--------------------------------
- Sphere tracing is batched (:func:`check_primitives`): instead of one k-d tree query
  per step and candidate (RTIP.md: advance by the time needed to travel the clearance),
  all candidates are sampled at once and the free spheres of consecutive samples must
  overlap along the path, bisecting where they do not. Each sphere has radius
  ``clearance - buffer`` (RTIP.md steps by the whole clearance, which can pass closer
  than the buffer between steps), so a free primitive is certified clear of the buffer,
  not merely sampled; a piece of path within ``trace_min_step_m`` of grazing counts as a
  collision. A handful of query rounds replaces tens of sequential queries (the budget
  is 2 ms per cycle).
- Feasibility is the backup's: a candidate is infeasible unless a stop along it (at
  ``a_stop``, ``j_stop``) from some branch point at least ``min_commit_s`` after its
  start ends ``backup_margin_m`` short of its certified length (RTIP.md: a collision
  closer than ``safe_distance`` = 3 m is infeasible; from 5 m/s the stop needs more than
  3 m, and a candidate accelerating hard needs more still, so the fixed threshold can
  commit to a path it cannot stop on). The check length is the sensor range even past
  the goal (RTIP.md: the goal distance), so a goal stop runs on certified space.
- A candidate that would commit no further than the plan in force (its branch not
  ``replan_min_gain_s`` later) does not replace it: each switch steps the jerk, and in
  thickets a primitive replaced every frame drove the attitude loop into saturation.
- Stops run **along** a path (:class:`~tubefly.planning.primitives.PathStop`): the
  backup along its primitive, an emergency stop along the path with the most clear
  length beyond the stopping distance. RTIP.md decelerates each axis to rest,
  unchecked, which goes straight on where the path turns.
- The vertical part of the cost uses the difference of elevation angles (RTIP.md: the
  angle between the x-z projections). They are the same when heading along x; the
  elevation form stays meaningful for any heading.
- Altitude band and world box are one geofence (:meth:`RtipPlanner.fence_for`): the
  box inset by the buffer, the band's floor raised to the buffer and to the vertical
  tube (``floor_buffer_m``: the ground is an obstacle the camera has often not seen
  below a descending path, and CASC's vertical bound is often wider than its
  horizontal one: a flight of the safety sweep touched the ground inside its vertical
  tube with a floor at the horizontal buffer); a path is certified
  only up to its last sample inside (RTIP.md: a candidate leaving the band is
  infeasible; it knows no box, and flights left the world round the forest). One that
  starts outside (after a reference shift) may not go further out. The take-off from
  the ground (z = 0) is not checked against it.
- Unobserved space is unknown, not free (``observed_only``): a path is certified only
  as far as the map's depth images saw it free, with a disc of the buffer around each
  sample (ray casting: in front of every return in the pixels around it, within
  range). RTIP.md takes everything not seen as free; a pole behind another, or beside
  a turn the yaw had not yet brought into view, was then flown into. Near the camera,
  where no single 60-degree view holds a disc of the buffer, the views are taken
  together (:func:`~tubefly.planning.map.observed_disc`), with the path's start (its
  disc was certified with the plan through it) and the take-off clearing
  (``takeoff_clear_m``) known free. Before, everything within 1 m of the camera counted
  as observed: in the safety sweep a path beside a pole that had stayed just outside
  the field of view all the way in passed 0.38 m from its surface with a 0.72 m buffer
  (world 2, seed 137; the vehicle missed it by 3 cm).
- Directions are sampled in the level frame of the **estimated** heading (the camera
  sees where the vehicle points), not the full attitude: the pitch of forward flight
  would tilt the candidates toward the ground.
- The soft jerk (5 m/s^3) is used for a small change only when it cannot overshoot
  (:mod:`tubefly.planning.primitives`).
- Memory: the persistent map keeps every point seen within ``map_keep_radius_m``
  (RTIP.md: the last four clouds, stored at most once a second; a vehicle that turned
  away forgot the poles beside it), and forgets a kept point once a later depth image
  saw through it (``map_clear``: it was depth noise, which fattened poles by up to
  0.2 m where a vehicle lingered and closed the gaps it was looking for).
- Stops (backups and emergency stops) jerk at 14 m/s^3 (``j_stop_mps3``; RTIP.md gives
  none for stops): at 20 m/s^3 they shook CASC out of its tube (see :class:`PlannerConfig`).
- Stuck at rest on a stop (every candidate blocked), the vehicle turns in place at the
  yaw-rate limit to bring new directions into view; R-TIP would wait. While it turns, a
  candidate is taken only if it is certified for ``escape_min_m`` (3 m, or to the
  goal), less in proportion to the turn so far, anything after a full circle: at rest
  every short hop is feasible, and in pockets of poles the vehicle hopped to and fro on
  0.3-0.5 m paths (or across a dead end) for the rest of the flight instead of turning
  to the way out (the safety sweep's world-2 and thicket timeouts). Stuck near the goal
  with the goal out of view, the directions in view are searched too (before, only a
  view of the goal started a search, and a vehicle behind two poles next to it waited).
- **Guidance** (``guide``, :mod:`tubefly.planning.guide`): the direction costs (step 5)
  and the goal candidate (step 4) use the direction to a guide point 4 m down a
  cost-to-go over a grid of the map's points, inflated by the buffer, unknown space
  free, instead of the straight line to the goal (the same where the map does not
  lengthen the way). RTIP.md's myopic cost never takes a way round that first leads
  away from the goal: in the safety sweep vehicles flew along a world's wall away from
  the goal for 20 s, or went back into a pocket they had left. FASTER and EGO-Planner
  guide their local planners with a global search the same way; certification is
  unchanged (the grid only chooses where to look first). ``guide = False`` flies
  RTIP.md's costs.
- Where the committed backup took over, the guide counts the spot ``guide_block_ahead_m``
  ahead along its direction as an obstacle for ``guide_block_s`` (20 s): taking unknown
  space as free, it kept pointing into gaps the local planner could not certify, and
  vehicles stopped there again and again (the safety sweep's thicket timeouts spent
  a third of their time flying away from the goal). Not while the Phi law can still
  thin the layer: a thinner tube may be certified through the same gap.
- The goal's direction is a candidate when its azimuth is in view, its elevation
  clamped to the view's (:func:`~tubefly.planning.candidates.goal_candidate`; RTIP.md:
  when it lies in the view): a goal close below or above was never in view, turning in
  place changed nothing, and vehicles waited 1.2 m from it until the timeout.
- Candidates pointing away from the goal (from the guide direction) fly slower
  (:func:`direction_speeds`: from 60 degrees off it, down to ``away_speed_mps`` =
  1.5 m/s from 90 degrees): at
  5 m/s a vehicle backing out of a pocket turned on a 5 m radius and flew tens of
  metres back before its view came round to the goal (world 1, seed 7: 28 m).
- When no candidate can be committed to at its speed while moving, the same directions
  are tried at half and at a quarter of it (``slow_factors``, never below
  ``slow_min_speed_mps``) before the plan in force runs on to its backup: a slower
  candidate's backup needs less certified length, and at 5 m/s a gap seen late off
  the line (or a turn whose far side the camera has not yet seen) made the vehicle stop,
  scan and start again (``tests/unit/test_rtip.py``: a gap 2 m off the line cost three
  backup stops and 8 s).
- Phi gives way to the plan (in :class:`~tubefly.sim.loop.Perception`): the layer may
  widen only if the committed plan keeps the larger buffer, and a cycle that could
  commit to nothing asks the Phi law for its thinnest layer.
- The distance to the obstacles is the nearest stored point's (K = 1), not RTIP.md's
  RMS of the K = 10 nearest: the RMS exceeds the nearest-point distance (by up to a few
  cm where a pole's flank is seen at a grazing angle), so a path checked with it can pass
  closer than the buffer, which breaks the tube guarantee the buffer stands for. Over
  world 1, seeds 0-19, both winds, CASC collided once with K = 10 (seed 8, sine) and
  never with K = 1. ``knn_k = 10`` gives the authors' distance back.

What the point-cloud knowledge cannot give: the planner keeps the buffer from the
*kept points*, not from the obstacles' surfaces: a pole's far side is never seen (the
near side is what a path from here can reach), and points are placed with the
estimated pose (an estimate error moves the map with it).

The reference is continuous in position, velocity and acceleration across replans (every
new primitive starts from the reference state at the replan time); jerk is piecewise
constant and snap is zero (the primitives are cubic in time), except at a reference
shift, whose position jump is the point of the shift.
"""

from __future__ import annotations

import bisect
import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from tubefly.planning.candidates import (
    approach_speed,
    build_candidates,
    direction_costs,
    direction_speeds,
    goal_candidate,
    sample_directions,
    segment_positions,
    subset_segments,
)
from tubefly.planning.check import _check_grid, _fence_box, _kernel_config, check_primitives
from tubefly.planning.config import (
    MapKind,
    PlannerConfig,
    PlannerCounters,
    PlannerStatus,
    PlanReport,
)
from tubefly.planning.guide import Guide
from tubefly.planning.map import GRID_CELL_M, DepthView, PlannerMap
from tubefly.planning.memory import CloudMemory
from tubefly.planning.pointgrid import grid_distances
from tubefly.planning.primitives import (
    PathStop,
    Primitive,
    Segments,
    evaluate_segments_rows,
    linspace_np,
    positions_speeds_at,
    stopping_distance_along,
    sum_np,
)
from tubefly.planning.select import _total_costs, candidate_costs, stop_primitive
from tubefly.planning.yaw import YawSegment, yaw_segment
from tubefly.rotation import wrap_angle, yaw_of
from tubefly.types import Reference, State

# ========================================================================== kernels


def _norm(v: np.ndarray) -> float:
    """``np.linalg.norm`` of a 1-D float vector, by its arithmetic (sqrt of v . v), faster."""
    return math.sqrt(float(v.dot(v)))


@njit(cache=True)
def _plan_samples(
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    offset_m: np.ndarray,
    tau: float,
    end_rel: float,
    n: int,
    fence_lo: np.ndarray,
    fence_hi: np.ndarray,
) -> tuple[np.ndarray, float, float, bool]:
    """The samples of a committed plan's path that :meth:`RtipPlanner.plan_clear` tests.

    The profile ``(1, 3, S)`` shifted by ``offset_m`` ((3,) m), at ``n`` relative times
    ``np.linspace(tau, end_rel, n)`` (s). Returns the positions ((n, 3) m, W), the sum and
    the longest of the chords between consecutive ones (m), and whether no sample lies
    further outside the fence ``(fence_lo, fence_hi)`` on any axis than the first does
    (within 1e-9 m). The arithmetic of the numpy code it replaced, to the bit.
    """
    shifted = np.empty_like(p)
    for i in range(3):
        for k in range(p.shape[2]):
            shifted[0, i, k] = p[0, i, k] + offset_m[i]
    rel = linspace_np(tau, end_rel, n)
    pts = positions_speeds_at(t, shifted, v, a, j, np.zeros(n, dtype=np.int64), rel)[:, :3].copy()
    chords = np.empty(n - 1)
    for r in range(n - 1):
        dx = pts[r + 1, 0] - pts[r, 0]
        dy = pts[r + 1, 1] - pts[r, 1]
        dz = pts[r + 1, 2] - pts[r, 2]
        chords[r] = math.sqrt(dx * dx + dy * dy + dz * dz)
    fence_ok = True
    for i in range(3):
        first = max(fence_lo[i] - pts[0, i], pts[0, i] - fence_hi[i], 0.0)
        for r in range(n):
            out = max(fence_lo[i] - pts[r, i], pts[r, i] - fence_hi[i], 0.0)
            if not (math.isfinite(pts[r, i]) and out <= first + 1e-9):  # NaN: as numpy's
                fence_ok = False
    return pts, sum_np(chords), chords.max(), fence_ok


@njit(cache=True)
def _nearest_of(
    q: np.ndarray,
    ub: float,
    cells: np.ndarray,
    cols: np.ndarray,
    boxes: np.ndarray,
    used: np.ndarray,
    pts: np.ndarray,
    nxt: np.ndarray,
    meta: np.ndarray,
    cell: float,
) -> float:
    """The least of :func:`~tubefly.planning.pointgrid.grid_distances` over ``q``, m."""
    return grid_distances(q, ub, cells, cols, boxes, used, pts, nxt, meta, cell).min()


@njit(cache=True)
def _search_grid(
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    costs: np.ndarray,
    sizes: np.ndarray,
    keep_current: bool,
    cur_cost: float,
    with_goal: bool,
    select: tuple,
    check: tuple,
) -> tuple:
    """:meth:`RtipPlanner._search` against a map of point grids, in one compiled call.

    The candidates ``(t, p, v, a, j)`` with direction costs ``costs`` are checked in
    batches (``sizes`` first, then all the rest), each by
    :func:`~tubefly.planning.check._check_grid` with the arguments ``check`` = ``(fence
    corners, buffer, length, parameter vector, observed_only, grids, cell, views,
    frustum, mode)``, as ``_search`` does with
    :func:`~tubefly.planning.check.check_primitives`, and costed with ``select`` =
    ``(min_clear, late collision weight, sensor range)``. Returns ``(chosen, found,
    checked in order (m,), their clear lengths (m,), checked (n,), feasible (n,), clear
    (n,), certified end (n,), backup (n,))``: ``chosen`` is -1 to keep the current
    primitive (``keep_current``), -2 for none; ``found``, whether a feasible one was
    found (else the least finite cost is chosen, without ``keep_current``).
    """
    n = costs.shape[0]
    cands = (t, p, v, a, j)
    order = _stable_order(costs)
    acc = (
        np.zeros(n, dtype=np.bool_),  # checked
        np.zeros(n, dtype=np.bool_),  # feasible
        np.full(n, np.inf),  # total cost
        np.zeros(n),  # clear length
        np.zeros(n),  # certified end
        np.zeros(n),  # backup branch
        np.empty(n, dtype=np.int64),  # the checked, in order
        np.zeros(2, dtype=np.int64),  # how many are; batch sizes used
    )
    checked, feasible, total, clear, t_end, backup, seq, state = acc
    if keep_current:
        cheaper = np.empty(n, dtype=np.int64)
        m = 0
        for k in order:
            if costs[k] < cur_cost:
                cheaper[m] = k
                m += 1
        cheaper = cheaper[:m]
        first_n = min(_next_size(sizes, state, n), m)
        has_goal = False
        for q in range(first_n):
            has_goal = has_goal or cheaper[q] == 0
        first = np.empty(first_n + 1, dtype=np.int64)
        start = 0
        if with_goal and not has_goal:
            first[0] = 0
            start = 1
        for q in range(first_n):
            first[start + q] = cheaper[q]
        if start + first_n > 0:
            _search_batch(first[: start + first_n], cands, costs, select, check, acc)
        chosen = _first_free(cheaper, sizes, cands, costs, select, check, acc)
        found = chosen >= 0
        if not found:
            chosen = -1
    else:
        chosen = _first_free(order, sizes, cands, costs, select, check, acc)
        found = chosen >= 0
        if not found:  # none free: the least finite cost (ties: the lower index)
            best = np.inf
            for k in range(n):
                if checked[k] and math.isfinite(total[k]) and total[k] < best:
                    best, chosen = total[k], k
    m_seq = state[0]
    checked_seq = seq[:m_seq].copy()
    clear_seq = np.empty(m_seq)
    for q in range(m_seq):
        clear_seq[q] = clear[checked_seq[q]]
    return chosen, found, checked_seq, clear_seq, checked, feasible, clear, t_end, backup


@njit(cache=True)
def _stable_order(x: np.ndarray) -> np.ndarray:
    """``np.argsort(x, kind="stable")`` (NaN last) for a few values: an insertion sort.

    (numba's merge sort compiles for half a second; a search has a few dozen values.)
    """
    order = np.arange(x.shape[0])
    for i in range(1, x.shape[0]):
        o = order[i]
        key = x[o]
        q = i
        # move past every earlier value greater than key (NaN counts as the greatest)
        while q > 0 and (
            x[order[q - 1]] > key or (math.isnan(x[order[q - 1]]) and not math.isnan(key))
        ):
            order[q] = order[q - 1]
            q -= 1
        order[q] = o
    return order


@njit(cache=True, inline="always")
def _next_size(sizes: np.ndarray, state: np.ndarray, n: int) -> int:
    """The next batch size of :func:`_search_grid` (then all: ``n``)."""
    i = state[1]
    state[1] = i + 1
    return sizes[i] if i < sizes.shape[0] else n


@njit(cache=True, inline="always")
def _first_free(
    lst: np.ndarray,
    sizes: np.ndarray,
    cands: tuple,
    costs: np.ndarray,
    select: tuple,
    check: tuple,
    acc: tuple,
) -> int:
    """The first feasible candidate of ``lst``, checking the next batch where unchecked.

    A batch is the next size's worth of the unchecked candidates from there on (the
    Python's ``first_free``); -2 when none is feasible.
    """
    checked, feasible = acc[0], acc[1]
    state = acc[7]
    for pos in range(lst.shape[0]):
        k = lst[pos]
        if not checked[k]:
            size = _next_size(sizes, state, costs.shape[0])
            rows = np.empty(min(size, lst.shape[0] - pos), dtype=np.int64)
            m = 0
            for q in range(pos, lst.shape[0]):
                if m == rows.shape[0]:
                    break
                if not checked[lst[q]]:
                    rows[m] = lst[q]
                    m += 1
            _search_batch(rows[:m], cands, costs, select, check, acc)
        if feasible[k]:
            return k
    return -2


@njit(cache=True, inline="always")
def _search_batch(
    rows: np.ndarray, cands: tuple, costs: np.ndarray, select: tuple, check: tuple, acc: tuple
) -> None:
    """Check candidates ``rows`` (the Python's ``run``): their entries, in this order."""
    t, p, v, a, j = cands
    min_clear, late_weight, range_m = select
    fence, b, length, cfg, observed_only, grids, cell, views, frustum, obs_mode = check
    checked, feasible, total, clear, t_end, backup, seq, state = acc
    m = rows.shape[0]
    use_fence = fence.shape[0] == 2  # (True, typed: a literal would compile the check again)
    (free, _, clear_m, t_end_rel, backup_t, _), _, _ = _check_grid(
        t, p, v, a, j, rows, np.zeros(m), np.ones(m, dtype=np.bool_), fence, use_fence, b,
        length, cfg, observed_only, grids, cell, views, frustum, obs_mode,
    )  # fmt: skip
    dir_cost = np.empty(m)
    for q in range(m):
        dir_cost[q] = costs[rows[q]]
    cost = _total_costs(dir_cost, free, clear_m, backup_t, late_weight, range_m)
    for q in range(m):
        k = rows[q]
        c = cost[q] if (min_clear <= 0.0 or clear_m[q] >= min_clear) else np.inf
        checked[k] = True
        total[k] = c
        feasible[k] = free[q] and math.isfinite(c)
        clear[k], t_end[k], backup[k] = clear_m[q], t_end_rel[q], backup_t[q]
        seq[state[0]] = k
        state[0] += 1


_NO_SIZES = np.zeros(0, dtype=np.int64)
"""No batch sizes (:func:`_search_grid` then checks all candidates at once)."""
_SIZES: dict[tuple[int, ...], np.ndarray] = {}


def _batch_sizes(sizes: tuple[int, ...]) -> np.ndarray:
    """The config's batch sizes as :func:`_search_grid` takes them, once per value."""
    arr = _SIZES.get(sizes)
    if arr is None:
        arr = _SIZES[sizes] = np.asarray(sizes, dtype=np.int64).reshape(-1)
    return arr


# ========================================================================== planner

_HISTORY = 16
"""Primitives (and yaw segments) kept for :meth:`RtipPlanner.reference`."""


@dataclass
class _Search:
    """Result of the candidate search of one cycle."""

    chosen: int | None = None  # index into the candidates, or -1: keep the current
    n_checked: int = 0
    goal_free: bool = False
    clear_m: float = 0.0
    t_end_rel: float = 0.0
    backup_rel: float = math.nan  # branch time of the chosen one's backup, relative
    clear_all: dict[int, float] = field(default_factory=dict)  # candidate -> clear, m


@dataclass(frozen=True)
class _Plan:
    """A committed plan: a path (a primitive, maybe shifted) up to where it rests.

    ``base`` is followed (directly or by a stop along it) and the vehicle is at rest at
    ``base``'s relative time ``end_rel`` (s); ``offset_m`` shifts its positions.
    """

    base: Primitive
    end_rel: float
    offset_m: np.ndarray


class RtipPlanner:
    """R-TIP local planner that never commits to what it has not certified.

    Point clouds (and depth images) in, a continuous reference out. Every cruise
    primitive is adopted together with its **backup**: a stop along its own path from a
    branch time on, which ends inside the space the map has observed free, at least the
    buffer from every kept obstacle point and inside the geofence (``SAFETY.md``; the
    "safe trajectory" of FASTER, Tordesillas et al. 2019, with R-TIP's primitives). The
    reference switches to the backup at the branch time unless a later cycle certified
    a new primitive first; so when replanning fails the vehicle flies a certified stop,
    not an improvised one. Only if the map changes under a committed plan (new points
    inside its buffer) does the planner fall back to R-TIP's emergency stop (counted in
    ``emergency_stops``; flown backups in ``backup_stops``).

    Args:
        config: planner parameters.
        start_position: (3,) where the vehicle starts (landed), m, W.
        goal: (3,) goal position, m, W.
        start_yaw: initial heading, rad.
        fence: ``(lo, hi)`` (3,) corners of the world box the vehicle must stay in, m, W
            (None: only the altitude band). The planner keeps its paths the buffer away
            from the box's walls, like from an obstacle it knew in advance.

    The planner first commands a take-off, from simulation time 0: ``takeoff_wait_s`` at
    rest, then a vertical, jerk-limited climb to ``takeoff_altitude_m`` (not part of
    R-TIP, which starts in the air); then it cruises toward the goal. Clouds received
    during the take-off are stored but not planned on. Times are simulation times, s.
    """

    def __init__(
        self,
        config: PlannerConfig,
        *,
        start_position: np.ndarray,
        goal: np.ndarray,
        start_yaw: float = 0.0,
        fence: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self.config = config
        self.goal = np.asarray(goal, dtype=float).reshape(3).copy()
        self._blocked_spots: list[tuple[float, np.ndarray]] = []
        start = np.asarray(start_position, dtype=float).reshape(3).copy()
        self.memory: CloudMemory | PlannerMap
        if config.map is MapKind.PERSISTENT:
            self.memory = PlannerMap(
                voxel_m=config.map_voxel_m,
                keep_radius_m=config.map_keep_radius_m,
                max_views=config.map_max_views,
                clear_margin_m=config.map_clear_margin_m if config.map_clear else None,
                clear_noise_k_per_m=config.map_clear_noise_k_per_m,
            )
            if config.takeoff_clear_m > 0.0:
                self.memory.clearing = (float(start[0]), float(start[1]), config.takeoff_clear_m)
        else:
            self.memory = CloudMemory(
                n_stored=config.memory_clouds,
                store_period_s=config.memory_period_s,
                k=config.knn_k,
                min_motion_m=config.memory_min_motion_m,
                min_turn_rad=config.memory_min_turn_rad,
            )
        lo = np.full(3, -np.inf) if fence is None else np.asarray(fence[0], dtype=float)
        hi = np.full(3, np.inf) if fence is None else np.asarray(fence[1], dtype=float)
        self._box = (lo.reshape(3).copy(), hi.reshape(3).copy())
        # fence_for's answers, (buffer, floor buffer) -> (lo, hi), not to be modified: a
        # cycle asks for two buffers (the plan's re-check and the search's)
        self._fence_memo: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = {}
        self._guide = (
            Guide(
                self.goal,
                self._box,
                cell_m=config.guide_cell_m,
                half_window_m=config.map_keep_radius_m + 2.0,
                lookahead_m=config.guide_lookahead_m,
                period_s=config.guide_period_s,
            )
            if config.guide
            else None
        )
        self._toward: np.ndarray | None = None  # the last cycle's guide direction (unit)
        takeoff = Primitive.takeoff(
            0.0,
            start,
            config.takeoff_altitude_m,
            wait_s=config.takeoff_wait_s,
            speed_mps=config.takeoff_speed_mps,
            j_max=config.j_max_mps3,
            a_max=config.a_max_mps2,
        )
        self._takeoff_end_s = takeoff.end_s
        self._from: list[float] = [-math.inf]
        self._prims: list[Primitive | PathStop] = [takeoff]
        self._yaw_from: list[float] = [-math.inf]
        self._yaws: list[YawSegment] = [YawSegment(0.0, float(start_yaw))]
        self._plan = _Plan(takeoff, takeoff.end_s - takeoff.t0_s, np.zeros(3))
        self._branch_s = math.inf  # when the committed cruise switches to its backup
        self._cert_buffer_m = math.inf  # the buffer the committed cruise was certified with
        self._floor_buffer_m = 0.0  # the fence floor's own buffer (the vertical tube)
        self._adopted_p = start
        self._last_dir: np.ndarray | None = None
        self._nothing_free = False  # the last full search found no free candidate
        self._scan_sign = 0.0  # yaw scan direction when stuck at rest (0: not scanning)
        self._scan_since_s = math.inf  # when the scan in place began
        self.status = PlannerStatus.TAKEOFF
        self._counts = {
            "replans": 0,
            "emergency_stops": 0,
            "backup_stops": 0,
            "reference_shifts": 0,
            "clouds": 0,
        }
        self.last_report: PlanReport | None = None
        self.record_checks = False  # keep the cycle's checked candidates (recordings)
        self._checked: list[tuple[Segments, np.ndarray, np.ndarray]] = []

    # ------------------------------------------------------------------ queries
    @property
    def primitive(self) -> Primitive | PathStop:
        """The primitive in force at the last cloud time (a backup scheduled later is not)."""
        return self._prims[max(bisect.bisect_right(self._from, self._now) - 1, 0)]

    @property
    def counters(self) -> PlannerCounters:
        """Event counts (replans, stops, reference shifts, clouds)."""
        return PlannerCounters(**self._counts)

    @property
    def fence(self) -> tuple[np.ndarray, np.ndarray]:
        """The geofence ``(lo, hi)``, m, W (infinite where none was given)."""
        return self._box

    def goal_reached(self, position: np.ndarray) -> bool:
        """Whether ``position`` ((3,) m, W) is within ``goal_radius_m`` of the goal."""
        return bool(np.linalg.norm(np.asarray(position) - self.goal) <= self.config.goal_radius_m)

    def reference(self, t_s: float) -> Reference:
        """Flat outputs at time ``t_s`` (s): continuous across replans.

        Position m, velocity m/s, acceleration m/s^2, jerk m/s^3 (W) of the primitive in
        force at ``t_s`` (the committed backup from its branch time on); snap is zero
        (cubic primitives); yaw rad and yaw rate rad/s from the rate-limited heading.
        Defined for every t; exact back to the start of the 16th-latest primitive.
        """
        k = bisect.bisect_right(self._from, t_s) - 1
        s = self._prims[max(k, 0)].state(t_s)
        ky = bisect.bisect_right(self._yaw_from, t_s) - 1
        yaw, yaw_rate = self._yaws[max(ky, 0)].at(t_s)
        return Reference(
            position=s[0].copy(),
            velocity=s[1].copy(),
            acceleration=s[2].copy(),
            jerk=s[3].copy(),
            snap=np.zeros(3),
            yaw=yaw,
            yaw_rate=yaw_rate,
        )

    def reference_rows(self, times_s: np.ndarray, out: np.ndarray) -> None:
        """:meth:`reference` at each of ``times_s`` (s) into the rows of ``out`` ((n, 17)).

        A row: position, velocity, acceleration, jerk, snap (3 each, W), yaw, yaw rate (the
        compiled controller step's layout). The same values as :meth:`reference`, without
        a :class:`~tubefly.types.Reference` per control tick.
        """
        times = times_s.tolist()
        n = len(times)
        if n == 0:
            return
        which = [max(bisect.bisect_right(self._from, t) - 1, 0) for t in times]
        start = 0
        while start < n:  # each run of times under one primitive (mostly one run)
            end = n if which[-1] == which[start] else start + 1
            while end < n and which[end] == which[start]:
                end += 1
            prim = self._prims[which[start]]
            if isinstance(prim, Primitive):  # the whole run in one kernel call
                s = prim.segments
                rel = times_s[start:end] - prim.t0_s
                evaluate_segments_rows(rel, s.t, s.p, s.v, s.a, s.j, out, start)
            else:
                for r in range(start, end):
                    out[r, 0:12] = prim.state(times[r]).reshape(12)
            start = end
        out[:, 12:15] = 0.0
        yaws = self._yaws
        ky = [max(bisect.bisect_right(self._yaw_from, t) - 1, 0) for t in times]
        out[:, 15:17] = [yaws[k].at(t) for k, t in zip(ky, times, strict=True)]

    def fence_for(self, buffer_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The box planned positions must stay in with buffer ``buffer_m`` (m), m, W.

        The world box inset by the buffer horizontally; vertically the altitude band
        ``[max(z_min, buffer, floor_buffer), z_max]`` (RTIP.md's band, its floor raised
        to the buffer and to the vertical tube the last cycle was given: the ground is
        an obstacle too, one the camera often has not seen right below a descending
        path, and CASC's vertical bound is often wider than its horizontal one), within
        the box's own z limits inset by the buffer.
        """
        lo, hi = self._box
        b = float(buffer_m)
        key = (b, self._floor_buffer_m)
        hit = self._fence_memo.get(key)
        if hit is not None:
            return hit
        floor = max(self.config.z_min_m, b, lo[2] + b, self._floor_buffer_m)
        flo = np.array([lo[0] + b, lo[1] + b, floor])
        fhi = np.array([hi[0] - b, hi[1] - b, min(self.config.z_max_m, hi[2] - b)])
        if len(self._fence_memo) >= 8:  # the buffer changes with the boundary layer
            self._fence_memo.clear()
        self._fence_memo[key] = (flo, fhi)
        return flo, fhi

    def plan_clear(self, t_s: float, buffer_m: float, *, newest_only: bool = False) -> bool:
        """Whether the committed plan, from ``t_s`` (s) to rest, keeps ``buffer_m`` (m).

        The rest of the plan's path is checked like a candidate (sphere tracing against
        every kept point, and the fence for that buffer), without the observed-space
        cut: it was observed when it was certified. Used before the boundary layer may
        widen (a thicker tube needs a larger buffer along the path already committed
        to), and, against the newest cloud only (``newest_only``: every point reaches the
        map as part of a newest cloud, and each is checked against the plan in force),
        to re-check the plan every cycle.
        """
        plan = self._plan
        base = plan.base
        now = self._prims[max(bisect.bisect_right(self._from, t_s) - 1, 0)]
        on_stop = isinstance(now, PathStop) and now.base is base
        tau = now.sigma_at(t_s) if on_stop else t_s - base.t0_s
        if plan.end_rel - tau <= 1e-6:
            return self._point_clear(self.reference_state(t_s)[0], buffer_m)
        s = base.segments
        fence = self.fence_for(buffer_m)
        pts, length, gap, fence_ok = _plan_samples(
            s.t[None], s.p[None], s.v[None], s.a[None], s.j[None], plan.offset_m, tau,
            plan.end_rel, 33, *fence,
        )  # fmt: skip
        if length < 1e-3:
            return self._point_clear(pts[0], buffer_m)
        if newest_only and isinstance(self.memory, PlannerMap):
            memory = self.memory.newest_only()
            near = self.memory.newest_grid.arrays
            nearest = _nearest_of(pts, buffer_m + gap + 1e-3, *near, GRID_CELL_M)
        else:
            memory = self.memory
            nearest = float(memory.distance(pts, buffer_m + gap + 1e-3).min())
        # most frames: no point anywhere near the samples (spheres between them overlap)
        if fence_ok and nearest > buffer_m + 0.5 * gap:
            return True
        seg = s.translated(plan.offset_m)
        one = Segments(*(x[None] for x in (seg.t, seg.p, seg.v, seg.a, seg.j)))
        res = check_primitives(
            one, np.array([tau]), memory, buffer_m=buffer_m, length_m=length + 0.05,
            config=self.config, observe=np.zeros(1, dtype=bool), fence=fence,
        )  # fmt: skip
        return bool(res.free[0] or res.t_end_rel[0] >= plan.end_rel - 1e-6)

    def checked_paths(self, n: int = 12) -> list[tuple[np.ndarray, bool]]:
        """The last cycle's checked candidates (with ``record_checks``), for recordings.

        Each is ``(path (n, 3) m W, feasible)``, sampled over its certified part.
        """
        out = []
        for seg, t_end, ok in self._checked:
            for i in range(seg.t.shape[0]):
                one = Segments(*(x[i : i + 1] for x in (seg.t, seg.p, seg.v, seg.a, seg.j)))
                rel = np.linspace(0.0, max(float(t_end[i]), 1e-3), n)
                path = segment_positions(one, np.zeros(n, dtype=np.int64), rel)
                out.append((path, bool(ok[i])))
        return out

    def plan_paths(self, t_s: float, n: int = 24) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The committed plan from ``t_s``: ``(primitive up to the branch, backup stop)``.

        Polylines (n, 3) m W, for recordings; None where there is none (the backup is the
        path from the branch to rest, along the primitive).
        """
        plan = self._plan
        base = plan.base
        seg = base.segments.translated(plan.offset_m)
        one = Segments(*(x[None] for x in (seg.t, seg.p, seg.v, seg.a, seg.j)))
        tau = t_s - base.t0_s
        if not np.isfinite(self._branch_s) or base.kind != "cruise":
            return None, None
        branch = min(max(self._branch_s - base.t0_s, tau), plan.end_rel)

        def path(a: float, b: float) -> np.ndarray:
            rel = np.linspace(a, b, n)
            return segment_positions(one, np.zeros(n, dtype=np.int64), rel)

        return path(tau, branch), path(branch, plan.end_rel)

    def _point_clear(self, point: np.ndarray, buffer_m: float) -> bool:
        """Whether a point at rest keeps ``buffer_m`` (m) from the map and the fence."""
        d = float(self.memory.distance(np.asarray(point)[None, :], buffer_m + 1.0)[0])
        lo, hi = self.fence_for(buffer_m)
        inside = bool(np.all(point >= lo - 1e-9) and np.all(point <= hi + 1e-9))
        return d >= buffer_m and (inside or self.status is PlannerStatus.TAKEOFF)

    # -------------------------------------------------------------------- cycle
    def on_cloud(
        self,
        t_s: float,
        points_world: np.ndarray,
        est: State,
        buffer_m: float,
        *,
        view: DepthView | None = None,
        force_replan: bool = False,
        floor_buffer_m: float = 0.0,
        layer_can_thin: bool = False,
    ) -> PlanReport:
        """One planning cycle on a new cloud.

        Args:
            t_s: cloud time, s (non-decreasing between calls).
            points_world: (n, 3) obstacle points, m, W (built with the estimated pose).
            est: the flight software's state estimate (its position for the jump check,
                its heading for the field of view).
            buffer_m: collision buffer, m (:func:`~tubefly.planning.tube.collision_buffer`).
            view: the depth image the cloud came from, with its (estimated) camera
                pose: the record of free space (:class:`~tubefly.planning.map.DepthView`).
            force_replan: ignore the current primitive and search afresh (benchmarks).
            floor_buffer_m: how far above the ground planned positions must stay, m (the
                vehicle's radius plus the controller's vertical bound): the fence's floor
                is at least this (:meth:`fence_for`).
            layer_can_thin: the Phi law can still give a thinner boundary layer (and
                with it a smaller buffer): a backup that takes over then does not block
                the guide's way (a thinner tube may pass where this one could not).
        """
        wall0 = time.perf_counter()
        self._now = float(t_s)
        self._floor_buffer_m = float(floor_buffer_m)
        self._checked = []
        self._counts["clouds"] += 1
        yaw = float(yaw_of(np.asarray(est.quat)))
        if isinstance(self.memory, PlannerMap):
            self.memory.add(t_s, points_world, np.asarray(est.position), yaw, view=view)
        else:
            self.memory.add(t_s, points_world, np.asarray(est.position), yaw)
        state = self.reference_state(t_s)
        shifted = self._shift_if_jumped(t_s, est, state[0])
        if shifted:
            state = self.reference_state(t_s)
        replanned = False
        search = _Search()
        blocked = False
        if self.status is PlannerStatus.TAKEOFF and t_s >= self._takeoff_end_s:
            self.status = PlannerStatus.CRUISE
        if self.status is PlannerStatus.CRUISE and t_s >= self._branch_s:
            self.status = PlannerStatus.BACKUP_STOP  # the committed backup took over
            self._counts["backup_stops"] += 1
            if self._toward is not None and self.config.guide_block_s > 0.0 and not layer_can_thin:
                ahead = np.array([self._toward[0], self._toward[1], 0.0])
                n_a = _norm(ahead)
                if n_a > 1e-9:
                    spot = state[0] + ahead / n_a * self.config.guide_block_ahead_m
                    self._blocked_spots.append((t_s + self.config.guide_block_s, spot))
        if self.status is PlannerStatus.GOAL_STOP and t_s >= self.primitive.end_s:
            if self.goal_reached(state[0]):
                self.status = PlannerStatus.GOAL_REACHED
            else:
                self.status = PlannerStatus.CRUISE
                self._branch_s = math.inf  # at rest: nothing scheduled
        moving = (
            PlannerStatus.CRUISE,
            PlannerStatus.BACKUP_STOP,
            PlannerStatus.EMERGENCY_STOP,
        )
        if self.status in moving:
            if self._goal_stop(t_s, state, buffer_m):
                replanned = True
            else:
                replanned, search, blocked = self._replan(
                    t_s, state, est, buffer_m, force_replan or shifted
                )
        self._set_yaw(t_s, self.reference_state(t_s))
        if replanned:
            self._counts["replans"] += 1
        cruising = self.status is PlannerStatus.CRUISE
        prim = self.primitive
        direction = prim.direction.copy() if cruising else np.zeros(3)
        goal_dir = self.goal - state[0]
        gn = _norm(goal_dir)
        detour = cruising and (gn == 0.0 or float(direction @ goal_dir) / gn < 1.0 - 1e-9)
        report = PlanReport(
            t_s=float(t_s),
            latency_ms=(time.perf_counter() - wall0) * 1e3,
            replanned=replanned,
            emergency=self.status in (PlannerStatus.EMERGENCY_STOP, PlannerStatus.BACKUP_STOP),
            n_candidates_checked=search.n_checked,
            direction=direction,
            goal_path_clear=search.goal_free,
            status=self.status.value,
            buffer_m=float(buffer_m),
            clear_length_m=search.clear_m if cruising else 0.0,
            clear_until_s=prim.t0_s + search.t_end_rel if cruising else float(t_s),
            reference_shifted=shifted,
            detour=bool(detour),
            blocked=blocked,
            branch_s=self._branch_s if cruising else float(t_s),
        )
        self.last_report = report
        return report

    _now = -math.inf

    def reference_state(self, t_s: float) -> np.ndarray:
        """``(4, 3)`` reference position, velocity, acceleration, jerk at ``t_s`` (s)."""
        k = bisect.bisect_right(self._from, t_s) - 1
        return self._prims[max(k, 0)].state(t_s)

    # -------------------------------------------------------------- the steps
    def _shift_if_jumped(self, t_s: float, est: State, p_ref: np.ndarray) -> bool:
        """RTIP.md: if the estimate is > 0.5 m from the reference ``p_ref``, shift by the jump.

        The committed plan (and its backup) moves with it. Not during the take-off (not
        part of R-TIP): the vehicle may still sit on the ground while the climb begins,
        and a shift there would change the cruise altitude.
        """
        if self.status is PlannerStatus.TAKEOFF:
            return False
        delta = np.asarray(est.position, dtype=float) - p_ref
        if _norm(delta) <= self.config.shift_threshold_m:
            return False
        future = [(f, p) for f, p in zip(self._from, self._prims, strict=True) if f > t_s]
        self._push(t_s, self.primitive.translated(delta))
        for f, p in future:
            self._push(f, p.translated(delta))
        self._plan = _Plan(self._plan.base, self._plan.end_rel, self._plan.offset_m + delta)
        self._adopted_p = self._adopted_p + delta
        self._counts["reference_shifts"] += 1
        return True

    def _goal_stop(self, t_s: float, state: np.ndarray, buffer_m: float) -> bool:
        """RTIP.md: stop when the stopping distance reaches the goal distance (stopped?).

        The stop runs along the path being followed (a path stop started before the
        committed backup's branch ends before the backup does, so inside certified
        space); at rest or on a stop already, nothing is started.
        """
        cfg = self.config
        prim = self.primitive
        if self.status is not PlannerStatus.CRUISE or not isinstance(prim, Primitive):
            return False
        speed = _norm(state[1])
        if speed < 1e-3:
            return False
        d_goal = _norm(self.goal - state[0])
        a_t = float(state[1] @ state[2]) / speed
        if (
            stopping_distance_along(speed, a_t, a_stop=cfg.a_stop_mps2, j_max=cfg.j_stop_mps3)
            < d_goal
        ):
            return False  # the stop along the path covers exactly this distance
        stop = PathStop.along(prim, t_s, a_stop=cfg.a_stop_mps2, j_max=cfg.j_stop_mps3)
        self._push(t_s, stop)
        self._plan = _Plan(prim, stop.sigma_at(stop.end_s), np.zeros(3))
        self._branch_s = math.inf
        self._adopted_p = state[0].copy()
        self.status = PlannerStatus.GOAL_STOP
        return True

    def _replan(
        self,
        t_s: float,
        state: np.ndarray,
        est: State,
        buffer_m: float,
        force: bool,
    ) -> tuple[bool, _Search, bool]:
        """Steps 4-8: sample, cost, build, check, select; commit with a backup, or not.

        Returns ``(replanned, search, blocked)``: blocked when no candidate could be
        committed to (the plan in force, certified, goes on).
        """
        cfg = self.config
        p = state[0]
        to_goal = self.goal - p
        d_goal = _norm(to_goal)
        g = to_goal / max(d_goal, 1e-9)
        if self._guide is not None:  # the way round what the map holds (guide.py)
            pts = None
            if self._guide.due(t_s):
                pts = self.memory.points()
                pts = pts[(pts[:, 2] >= cfg.z_min_m) & (pts[:, 2] <= cfg.z_max_m + buffer_m)]
                self._blocked_spots = [b for b in self._blocked_spots if b[0] > t_s]
                if self._blocked_spots:
                    spots = np.array([b[1] for b in self._blocked_spots])
                    spots[:, 2] = 0.5 * (cfg.z_min_m + cfg.z_max_m)
                    pts = np.vstack([pts, spots])
            guided = self._guide.direction(t_s, p, pts, buffer_m)
            if guided is not None:
                g = guided
        self._toward = g
        yaw_cam = float(yaw_of(np.asarray(est.quat, dtype=float)))
        sampled = sample_directions(yaw_cam, cfg)
        goal_dir = goal_candidate(g, yaw_cam, cfg)
        with_goal = goal_dir is not None
        current = self.primitive
        # the current direction too (not in RTIP.md): from a state on its profile the
        # same velocity change continues it exactly, so extending it steps no jerk
        with_current = isinstance(current, Primitive) and current.kind == "cruise"
        n_sampled = len(sampled)
        dirs = np.empty((int(with_goal) + n_sampled + int(with_current), 3))
        dirs[int(with_goal) : int(with_goal) + n_sampled] = sampled
        if goal_dir is not None:
            dirs[0] = goal_dir
        if with_current:
            dirs[-1] = current.direction
        costs = direction_costs(dirs, g, self._last_dir, cfg)
        if with_goal:
            costs[0] = 0.0
        stuck = self._stuck(t_s, state)
        if not with_goal and d_goal < cfg.sensor_range_m and not stuck:
            # the goal is near but out of view: come to rest and turn toward it (yaw); stuck
            # on a stop (scanning), the directions in view are searched, for a way round
            return self._stop_to_turn(t_s, state), _Search(), False
        speeds = direction_speeds(dirs, g, approach_speed(d_goal, cfg), cfg)
        cands = build_candidates(state, dirs, cfg, speed_mps=speeds)
        # stuck at rest, a short hop is no way out: a candidate must be certified for
        # escape_min_m (or to the goal), less as the scan in place turns, nothing after
        # a full circle (a dead end's way out is behind it; across it is a short hop)
        min_clear = 0.0
        if stuck:
            turned = max(t_s - self._scan_since_s, 0.0) * cfg.yaw_rate_max_radps
            min_clear = cfg.escape_min_m * max(1.0 - turned / (2.0 * math.pi), 0.0)
            min_clear = min(min_clear, max(d_goal - 0.5 * cfg.goal_radius_m, 0.0))
        # the range that can be certified (a sample's disc must lie within the camera's
        # range), past the goal too: a goal stop may run beyond it
        length = max(cfg.sensor_range_m - self._observed_margin(buffer_m), 1.0)
        current = self.primitive
        # a plan is lost only when new points enter the buffer it was certified with (past
        # the map's noise): a buffer that grew since (the tube widens with the budget's K
        # as the vehicle accelerates) makes the search look for a new plan, never an
        # uncertified stop of a plan whose backup is certified
        plan_buffer = min(buffer_m, self._cert_buffer_m)
        plan_ok = self.plan_clear(t_s, plan_buffer - cfg.map_noise_tolerance_m, newest_only=True)
        flown = _norm(p - self._adopted_p)
        keep_ok = (
            not force
            and plan_ok
            and self.status is PlannerStatus.CRUISE
            and isinstance(current, Primitive)
            and current.kind == "cruise"
            and flown < cfg.mem_distance_m
            and self._branch_s - t_s > cfg.replan_lead_s
        )
        cur_cost = math.inf
        if keep_ok:
            assert isinstance(current, Primitive)
            cur_cost = float(
                direction_costs(current.direction[None, :], g, current.direction, cfg)[0]
            )
        # starting inside the buffer (a point that came closer than it, within the
        # tolerance above, or a vehicle shifted there): candidates may not get closer
        # (capped at buffer + 0.5 m: from there on the buffer is kept whatever the distance)
        start_clear = float(self.memory.distance(p[None, :], buffer_m + 0.5)[0])
        check_buffer = min(buffer_m, max(start_clear - 1e-3, 0.0))
        search = self._search(
            cands, costs, with_goal, keep_ok, cur_cost, check_buffer, length, min_clear
        )
        # nothing can be committed to at these speeds while moving: the same directions,
        # slower (a slower candidate's backup needs less certified length)
        speed = _norm(state[1])
        tried = speeds
        for factor in cfg.slow_factors if speed >= cfg.slow_min_speed_mps else ():
            if search.chosen is not None:
                break
            slower = np.maximum(factor * speeds, np.minimum(speeds, cfg.slow_min_speed_mps))
            if np.array_equal(slower, tried):
                continue
            tried = slower
            cands = build_candidates(state, dirs, cfg, speed_mps=slower)
            search = self._search(
                cands, costs, with_goal, keep_ok, cur_cost, check_buffer, length, min_clear
            )
        if search.chosen == -1:  # keep the current primitive
            return False, search, False
        extends = t_s + search.backup_rel > self._branch_s + cfg.replan_min_gain_s
        if (
            search.chosen is not None
            and not keep_ok
            and plan_ok
            and self.status is PlannerStatus.CRUISE
            and isinstance(current, Primitive)
            and current.kind == "cruise"
            and not force
            and not extends
        ):
            # the current plan still holds and the new candidate would not commit further:
            # keep the plan (each switch steps the jerk, and with it the attitude rate);
            # the report then certifies nothing new of the primitive followed
            kept = _Search(chosen=-1, n_checked=search.n_checked, goal_free=search.goal_free)
            kept.clear_all = search.clear_all
            return False, kept, False
        if search.chosen is not None:
            k = search.chosen
            seg = Segments(*(x[k] for x in (cands.t, cands.p, cands.v, cands.a, cands.j)))
            prim = Primitive(float(t_s), seg, "cruise", dirs[k].copy())
            self._adopt_with_backup(t_s, prim, state, search.backup_rel)
            self._cert_buffer_m = check_buffer
            self._last_dir = dirs[k].copy()
            self.status = PlannerStatus.CRUISE
            return True, search, False
        if plan_ok:
            if self.status is PlannerStatus.CRUISE and self._at_rest(t_s, state):
                # at rest at the end of its plan (a goal stop or a stop to turn) with no
                # way on: stuck, so the scan in place begins (it would wait forever)
                self.status = PlannerStatus.BACKUP_STOP
            return False, search, True  # the certified plan (and its backup) goes on
        # the map changed under the plan: R-TIP's emergency stop, uncertified
        stopped = self._emergency_stop(t_s, state, cands, dirs, search, buffer_m)
        return stopped, search, True

    def _stuck(self, t_s: float, state: np.ndarray) -> bool:
        """Whether the vehicle rests at the end of a stop (its backup or an emergency one)."""
        return self.status in (
            PlannerStatus.EMERGENCY_STOP,
            PlannerStatus.BACKUP_STOP,
        ) and self._at_rest(t_s, state)

    def _at_rest(self, t_s: float, state: np.ndarray) -> bool:
        """Whether the reference rests at the end of the primitive in force."""
        return t_s >= self.primitive.end_s and _norm(state[1]) < 1e-3

    def _observed_margin(self, buffer_m: float) -> float:
        """The disc around a sample that must be seen free for it to be observed, m."""
        cfg = self.config
        return cfg.observed_margin_fraction * buffer_m if cfg.observed_only else 0.0

    def _stop_to_turn(self, t_s: float, state: np.ndarray) -> bool:
        """Near the goal with the goal out of view: stop along the path (stopped?).

        Not in RTIP.md, whose candidates span only the field of view: a vehicle next to
        the goal but facing past it circles it. Here it stops along the path it follows
        (within the committed backup's reach: a stop started earlier ends earlier on
        the path) and, at rest, :meth:`_set_yaw` turns it toward the goal.
        """
        cfg = self.config
        prim = self.primitive
        if _norm(state[1]) < 1e-3 or not isinstance(prim, Primitive):
            return False
        stop = PathStop.along(prim, t_s, a_stop=cfg.a_stop_mps2, j_max=cfg.j_stop_mps3)
        end_rel = stop.sigma_at(stop.end_s)
        if end_rel > self._plan.end_rel + 1e-9 or self._plan.base is not prim:
            return False  # the committed backup stops it in certified space anyway
        self._push(t_s, stop)
        self._plan = _Plan(prim, end_rel, self._plan.offset_m)
        self._branch_s = math.inf
        self._adopted_p = state[0].copy()
        return True

    def _adopt_with_backup(
        self, t_s: float, prim: Primitive, state: np.ndarray, backup_rel: float
    ) -> None:
        """Follow ``prim`` from ``t_s``, and its backup stop from ``t_s + backup_rel``."""
        cfg = self.config
        self._push(t_s, prim)
        self._adopted_p = state[0].copy()
        t_b = float(t_s) + max(float(backup_rel), 0.0)
        stop = PathStop.along(prim, t_b, a_stop=cfg.a_stop_mps2, j_max=cfg.j_stop_mps3)
        if t_b > t_s:
            self._push(t_b, stop)
        else:
            self._push(t_s, stop)
        self._plan = _Plan(prim, stop.sigma_at(stop.end_s), np.zeros(3))
        self._branch_s = t_b

    def _emergency_stop(
        self,
        t_s: float,
        state: np.ndarray,
        cands: Segments,
        dirs: np.ndarray,
        search: _Search,
        buffer_m: float,
    ) -> bool:
        """The plan is no longer certified: stop along the path with the most room.

        RTIP.md decelerates each axis to rest, unchecked. Here the stop follows a path
        (:class:`~tubefly.planning.primitives.PathStop`), the one with the most room
        (clear length minus stopping distance; stops ending outside the altitude band
        only as a last resort): the path being followed or a candidate's (all were just
        checked). At rest the per-axis stop (a hold) is used. Only new points inside a
        committed plan's buffer lead here (a wrong map: a pose error, a late return).
        """
        cfg = self.config
        current = self.primitive
        options: list[tuple[float, Primitive | PathStop]] = []
        if _norm(state[1]) > 1e-3:
            if isinstance(current, PathStop):  # go on decelerating along it
                options.append((self._stop_room(current, t_s, buffer_m), current))
            elif current.kind == "cruise":
                along = PathStop.along(current, t_s, a_stop=cfg.a_stop_mps2, j_max=cfg.j_stop_mps3)
                options.append((self._stop_room(along, t_s, buffer_m), along))
            for k, clear in search.clear_all.items():
                seg = Segments(*(x[k] for x in (cands.t, cands.p, cands.v, cands.a, cands.j)))
                cand = Primitive(float(t_s), seg, "cruise", dirs[k].copy())
                along = PathStop.along(cand, t_s, a_stop=cfg.a_stop_mps2, j_max=cfg.j_stop_mps3)
                options.append((clear - along.path_length_bound(), along))
        scored = []
        for room, option in options:
            z_end = option.state(option.end_s)[0][2]
            in_band = cfg.z_min_m <= z_end <= cfg.z_max_m
            scored.append((room if in_band else room - 100.0, option))
        fallback = stop_primitive(t_s, state, cfg)
        best = max(scored, key=lambda x: x[0], default=(-math.inf, fallback))
        choice = best[1]
        self._push(t_s, choice)
        base = choice.base if isinstance(choice, PathStop) else choice
        end_rel = (
            choice.sigma_at(choice.end_s)
            if isinstance(choice, PathStop)
            else (choice.end_s - choice.t0_s)
        )
        self._plan = _Plan(base, end_rel, np.zeros(3))
        self._branch_s = math.inf
        self._cert_buffer_m = math.inf  # uncertified: checked with the buffer of the day
        self._adopted_p = state[0].copy()
        if self.status is not PlannerStatus.EMERGENCY_STOP:
            self._counts["emergency_stops"] += 1
        self.status = PlannerStatus.EMERGENCY_STOP
        return True

    def _stop_room(self, stop: PathStop, t_s: float, buffer_m: float) -> float:
        """Clear length along the rest of a stop's path minus the length still to go, m."""
        base = stop.base.segments.translated(stop.offset_m)
        tau0 = stop.sigma_at(t_s)
        rest = stop.path_length_bound(from_s=t_s)
        if rest < 1e-3:
            return math.inf
        seg = Segments(*(x[None] for x in (base.t, base.p, base.v, base.a, base.j)))
        res = check_primitives(
            seg, np.array([tau0]), self.memory, buffer_m=buffer_m, length_m=rest,
            config=self.config, observe=np.zeros(1, dtype=bool),
            fence=self.fence_for(buffer_m),
        )  # fmt: skip
        return float(res.clear_m[0]) - rest

    def _search(
        self,
        cands: Segments,
        costs: np.ndarray,
        with_goal: bool,
        keep_current: bool,
        cur_cost: float,
        buffer_m: float,
        length: float,
        min_clear_m: float = 0.0,
    ) -> _Search:
        """Steps 7-8: check candidates in cost order, in batches, and select.

        RTIP.md: candidates are tried in order of increasing cost; the first free one is
        selected, otherwise the one of least finite cost. A candidate is feasible only
        if its backup fits (:func:`~tubefly.planning.check.check_primitives`): a stop
        along it from its start ends inside the certified length (this replaces
        RTIP.md's "collision closer than ``safe_distance``"). The current primitive is
        kept (``keep_current``, already re-checked by :meth:`plan_clear`) unless a
        cheaper candidate is free, so only those are then checked. A candidate certified for
        less than ``min_clear_m`` is infeasible (stuck at rest: ``escape_min_m``). The goal
        candidate (index 0 when ``with_goal``) is always in the first batch (the clear-path Phi
        law needs to know whether it is free). After a search that found no free
        candidate, and while stopping, all candidates are checked in one batch.
        """
        hard = self.status is not PlannerStatus.CRUISE or self._nothing_free
        fence = self.fence_for(buffer_m)
        grid = getattr(self.memory, "kernel_inputs", None)
        if grid is not None and not self.record_checks:
            return self._search_compiled(
                cands, costs, with_goal, keep_current, cur_cost, buffer_m, length,
                min_clear_m, hard, fence,
            )  # fmt: skip
        out = _Search()
        cache: dict[int, tuple[bool, float, float, float, float]] = {}
        sizes = iter([] if hard else [*self.config.batch_sizes])

        def next_size() -> int:
            return next(sizes, len(costs))

        def run(idx: list[int]) -> None:
            """Check candidates ``idx``; fill the cache."""
            sel = np.array(idx, dtype=np.int64)
            res = check_primitives(
                cands,
                np.zeros(len(sel)),
                self.memory,
                buffer_m=buffer_m,
                length_m=length,
                config=self.config,
                fence=fence,
                rows=sel,
            )
            total = candidate_costs(costs[sel], res, config=self.config)
            if min_clear_m > 0.0:
                total = np.where(res.clear_m >= min_clear_m, total, np.inf)
            out.n_checked += len(sel)
            if self.record_checks:
                self._checked.append(
                    (subset_segments(cands, sel), res.t_end_rel, res.free & np.isfinite(total))
                )
            rows = zip(
                idx,
                res.free.tolist(),
                total.tolist(),
                res.clear_m.tolist(),
                res.t_end_rel.tolist(),
                res.backup_t_rel.tolist(),
                strict=True,
            )
            for k, free, cost, clear, t_end, backup in rows:
                cache[k] = (free and math.isfinite(cost), cost, clear, t_end, backup)

        def first_free(order: list[int]) -> int | None:
            for pos, k in enumerate(order):
                if k not in cache:
                    run([m for m in order[pos:] if m not in cache][: next_size()])
                if cache[k][0]:
                    return k
            return None

        def finish(k: int | None) -> _Search:
            out.clear_all = {m: v[2] for m, v in cache.items()}
            if with_goal and 0 in cache:
                out.goal_free = cache[0][0]
            if k is not None:
                out.chosen = k
                out.clear_m, out.t_end_rel, out.backup_rel = cache[k][2:5]
            return out

        order = costs.argsort(kind="stable").tolist()
        if keep_current:
            cost_of = costs.tolist()
            cheaper = [k for k in order if cost_of[k] < cur_cost]
            first = cheaper[: next_size()]
            if with_goal and 0 not in first:
                first = [0, *first]
            if first:
                run(first)
            self._nothing_free = False
            k = first_free(cheaper)
            if k is not None:
                return finish(k)
            finish(None)
            out.chosen = -1
            return out
        k = first_free(order)
        self._nothing_free = k is None
        if k is None:
            finite = [(cache[m][1], m) for m in order if math.isfinite(cache[m][1])]
            k = min(finite)[1] if finite else None
        return finish(k)

    def _search_compiled(
        self,
        cands: Segments,
        costs: np.ndarray,
        with_goal: bool,
        keep_current: bool,
        cur_cost: float,
        buffer_m: float,
        length: float,
        min_clear_m: float,
        hard: bool,
        fence: tuple[np.ndarray, np.ndarray],
    ) -> _Search:
        """:meth:`_search` in one kernel (:func:`_search_grid`), for a map of point grids.

        The same batches, checks and choice as the Python search (which serves other
        memories and ``record_checks``; ``tests/unit/test_rtip.py`` compares the two).
        """
        cfg = self.config
        b = float(buffer_m)
        grids, cell, views, frustum, mode = self.memory.kernel_inputs(cfg)
        sizes = _NO_SIZES if hard else _batch_sizes(cfg.batch_sizes)
        select = (float(min_clear_m), float(cfg.late_collision_weight), float(cfg.sensor_range_m))
        check = (
            _fence_box(fence), b, float(length),
            _kernel_config(cfg, b, getattr(self.memory, "clearing", None)),
            bool(cfg.observed_only), grids, cell, views, frustum, mode,
        )  # fmt: skip
        chosen, found, seq, seq_clear, checked, feasible, clear, t_end, backup = _search_grid(
            cands.t, cands.p, cands.v, cands.a, cands.j,
            np.ascontiguousarray(costs, dtype=np.float64), sizes, bool(keep_current),
            float(cur_cost), bool(with_goal), select, check,
        )  # fmt: skip
        out = _Search(n_checked=len(seq))
        out.clear_all = dict(zip(seq.tolist(), seq_clear.tolist(), strict=True))
        if with_goal and checked[0]:
            out.goal_free = bool(feasible[0])
        if keep_current:
            self._nothing_free = False
        else:
            self._nothing_free = not found
        if chosen >= 0:
            out.chosen = int(chosen)
            out.clear_m, out.t_end_rel = float(clear[chosen]), float(t_end[chosen])
            out.backup_rel = float(backup[chosen])
        elif chosen == -1:
            out.chosen = -1
        return out

    def _push(self, t_s: float, prim: Primitive | PathStop) -> None:
        """Follow ``prim`` from ``t_s`` on, dropping whatever was scheduled from then."""
        while len(self._from) > 1 and self._from[-1] >= t_s:
            self._from.pop()
            self._prims.pop()
        self._from.append(float(t_s))
        self._prims.append(prim)
        if len(self._from) > _HISTORY:
            del self._from[:-_HISTORY], self._prims[:-_HISTORY]
            self._from[0] = -math.inf

    def _set_yaw(self, t_s: float, ref_state: np.ndarray) -> None:
        """Yaw toward the motion (RTIP.md); when stuck at rest on a stop, scan.

        ``ref_state``: the reference state at ``t_s`` (:meth:`reference_state`).

        Scanning (not in RTIP.md): at rest after a stop with every candidate blocked,
        R-TIP would wait forever, as its candidates only span the field of view;
        turning in place at the yaw-rate limit (toward the goal's side first) brings
        new directions into view until one is feasible.
        """
        cfg = self.config
        yaw_now, _ = self._yaws[-1].at(t_s)
        velocity = ref_state[1]
        stuck = self._stuck(t_s, ref_state)
        p = ref_state[0]
        to_goal = self.goal - p
        toward = to_goal if self._toward is None else self._toward
        goal_heading = math.atan2(toward[1], toward[0])
        turn = (
            self.status is PlannerStatus.CRUISE
            and _norm(velocity) < 1e-3
            and _norm(to_goal) < cfg.sensor_range_m
            # well into the view, not to its edge (where the estimate's noise keeps it out)
            and abs(wrap_angle(goal_heading - yaw_now)) > 0.5 * math.radians(cfg.hfov_deg) - 0.2
        )
        if turn:  # at rest near the goal: face it (not in RTIP.md, see _stop_to_turn)
            err = wrap_angle(goal_heading - yaw_now)
            rate = math.copysign(cfg.yaw_rate_max_radps, err)
            seg = YawSegment(t_s, yaw_now, rate, t_s + err / rate)
        elif stuck:
            if self._scan_sign == 0.0:
                err = wrap_angle(goal_heading - yaw_now)
                self._scan_sign = 1.0 if err >= 0.0 else -1.0
                self._scan_since_s = float(t_s)
            rate = self._scan_sign * cfg.yaw_rate_max_radps
            seg = YawSegment(t_s, yaw_now, rate, t_s + 0.5)
        else:
            self._scan_sign, self._scan_since_s = 0.0, math.inf
            seg = yaw_segment(t_s, yaw_now, velocity, cfg)
        if self._yaw_from[-1] == t_s:
            self._yaws[-1] = seg
        else:
            self._yaw_from.append(float(t_s))
            self._yaws.append(seg)
        if len(self._yaw_from) > _HISTORY:
            del self._yaw_from[:-_HISTORY], self._yaws[:-_HISTORY]
            self._yaw_from[0] = -math.inf
