"""R-TIP's parameters, status and per-cycle report (the planner's vocabulary).

Defaults follow ``RTIP.md``; every deviation is said in the field's description and in
:mod:`tubefly.planning.rtip`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from pydantic import Field, model_validator

from tubefly.config import StrictModel
from tubefly.planning.primitives import (
    AxisLimits,
)

VFOV_64X48_DEG = math.degrees(2.0 * math.atan(math.tan(math.radians(30.0)) * 48.0 / 64.0))
"""Vertical field of view of a 60 deg, 64 x 48 pinhole camera, deg (about 46.83)."""


class MapKind(StrEnum):
    """What the planner keeps of the world."""

    PERSISTENT = "persistent"
    """Every point seen near the vehicle and the depth images as free-space records
    (:class:`~tubefly.planning.map.PlannerMap`)."""
    CLOUDS = "clouds"
    """RTIP.md's memory: the last four stored clouds and the newest
    (:class:`~tubefly.planning.memory.CloudMemory`; unobserved space by frustum only)."""


class PlannerConfig(StrictModel):
    """R-TIP parameters (a ``[planner]`` table). Defaults: RTIP.md unless said otherwise.

    Attributes:
        v_max_mps: cruise speed, |v_f| of every candidate, m/s (RTIP.md, paper: 5).
        j_max_mps3: jerk limit per axis, m/s^3 (10).
        a_max_mps2: acceleration limit per axis, m/s^2 (8).
        j_soft_mps3: softer jerk for small velocity changes, m/s^3 (5).
        soft_dv_fraction: a change ``|dv| <= soft_dv_fraction * v_max`` is small
            (assumed 0.2; RTIP.md gives no number).
        a_stop_mps2: stopping deceleration per axis, m/s^2 (8).
        j_stop_mps3: jerk limit of stops (backups and emergency stops), m/s^3 (assumed
            14; RTIP.md gives none). The stop's jerk, and the turn of the reference
            acceleration where a stop meets the next primitive, are what the attitude
            loop must follow: at 20 m/s^3 the reference acceleration turned by 4 m/s^2
            in 0.15 s after a backup from low speed, the mixer saturated and CASC left
            its tube into a pole (thicket, seed 2, steps wind: the safety sweep's only
            CASC collision), and the budget's K grew with the stops' accelerations, so
            the buffer widened after its plan was certified. Measured with the map's
            clearing on thicket forests the sweeps do not fly (seeds 1000-1049, both
            winds, 100 flights each): the tube's largest ratio 0.53 at 10 and at 14
            m/s^3, 1.22 at 20. Softer is not better: a backup must fit in the certified
            length from the state it branches off, and R-TIP's primitives accelerate at
            up to 7 m/s^2 with 10 m/s^3; at 10 m/s^3 no backup from the middle of an
            acceleration from 2.5 to 5 m/s fits in the 6 m the camera certifies, and the
            vehicle cruised the open at the slower tries' 2.7 m/s. At 14 it reaches 5
            m/s from a hover in 2 s, as at 20.
        sensor_range_m: collision-check length, m (the paper's sensor range, 6; the
            authors' parameters had 7).
        hfov_deg: horizontal field of view of the sampled directions, deg (60).
        vfov_deg: vertical field of view, deg (64 x 48 aspect: about 46.8).
        n_azimuth: directions across ``hfov`` (5).
        n_elevation: directions across ``vfov`` (5).
        vertical_weight: W, weight of the vertical angle in the cost (5).
        last_weight: weight of the angle to the current direction (0.05).
        late_collision_weight: cost per m^2 of a collision beyond the safe distance,
            ``w (sensor_range - travelled)^2`` (0.05).
        backup_margin_m: a candidate is feasible only if a stop along it (its backup)
            ends this far short of its certified length, m (assumed 0.2: the chord-sum
            under-estimate of arc length and the sampled stopping distance); this
            replaces RTIP.md's ``safe_distance`` (3 m), see :mod:`tubefly.planning.rtip`.
        min_commit_s: a candidate whose backup would branch off sooner than this after its
            start is infeasible, s (assumed 0.25: fifteen camera frames; shorter
            ones made a vehicle wedged between poles twitch forward instead of turning
            in place to look for a way out).
        replan_lead_s: the current primitive is searched afresh once its backup's branch
            time is this close, s (assumed 0.3: about 20 frames to find a way on before
            the backup takes over).
        map_noise_tolerance_m: a committed plan is lost (an emergency stop) only when a
            kept point comes closer than the buffer minus this, m (assumed 0.05: the depth
            noise k z^2 is 5 cm at 6 m, so a pole seen again from nearer moves by about
            that much); candidates are certified with the whole buffer, and from a start
            inside it they may not get closer.
        replan_min_gain_s: ... and replaced (while it still holds) only by a candidate
            whose branch lies this much later, s (assumed 0.05): a switch that commits no
            further only steps the jerk, and the attitude rate with it (in thickets a
            primitive replaced every frame drove the attitude loop into saturation).
        mem_distance_m: the current primitive is kept only while the distance flown on
            it (straight line from where it was adopted) is below this, m (2.9).
        z_min_m: lowest altitude of planned positions, m (0.2).
        z_max_m: highest altitude of planned positions, m (2.0).
        goal_radius_m: the goal counts as reached within this distance, m (1).
        goal_approach_decel_mps2: the candidates' speed near the goal follows a braking
            curve of this deceleration, m/s^2 (assumed 1.5; not in RTIP.md, see
            :func:`~tubefly.planning.candidates.approach_speed`).
        goal_creep_speed_mps: ... down to this speed at the goal's edge, m/s (assumed 0.7).
        away_speed_mps: candidates pointing away from the goal fly at most this fast, m/s
            (assumed 1.5; not in RTIP.md, see
            :func:`~tubefly.planning.candidates.direction_speeds`).
        away_angles_deg: ``(full, away)``: horizontal angles from the goal direction, deg,
            up to which a candidate keeps the cruise speed and from which it flies at
            ``away_speed_mps`` (linear in the cosine between; assumed (60, 90)).
        slow_factors: when no candidate can be committed to at its speed while moving,
            the same directions are tried at these fractions of it, in order (assumed
            (0.5, 0.25); () turns it off; not in RTIP.md, see
            :meth:`~tubefly.planning.rtip.RtipPlanner._replan`).
        slow_min_speed_mps: ... never below this speed, and only while the vehicle moves
            at least this fast, m/s (assumed 0.5).
        guide: compare the candidates with the direction to a guide point down a
            cost-to-go over the map (:mod:`tubefly.planning.guide`) instead of the
            straight line to the goal (assumed True; not in RTIP.md; False: R-TIP's).
        guide_cell_m: the guide grid's cell, m (assumed 0.25).
        guide_lookahead_m: the guide point's path length ahead, m (assumed 4).
        guide_period_s: the cost-to-go is recomputed at most this often, s (0.25).
        guide_block_s: when the committed backup takes over (no candidate could be
            committed to), the spot ``guide_block_ahead_m`` ahead along the guide's
            direction counts as an obstacle point for the guide, for this long, s
            (assumed 20; 0: never). Not in RTIP.md: the guide takes unknown space as
            free, so where the local planner cannot certify its way (a gap narrower
            than the buffer, space no view has seen free) it kept pointing there, and
            vehicles stopped at the same spot again and again, or flew away from the
            goal with the guide silent. Only the guide sees the spot; certification is
            unchanged. Not while the Phi law can still thin the layer (``on_cloud``'s
            ``layer_can_thin``): the squeeze then gives a smaller buffer, with which the
            same gap may be certified. Measured on thicket seeds 1000-1049, both winds:
            95 goals of 100 against 86 without.
        guide_block_ahead_m: ... the spot's distance ahead of the stop's start, m
            (assumed 1).
        escape_min_m: stuck at rest on a stop, a candidate is taken only if it is
            certified for at least this length (or to the goal), m, decreasing linearly
            to 0 as the scan in place turns a full circle (assumed 3; not in RTIP.md: at
            rest every short hop is feasible, and in a pocket of poles the vehicle
            hopped to and fro on 0.3-0.5 m paths, or across a dead end, instead of
            turning to see the way out).
        yaw_rate_max_radps: yaw rate limit, rad/s (1).
        yaw_gain_per_s: yaw rate per rad of heading error below the limit, 1/s (assumed 2).
        yaw_min_speed_mps: below this horizontal speed the heading is held, m/s (assumed
            0.5: the direction of a slow velocity is noise).
        map: what the planner knows of the world (:class:`MapKind`; ``persistent``:
            :class:`~tubefly.planning.map.PlannerMap`; ``clouds``: RTIP.md's memory of
            the last clouds, for ablations).
        map_voxel_m: persistent map: one kept point per cube of this side, m (0.05).
        map_keep_radius_m: persistent map: points farther than this are forgotten, m
            (12).
        map_max_views: persistent map: depth images kept as free-space records (64).
        map_clear: persistent map: forget kept points that a later depth image saw
            through (assumed True; :meth:`~tubefly.planning.map.PlannerMap.add`). A
            point is kept from the first cloud that saw its voxel, with that cloud's
            depth noise; without this, the noise of far returns (3 sigma: 16 cm at 6 m)
            made poles up to 0.2 m fatter for as long as they were kept, and closed gaps.
        map_clear_margin_m: ... a point is seen through when every pixel of its 3 x 3
            window returned farther than its depth plus this margin (the voxel and a
            pixel's footprint), m (assumed 0.1) ...
        map_clear_noise_k_per_m: ... plus three standard deviations of the depth noise
            ``k z^2`` the camera is specified with, 1/m (1.5e-3: the simulated camera's
            ``noise_k_per_m``, as a datasheet would give it).
        observed_margin_fraction: a path sample is observed free only with a disc of
            this fraction of the buffer around it seen free too (assumed 1: the whole
            buffer, horizontally).
        knn_k: K of the distance, ``sqrt(mean of the K squared NN distances)`` (1: the
            exact distance to the nearest point; RTIP.md's 10 overestimates it, see the
            module docstring).
        memory_clouds: stored clouds kept besides the newest (4).
        memory_period_s: a cloud is stored at most once per this, s (1).
        memory_min_motion_m: ... and only once the camera moved this far since the last
            stored one, m (assumed 0.5; not in RTIP.md, see
            :class:`~tubefly.planning.memory.CloudMemory`).
        memory_min_turn_rad: ... or turned this much, rad (assumed 0.26, 15 deg).
        shift_threshold_m: estimate-to-reference distance that shifts the reference, m
            (0.5).
        takeoff_altitude_m: cruise altitude the take-off climbs to, m, W z (assumed 1.5,
            the goal altitude of the paper's worlds here).
        takeoff_speed_mps: top climb rate of the take-off, m/s (assumed 1).
        takeoff_wait_s: time on the ground before the climb, s (assumed 1, as the hover
            mission).
        trace_sample_step_m: collision check: first spacing of the samples along each
            primitive, m (assumed 0.5; :func:`check_primitives`).
        trace_min_step_m: collision check: finest spacing (the fine grid's step); a piece
            of path this short that the spheres do not cover grazes the buffer and counts
            as a collision, m (assumed 0.05).
        trace_max_grid: collision check: cap of the fine grid's points per primitive
            (assumed 1024; beyond it a grid step may exceed ``trace_min_step_m``, which
            only makes the check more conservative).
        trace_window_samples: collision check: samples of the first window along the
            path (assumed 4, i.e. 2 m); each next window is twice as long, and only
            candidates without a collision so far are sampled further.
        batch_sizes: candidates checked together, in cost order, before the next batch
            (assumed (3, 8), then all the rest; all at once during an emergency stop or
            after a search without a free one); the search stops at the first free one.
        observed_only: a path is clear only as far as the memory's views have observed
            it (horizontal field of view ``hfov_deg`` and range ``sensor_range_m`` of
            each cloud's camera pose); beyond, it counts as blocked (not in RTIP.md,
            which takes unobserved space as free; False restores that).
        observed_near_m: without depth images (frustum test only), space within this
            of the camera counts as observed, m (assumed 1: the relaxed primitives may
            start off sideways, e.g. at 45 deg from rest, before turning to their
            direction). With depth images nothing near the camera is taken as seen:
            a disc no single view holds is tested against the union of the views, the
            path's start (its disc was certified with the plan through it) and the
            take-off clearing (:func:`~tubefly.planning.map.observed_disc`).
        takeoff_clear_m: the vehicle takes off in a clearing of this radius (free of
            obstacles, known without a view), m (assumed 2, the worlds' clearing round
            the start; 0: none).
    """

    v_max_mps: float = Field(5.0, gt=0.0, allow_inf_nan=False)
    j_max_mps3: float = Field(10.0, gt=0.0, allow_inf_nan=False)
    a_max_mps2: float = Field(8.0, gt=0.0, allow_inf_nan=False)
    j_soft_mps3: float = Field(5.0, gt=0.0, allow_inf_nan=False)
    soft_dv_fraction: float = Field(0.2, ge=0.0, le=1.0)
    a_stop_mps2: float = Field(8.0, gt=0.0, allow_inf_nan=False)
    j_stop_mps3: float = Field(14.0, gt=0.0, allow_inf_nan=False)
    sensor_range_m: float = Field(6.0, gt=0.0, allow_inf_nan=False)
    hfov_deg: float = Field(60.0, gt=0.0, lt=180.0)
    vfov_deg: float = Field(VFOV_64X48_DEG, ge=0.0, lt=180.0)
    n_azimuth: int = Field(5, ge=1)
    n_elevation: int = Field(5, ge=1)
    vertical_weight: float = Field(5.0, ge=0.0, allow_inf_nan=False)
    last_weight: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    late_collision_weight: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    backup_margin_m: float = Field(0.2, ge=0.0, allow_inf_nan=False)
    min_commit_s: float = Field(0.25, ge=0.0, allow_inf_nan=False)
    replan_lead_s: float = Field(0.3, ge=0.0, allow_inf_nan=False)
    replan_min_gain_s: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    map_noise_tolerance_m: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    mem_distance_m: float = Field(2.9, ge=0.0, allow_inf_nan=False)
    z_min_m: float = Field(0.2, allow_inf_nan=False)
    z_max_m: float = Field(2.0, allow_inf_nan=False)
    goal_radius_m: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    goal_approach_decel_mps2: float = Field(1.5, gt=0.0, allow_inf_nan=False)
    goal_creep_speed_mps: float = Field(0.7, gt=0.0, allow_inf_nan=False)
    away_speed_mps: float = Field(1.5, gt=0.0, allow_inf_nan=False)
    away_angles_deg: tuple[float, float] = (60.0, 90.0)
    escape_min_m: float = Field(3.0, ge=0.0, allow_inf_nan=False)
    slow_factors: tuple[float, ...] = (0.5, 0.25)
    slow_min_speed_mps: float = Field(0.5, gt=0.0, allow_inf_nan=False)
    guide: bool = True
    guide_cell_m: float = Field(0.25, gt=0.0, allow_inf_nan=False)
    guide_lookahead_m: float = Field(4.0, gt=0.0, allow_inf_nan=False)
    guide_period_s: float = Field(0.25, ge=0.0, allow_inf_nan=False)
    guide_block_s: float = Field(20.0, ge=0.0, allow_inf_nan=False)
    guide_block_ahead_m: float = Field(1.0, ge=0.0, allow_inf_nan=False)
    yaw_rate_max_radps: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    yaw_gain_per_s: float = Field(2.0, gt=0.0, allow_inf_nan=False)
    yaw_min_speed_mps: float = Field(0.5, ge=0.0, allow_inf_nan=False)
    map: MapKind = MapKind.PERSISTENT
    map_voxel_m: float = Field(0.05, gt=0.0, allow_inf_nan=False)
    map_keep_radius_m: float = Field(12.0, gt=0.0, allow_inf_nan=False)
    map_max_views: int = Field(64, ge=1, le=4096)
    map_clear: bool = True
    map_clear_margin_m: float = Field(0.1, ge=0.0, allow_inf_nan=False)
    map_clear_noise_k_per_m: float = Field(1.5e-3, ge=0.0, allow_inf_nan=False)
    observed_margin_fraction: float = Field(1.0, ge=0.0, le=2.0)
    knn_k: int = Field(1, ge=1)
    memory_clouds: int = Field(4, ge=0)
    memory_period_s: float = Field(1.0, ge=0.0, allow_inf_nan=False)
    memory_min_motion_m: float = Field(0.5, ge=0.0, allow_inf_nan=False)
    memory_min_turn_rad: float = Field(0.26, ge=0.0, allow_inf_nan=False)
    shift_threshold_m: float = Field(0.5, gt=0.0, allow_inf_nan=False)
    takeoff_altitude_m: float = Field(1.5, allow_inf_nan=False)
    takeoff_speed_mps: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    takeoff_wait_s: float = Field(1.0, ge=0.0, allow_inf_nan=False)
    trace_sample_step_m: float = Field(0.5, gt=0.0, allow_inf_nan=False)
    trace_min_step_m: float = Field(0.05, gt=0.0, allow_inf_nan=False)
    trace_max_grid: int = Field(1024, ge=2)
    trace_window_samples: int = Field(4, ge=1)
    batch_sizes: tuple[int, ...] = (3, 8)
    observed_only: bool = True
    observed_near_m: float = Field(1.0, ge=0.0, allow_inf_nan=False)
    takeoff_clear_m: float = Field(2.0, ge=0.0, allow_inf_nan=False)

    @model_validator(mode="after")
    def _consistent(self) -> PlannerConfig:
        if not self.z_min_m < self.z_max_m:
            raise ValueError(f"z_min_m ({self.z_min_m:g}) must be < z_max_m ({self.z_max_m:g})")
        if not self.z_min_m <= self.takeoff_altitude_m <= self.z_max_m:
            raise ValueError(
                f"takeoff_altitude_m ({self.takeoff_altitude_m:g}) must lie in "
                f"[z_min_m, z_max_m] = [{self.z_min_m:g}, {self.z_max_m:g}]"
            )
        if any(b < 1 for b in self.batch_sizes):
            raise ValueError(f"batch_sizes must be >= 1 (got {self.batch_sizes})")
        if self.trace_min_step_m > self.trace_sample_step_m:
            raise ValueError("trace_min_step_m must be <= trace_sample_step_m")
        full, away = self.away_angles_deg
        if not 0.0 <= full < away <= 180.0:
            raise ValueError(
                f"away_angles_deg must be (full, away) with 0 <= full < away <= 180 "
                f"(got {self.away_angles_deg})"
            )
        if any(not 0.0 < f < 1.0 for f in self.slow_factors):
            raise ValueError(f"slow_factors must lie in (0, 1) (got {self.slow_factors})")
        return self

    @property
    def limits(self) -> AxisLimits:
        """Per-axis limits of the candidates' velocity changes."""
        return AxisLimits(
            j_max=self.j_max_mps3,
            a_max=self.a_max_mps2,
            j_soft=self.j_soft_mps3,
            soft_dv=self.soft_dv_fraction * self.v_max_mps,
        )


class PlannerStatus(StrEnum):
    """What the planner is doing."""

    TAKEOFF = "takeoff"
    """Waiting on the ground, then climbing vertically to the cruise altitude."""
    CRUISE = "cruise"
    """Following a collision-checked primitive."""
    BACKUP_STOP = "backup_stop"
    """No candidate could be committed to in time: flying the committed backup, a
    certified stop along the last primitive (planning goes on every cloud)."""
    EMERGENCY_STOP = "emergency_stop"
    """The committed plan lost its certificate (new points inside its buffer): R-TIP's
    emergency stop along the path with the most room (planning goes on every cloud)."""
    GOAL_STOP = "goal_stop"
    """Stopping at the goal (the stopping distance reached the goal distance)."""
    GOAL_REACHED = "goal_reached"
    """At rest within the goal radius; holding."""


@dataclass(frozen=True)
class PlanReport:
    """What one planning cycle did.

    Attributes:
        t_s: cloud time, s.
        latency_ms: wall time from the cloud's arrival to the end of planning, ms
            (k-d tree build included).
        replanned: a new primitive (cruise or stop) replaced the one followed.
        emergency: the planner is stopping after this cycle (a backup or an emergency
            stop).
        n_candidates_checked: candidates collision-checked (the current one included).
        direction: (3,) unit direction of the primitive followed, W (zeros when stopping
            or taking off).
        goal_path_clear: the goal-directed candidate was inside the field of view and
            collision-free (it is then always the one followed: no detour).
        status: :class:`PlannerStatus` value after the cycle.
        buffer_m: collision buffer used, m.
        clear_length_m: distance along the followed primitive certified clear, m
            (0 when not cruising).
        clear_until_s: time up to which the followed primitive is certified clear, s
            (the cloud time when not cruising).
        reference_shifted: the reference was shifted to the estimate this cycle.
        detour: cruising in a direction other than the goal's.
        blocked: no candidate could be committed to this cycle (the Phi law may thin
            the boundary layer for a smaller buffer).
        branch_s: when the committed primitive switches to its backup stop, s (the
            cloud time when not cruising).
    """

    t_s: float
    latency_ms: float
    replanned: bool
    emergency: bool
    n_candidates_checked: int
    direction: np.ndarray
    goal_path_clear: bool
    status: str
    buffer_m: float
    clear_length_m: float = 0.0
    clear_until_s: float = 0.0
    reference_shifted: bool = False
    detour: bool = False
    blocked: bool = False
    branch_s: float = 0.0


@dataclass(frozen=True)
class PlannerCounters:
    """Event counts since construction.

    Attributes:
        replans: cycles that adopted a new primitive (cruise or stop).
        emergency_stops: entries into an emergency stop (uncertified: the map changed
            under a committed plan).
        backup_stops: committed backups flown (certified stops).
        reference_shifts: reference shifts to the estimate.
        clouds: clouds received.
    """

    replans: int = 0
    emergency_stops: int = 0
    backup_stops: int = 0
    reference_shifts: int = 0
    clouds: int = 0
