"""The R-TIP local planner, written as its named steps.

Lopez & How, "Aggressive 3-D collision avoidance for high-speed navigation", ICRA 2017
(R-TIP), flown as the local planner of Lopez, Slotine, How, "Robust Collision Avoidance
via Sliding Control", ICRA 2018, Sec. VII-A, at 5 m/s. The facts implemented here are
those of ``RTIP.md``; each step cites the fact it implements, and every deviation says
why. Frames: world W (x toward the goal, y left, z up); SI units.

One planning cycle (:meth:`RtipPlanner.on_cloud`, once per depth frame):

1. **memory**: the cloud (world-frame points, m) becomes the newest k-d tree, and is
   stored if the last stored one is 1 s old and the camera has moved or turned since
   (:class:`~tubefly.planning.memory.CloudMemory`).
2. **reference state**: the planner's own reference (p, v, a, j) at the cloud time; if
   the state estimate is more than 0.5 m from it, the reference is shifted by the jump
   and a replan is forced (:meth:`RtipPlanner._shift_if_jumped`).
3. **goal capture**: stop when the stopping distance reaches the goal distance.
4. **sample directions** over the field of view (:func:`sample_directions`), and the
   goal direction when it is inside it (:func:`goal_in_view`).
5. **cost** them against the goal (:func:`direction_costs`).
6. **primitive** of each (:func:`build_candidates`).
7. **check** against the memory by (batched) sphere tracing (:func:`check_primitives`)
   and the altitude band (:func:`within_altitude_band`), in cost order and in batches,
   stopping at the first free one (:meth:`RtipPlanner._search`).
8. **select** (:func:`candidate_costs`): keep the current primitive while it stays clear,
   the distance flown on it is below ``mem_distance`` and no new candidate beats it;
   otherwise the first free candidate; otherwise the least finite cost; otherwise an
   **emergency stop**.
9. **yaw** toward the direction of motion, rate-limited (:func:`yaw_segment`); when
   stuck at rest in an emergency stop, turn in place to look for a way out.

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
- A collision closer than ``max(safe_distance, d_stop + stop_margin)`` is infeasible,
  d_stop the jerk-limited stopping distance along the path from the current speed and
  tangential acceleration (RTIP.md: ``safe_distance`` = 3 m). From 5 m/s the stop
  (j = 10, a = 8) needs 3.5 m, more than 3 m, so the fixed threshold can commit to a
  path it cannot stop on.
- The emergency stop slows down **along** a checked path
  (:class:`~tubefly.planning.primitives.PathStop`): the one, among the path being
  followed and the candidates just checked, with the most clear length beyond the
  stopping distance. RTIP.md decelerates each axis to rest, unchecked, which goes
  straight on where the path turns: turning away from a pole that then blocked the
  turn, such a stop ran into it. An ongoing stop is kept unless its path is blocked and
  another has room. The goal stop stays per axis (straight toward the goal).
- The vertical part of the cost uses the difference of elevation angles (RTIP.md: the
  angle between the x-z projections). They are the same when heading along x; the
  elevation form stays meaningful for any heading.
- Altitude band: a primitive may not leave ``[max(z_min, buffer), z_max]`` along its
  checked length, or, if it starts outside (after a reference shift, say), go further
  out. The floor is raised to the buffer because the ground is an obstacle the camera
  has often not seen below a descending path (with z_min = 0.2 m and a 0.47 m buffer,
  descending candidates looked free, then hit the ground points a few frames later).
  The band applies to the planned positions only: the take-off from the ground
  (z = 0) is not checked against it.
- Unobserved space is unknown, not free (``observed_only``): a path counts as clear
  only as far as some cloud's view (horizontal field of view and range of the camera
  pose it was taken from) has covered it; beyond, as a collision there. RTIP.md takes
  everything not seen as free; with the yaw lagging a turn (1 rad/s), the path ahead
  then ran out of the field of view and into a pole no cloud had shown. The primitive
  being followed (and an ongoing stop) was certified with what was seen when it was
  adopted and is re-checked against new points only.
- Directions are sampled in the level frame of the **estimated** heading (the camera
  sees where the vehicle points), not the full attitude: the pitch of forward flight
  would tilt the candidates toward the ground.
- The soft jerk (5 m/s^3) is used for a small change only when it cannot overshoot
  (:mod:`tubefly.planning.primitives`).
- Memory: a cloud is stored (at most once a second, as RTIP.md says) only once the
  camera has moved 0.5 m or turned 15 deg since the last stored one; a vehicle hovering
  for 4 s otherwise forgets the poles beside it.
- Stuck at rest in an emergency stop (every candidate blocked), the vehicle turns in
  place at the yaw-rate limit to bring new directions into view; R-TIP would wait.

- The distance to the obstacles is the nearest stored point's (K = 1), not RTIP.md's
  RMS of the K = 10 nearest: the RMS exceeds the nearest-point distance (by up to a few
  cm where a pole's flank is seen at a grazing angle), so a path checked with it can pass
  closer than the buffer, which breaks the tube guarantee the buffer stands for. Over
  world 1, seeds 0-19, both winds, CASC collided once with K = 10 (seed 8, sine) and
  never with K = 1. ``knn_k = 10`` gives the authors' distance back.

What the point-cloud knowledge cannot give: the planner keeps the buffer from the
*stored points*, not from the obstacles' surfaces: a pole's far side is never seen, and
what fell out of the 4-cloud memory is forgotten.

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

from tubefly.planning.candidates import (
    build_candidates,
    direction_costs,
    goal_in_view,
    sample_directions,
    subset_segments,
)
from tubefly.planning.check import check_primitives, within_altitude_band
from tubefly.planning.config import PlannerConfig, PlannerCounters, PlannerStatus, PlanReport
from tubefly.planning.memory import CloudMemory
from tubefly.planning.primitives import (
    PathStop,
    Primitive,
    Segments,
    stopping_distance_along,
)
from tubefly.planning.select import candidate_costs, stop_primitive, stopping_distance
from tubefly.planning.yaw import YawSegment, yaw_segment
from tubefly.rotation import wrap_angle, yaw_of
from tubefly.types import Reference, State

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
    clear_all: dict[int, float] = field(default_factory=dict)  # candidate -> clear, m


class RtipPlanner:
    """R-TIP local planner: point clouds in, a continuous reference out.

    Args:
        config: planner parameters.
        start_position: (3,) where the vehicle starts (landed), m, W.
        goal: (3,) goal position, m, W.
        start_yaw: initial heading, rad.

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
    ) -> None:
        self.config = config
        self.goal = np.asarray(goal, dtype=float).reshape(3).copy()
        start = np.asarray(start_position, dtype=float).reshape(3).copy()
        self.memory = CloudMemory(
            n_stored=config.memory_clouds,
            store_period_s=config.memory_period_s,
            k=config.knn_k,
            min_motion_m=config.memory_min_motion_m,
            min_turn_rad=config.memory_min_turn_rad,
        )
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
        self._adopted_p = start
        self._last_dir: np.ndarray | None = None
        self._nothing_free = False  # the last full search found no free candidate
        self._scan_sign = 0.0  # yaw scan direction when stuck at rest (0: not scanning)
        self.status = PlannerStatus.TAKEOFF
        self._counts = {"replans": 0, "emergency_stops": 0, "reference_shifts": 0, "clouds": 0}
        self.last_report: PlanReport | None = None

    # ------------------------------------------------------------------ queries
    @property
    def primitive(self) -> Primitive | PathStop:
        """The primitive followed now (the latest one adopted)."""
        return self._prims[-1]

    @property
    def counters(self) -> PlannerCounters:
        """Event counts (replans, emergency stops, reference shifts, clouds)."""
        return PlannerCounters(**self._counts)

    def goal_reached(self, position: np.ndarray) -> bool:
        """Whether ``position`` ((3,) m, W) is within ``goal_radius_m`` of the goal."""
        return bool(np.linalg.norm(np.asarray(position) - self.goal) <= self.config.goal_radius_m)

    def reference(self, t_s: float) -> Reference:
        """Flat outputs at time ``t_s`` (s): continuous across replans.

        Position m, velocity m/s, acceleration m/s^2, jerk m/s^3 (W) of the primitive in
        force at ``t_s``; snap is zero (cubic primitives); yaw rad and yaw rate rad/s
        from the rate-limited heading. Defined for every t; exact back to the start of
        the 16th-latest primitive (the controller asks for the present; earlier times
        get the oldest kept primitive's start state).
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

    # -------------------------------------------------------------------- cycle
    def on_cloud(
        self,
        t_s: float,
        points_world: np.ndarray,
        est: State,
        buffer_m: float,
        *,
        force_replan: bool = False,
    ) -> PlanReport:
        """One planning cycle on a new cloud.

        Args:
            t_s: cloud time, s (non-decreasing between calls).
            points_world: (n, 3) obstacle points, m, W (built with the estimated pose).
            est: the flight software's state estimate (its position for the jump check,
                its heading for the field of view).
            buffer_m: collision buffer, m (:func:`~tubefly.planning.tube.collision_buffer`).
            force_replan: ignore the current primitive and search afresh (benchmarks).
        """
        wall0 = time.perf_counter()
        cfg = self.config
        self._counts["clouds"] += 1
        self.memory.add(
            t_s, points_world, np.asarray(est.position), float(yaw_of(np.asarray(est.quat)))
        )
        shifted = self._shift_if_jumped(t_s, est)
        state = self._prims[-1].state(t_s)
        replanned = False
        search = _Search()
        if self.status is PlannerStatus.TAKEOFF and t_s >= self._takeoff_end_s:
            self.status = PlannerStatus.CRUISE
        if self.status is PlannerStatus.GOAL_STOP and t_s >= self._prims[-1].end_s:
            if self.goal_reached(state[0]):
                self.status = PlannerStatus.GOAL_REACHED
            else:
                self.status = PlannerStatus.CRUISE
        if self.status in (PlannerStatus.CRUISE, PlannerStatus.EMERGENCY_STOP):
            stop = stop_primitive(t_s, state, cfg)
            d_goal = float(np.linalg.norm(self.goal - state[0]))
            if stopping_distance(stop) >= d_goal:
                # RTIP.md: stop when the stopping distance reaches the goal distance
                self._adopt(t_s, stop, state)
                self.status = PlannerStatus.GOAL_STOP
                replanned = True
            else:
                replanned, search = self._replan(
                    t_s, state, est, buffer_m, stop, force_replan or shifted
                )
        v_now = self._prims[-1].state(t_s)[1]
        self._set_yaw(t_s, v_now)
        if replanned:
            self._counts["replans"] += 1
        prim = self._prims[-1]
        cruising = self.status is PlannerStatus.CRUISE
        direction = prim.direction.copy() if cruising else np.zeros(3)
        goal_dir = self.goal - state[0]
        gn = float(np.linalg.norm(goal_dir))
        detour = cruising and (gn == 0.0 or float(direction @ goal_dir) / gn < 1.0 - 1e-9)
        report = PlanReport(
            t_s=float(t_s),
            latency_ms=(time.perf_counter() - wall0) * 1e3,
            replanned=replanned,
            emergency=self.status is PlannerStatus.EMERGENCY_STOP,
            n_candidates_checked=search.n_checked,
            direction=direction,
            goal_path_clear=search.goal_free,
            status=self.status.value,
            buffer_m=float(buffer_m),
            clear_length_m=search.clear_m if cruising else 0.0,
            clear_until_s=prim.t0_s + search.t_end_rel if cruising else float(t_s),
            reference_shifted=shifted,
            detour=bool(detour),
        )
        self.last_report = report
        return report

    # -------------------------------------------------------------- the steps
    def _shift_if_jumped(self, t_s: float, est: State) -> bool:
        """RTIP.md: if the estimate is > 0.5 m from the reference, shift by the jump.

        Not during the take-off (not part of R-TIP): the vehicle may still sit on the
        ground while the climb begins, and a shift there would change the cruise
        altitude.
        """
        if self.status is PlannerStatus.TAKEOFF:
            return False
        p_ref = self._prims[-1].state(t_s)[0]
        delta = np.asarray(est.position, dtype=float) - p_ref
        if float(np.linalg.norm(delta)) <= self.config.shift_threshold_m:
            return False
        self._push(t_s, self._prims[-1].translated(delta))
        self._adopted_p = self._adopted_p + delta
        self._counts["reference_shifts"] += 1
        return True

    def _replan(
        self,
        t_s: float,
        state: np.ndarray,
        est: State,
        buffer_m: float,
        stop: Primitive,
        force: bool,
    ) -> tuple[bool, _Search]:
        """Steps 4-8: sample, cost, build, check, select (or stop).

        Returns ``(replanned, search)``.
        """
        cfg = self.config
        p = state[0]
        to_goal = self.goal - p
        d_goal = float(np.linalg.norm(to_goal))
        g = to_goal / d_goal
        yaw_cam = float(yaw_of(np.asarray(est.quat, dtype=float)))
        dirs = sample_directions(yaw_cam, cfg)
        with_goal = goal_in_view(g, yaw_cam, cfg)
        if with_goal:
            dirs = np.vstack([g[None, :], dirs])
        costs = direction_costs(dirs, g, self._last_dir, cfg)
        if with_goal:
            costs[0] = 0.0
        cands = build_candidates(state, dirs, cfg)
        length = min(cfg.sensor_range_m, d_goal)
        # a stop along the path from the current speed must fit before any collision
        speed = float(np.linalg.norm(state[1]))
        d_stop = stopping_distance_along(
            speed,
            float(state[1] @ state[2]) / speed if speed > 1e-9 else 0.0,
            a_stop=cfg.a_stop_mps2,
            j_max=cfg.j_stop_mps3,
        )
        safe = max(cfg.safe_distance_m, d_stop + cfg.stop_margin_m)

        current = self._prims[-1]
        flown = float(np.linalg.norm(p - self._adopted_p))
        keep_ok = (
            not force
            and self.status is PlannerStatus.CRUISE
            and current.kind == "cruise"
            and flown < cfg.mem_distance_m
        )
        cur_cost = math.inf
        if keep_ok:
            cur_cost = float(
                direction_costs(current.direction[None, :], g, current.direction, cfg)[0]
            )
        search = self._search(
            t_s,
            cands,
            costs,
            with_goal,
            current if keep_ok else None,
            cur_cost,
            buffer_m,
            length,
            safe,
        )
        if search.chosen == -1:  # keep the current primitive
            return False, search
        if search.chosen is not None:
            k = search.chosen
            seg = Segments(*(x[k] for x in (cands.t, cands.p, cands.v, cands.a, cands.j)))
            prim = Primitive(float(t_s), seg, "cruise", dirs[k].copy())
            self._adopt(t_s, prim, state)
            self._last_dir = dirs[k].copy()
            self.status = PlannerStatus.CRUISE
            return True, search
        # nothing feasible: emergency stop (RTIP.md)
        return self._emergency_stop(t_s, state, cands, dirs, search, stop, buffer_m), search

    def _emergency_stop(
        self,
        t_s: float,
        state: np.ndarray,
        cands: Segments,
        dirs: np.ndarray,
        search: _Search,
        stop: Primitive,
        buffer_m: float,
    ) -> bool:
        """No feasible candidate: stop along the path with the most room (replanned?).

        RTIP.md decelerates each axis to rest, unchecked. Here the stop follows a path
        (:class:`~tubefly.planning.primitives.PathStop`), the one with the most room
        (clear length minus stopping distance; stops ending outside the altitude band
        only as a last resort): the path being followed (checked again here) or a
        candidate's (all were just checked). An ongoing stop is kept unless its path is
        blocked and another has room: switching restarts the deceleration ramp, so a
        blocked stop still decelerates best by going on. At rest the per-axis stop (a
        hold) is used.
        """
        cfg = self.config
        current = self._prims[-1]
        stopping = self.status is PlannerStatus.EMERGENCY_STOP and current.kind == "stop"
        room_now = -math.inf
        if stopping:
            room_now = self._stop_room(current, t_s, buffer_m)
            if room_now >= 0.0:
                return False
        options: list[tuple[float, Primitive | PathStop]] = []
        if float(np.linalg.norm(state[1])) > 1e-3:
            if not stopping and isinstance(current, Primitive) and current.kind == "cruise":
                along = PathStop.along(current, t_s, a_stop=cfg.a_stop_mps2, j_max=cfg.j_stop_mps3)
                options.append((self._stop_room(along, t_s, buffer_m), along))
            for k, clear in search.clear_all.items():
                seg = Segments(*(x[k] for x in (cands.t, cands.p, cands.v, cands.a, cands.j)))
                base = Primitive(float(t_s), seg, "cruise", dirs[k].copy())
                along = PathStop.along(base, t_s, a_stop=cfg.a_stop_mps2, j_max=cfg.j_stop_mps3)
                options.append((clear - along.path_length_bound(), along))
        scored = []
        for room, option in options:
            z_end = option.state(option.end_s)[0][2]
            in_band = cfg.z_min_m <= z_end <= cfg.z_max_m
            scored.append((room if in_band else room - 100.0, option))
        best = max(scored, key=lambda x: x[0], default=(-math.inf, stop))
        if stopping and best[0] < 0.0:
            return False  # nothing better: keep decelerating
        self._adopt(t_s, best[1], state)
        if not stopping:
            self._counts["emergency_stops"] += 1
        self.status = PlannerStatus.EMERGENCY_STOP
        return True

    def _stop_room(self, stop: Primitive | PathStop, t_s: float, buffer_m: float) -> float:
        """Clear length along the rest of a stop's path minus the length still to go, m."""
        if isinstance(stop, PathStop):
            base = stop.base.segments.translated(stop.offset_m)
            tau0 = stop.sigma_at(t_s)
            rest = stop.path_length_bound(from_s=t_s)
        else:
            base = stop.segments
            tau0 = t_s - stop.t0_s
            speed = float(np.linalg.norm(base.speed_bound()))
            rest = speed * max(stop.end_s - t_s, 0.0)
        if rest < 1e-3:
            return math.inf
        seg = Segments(*(x[None] for x in (base.t, base.p, base.v, base.a, base.j)))
        res = check_primitives(
            seg, np.array([tau0]), self.memory, buffer_m=buffer_m, length_m=rest,
            config=self.config, observe=np.zeros(1, dtype=bool),
        )  # fmt: skip
        return float(res.clear_m[0]) - rest

    def _search(
        self,
        t_s: float,
        cands: Segments,
        costs: np.ndarray,
        with_goal: bool,
        current: Primitive | None,
        cur_cost: float,
        buffer_m: float,
        length: float,
        safe: float,
    ) -> _Search:
        """Steps 7-8: check candidates in cost order, in batches, and select.

        RTIP.md: candidates are tried in order of increasing cost; the first free one is
        selected, otherwise the one of least finite cost. The current primitive is kept
        while it stays clear (free), the distance flown on it is below ``mem_distance``
        (``current`` is None otherwise) and the best new candidate does not beat it, so
        only candidates cheaper than it are then checked. The goal candidate (index 0
        when ``with_goal``) is always in the first batch (the clear-path Phi law needs
        to know whether it is free). During an emergency stop, and after a search that
        found no free candidate, all candidates are checked in one batch (fewer query
        rounds when, as is likely, none is free).
        """
        out = _Search()
        cache: dict[int, tuple[bool, float, float, float]] = {}
        # during an emergency stop, or right after a search that found nothing free, a
        # free candidate is unlikely: check all at once (fewer query rounds)
        hard = self.status is PlannerStatus.EMERGENCY_STOP or self._nothing_free
        sizes = iter([] if hard else [*self.config.batch_sizes])

        def next_size() -> int:
            return next(sizes, len(costs))

        def run(idx: list[int], with_current: bool) -> tuple[bool, float, float] | None:
            """Check candidates ``idx`` (and the current primitive); fill the cache."""
            sel = np.array(idx, dtype=np.int64)
            seg, tau0 = subset_segments(cands, sel), np.zeros(len(sel))
            dcost = costs[sel]
            if with_current and current is not None:
                cs = current.segments
                seg = Segments(
                    *(
                        np.concatenate([x, y[None]])
                        for x, y in zip(
                            (seg.t, seg.p, seg.v, seg.a, seg.j),
                            (cs.t, cs.p, cs.v, cs.a, cs.j),
                            strict=True,
                        )
                    )
                )
                tau0 = np.append(tau0, t_s - current.t0_s)
                dcost = np.append(dcost, cur_cost)
            observe = np.ones(len(tau0), dtype=bool)
            if with_current and current is not None:
                observe[-1] = False  # certified when adopted; only new points matter
            res = check_primitives(
                seg,
                tau0,
                self.memory,
                buffer_m=buffer_m,
                length_m=length,
                config=self.config,
                observe=observe,
            )
            band = within_altitude_band(seg, tau0, res.t_end_rel, self.config, floor_m=buffer_m)
            total = candidate_costs(dcost, res, band, safe_m=safe, config=self.config)
            ok = res.free & band
            out.n_checked += len(tau0)
            for i, k in enumerate(idx):
                cache[k] = (
                    bool(ok[i]),
                    float(total[i]),
                    float(res.clear_m[i]),
                    float(res.t_end_rel[i]),
                )
            if with_current and current is not None:
                return bool(ok[-1]), float(res.clear_m[-1]), float(res.t_end_rel[-1])
            return None

        def first_free(order: list[int]) -> int | None:
            for pos, k in enumerate(order):
                if k not in cache:
                    run([m for m in order[pos:] if m not in cache][: next_size()], False)
                if cache[k][0]:
                    return k
            return None

        def finish(k: int | None) -> _Search:
            out.clear_all = {m: v[2] for m, v in cache.items()}
            if with_goal and 0 in cache:
                out.goal_free = cache[0][0]
            if k is not None:
                out.chosen = k
                out.clear_m, out.t_end_rel = cache[k][2], cache[k][3]
            return out

        order = [int(k) for k in np.argsort(costs, kind="stable")]
        if current is not None:
            cheaper = [k for k in order if costs[k] < cur_cost]
            first = cheaper[: next_size()]
            if with_goal and 0 not in first:
                first = [0, *first]
            cur = run(first, True)
            if cur is not None and cur[0]:
                self._nothing_free = False
                k = first_free(cheaper)
                if k is not None:
                    return finish(k)
                finish(None)
                out.chosen, out.clear_m, out.t_end_rel = -1, cur[1], cur[2]
                return out
        k = first_free(order)
        self._nothing_free = k is None
        if k is None:
            finite = [(cache[m][1], m) for m in order if np.isfinite(cache[m][1])]
            k = min(finite)[1] if finite else None
        return finish(k)

    def _adopt(self, t_s: float, prim: Primitive | PathStop, state: np.ndarray) -> None:
        """Follow ``prim`` from ``t_s`` on."""
        self._push(t_s, prim)
        self._adopted_p = state[0].copy()

    def _push(self, t_s: float, prim: Primitive | PathStop) -> None:
        if self._from and self._from[-1] == t_s:
            self._prims[-1] = prim
        else:
            self._from.append(float(t_s))
            self._prims.append(prim)
        if len(self._from) > _HISTORY:
            del self._from[:-_HISTORY], self._prims[:-_HISTORY]
            self._from[0] = -math.inf

    def _set_yaw(self, t_s: float, velocity: np.ndarray) -> None:
        """Yaw toward the motion (RTIP.md); when stuck at rest in an emergency stop, scan.

        Scanning (not in RTIP.md): at rest after an emergency stop with every candidate
        blocked, R-TIP would wait forever, as its candidates only span the field of
        view; turning in place at the yaw-rate limit (toward the goal's side first)
        brings new directions into view until one is feasible.
        """
        cfg = self.config
        yaw_now, _ = self._yaws[-1].at(t_s)
        stuck = (
            self.status is PlannerStatus.EMERGENCY_STOP
            and t_s >= self._prims[-1].end_s
            and float(np.linalg.norm(velocity)) < 1e-3
        )
        if stuck:
            if self._scan_sign == 0.0:
                p = self._prims[-1].state(t_s)[0]
                err = wrap_angle(math.atan2(self.goal[1] - p[1], self.goal[0] - p[0]) - yaw_now)
                self._scan_sign = 1.0 if err >= 0.0 else -1.0
            rate = self._scan_sign * cfg.yaw_rate_max_radps
            seg = YawSegment(t_s, yaw_now, rate, t_s + 0.5)
        else:
            self._scan_sign = 0.0
            seg = yaw_segment(t_s, yaw_now, velocity, cfg)
        if self._yaw_from[-1] == t_s:
            self._yaws[-1] = seg
        else:
            self._yaw_from.append(float(t_s))
            self._yaws.append(seg)
        if len(self._yaw_from) > _HISTORY:
            del self._yaw_from[:-_HISTORY], self._yaws[:-_HISTORY]
            self._yaw_from[0] = -math.inf
