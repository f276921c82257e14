"""One multi-rate simulation loop.

Physics runs at ``rates.physics_hz`` (fixed-step RK4); every other rate is an integer
divisor of it (checked when the scenario is built). Each tick calls the subsystems once,
in this fixed order:

 1. disturbance d(t, r) (truth)
 2. IMU sample (truth -> sensor) -> estimator
 3. pose measurement (truth -> sensor); poses whose latency has passed -> estimator
 4. flight software: estimate -> reference -> flight controller -> throttles (held)
 5. log sample
 6. plant step with the held throttles and d
 7. checks, in order: numerical failure, out of bounds, mission complete

The flight ends with an :class:`ExitStatus` that reads as its reason, and returns one
:class:`FlightResult`. Only the plant, the sensors and the metrics read the truth.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from tubefly import __version__
from tubefly.control.casc import CascGains
from tubefly.control.factory import make_flight_controller
from tubefly.control.stack import FlightController
from tubefly.dynamics.disturbance import make_disturbance
from tubefly.dynamics.plant import OMEGA, POS, QUAT, ROTOR, VEL, Plant
from tubefly.errors import ConfigError
from tubefly.estimation.base import Estimator, PerfectState
from tubefly.estimation.observer import ErrorStateObserver, ObserverHealth
from tubefly.params import NominalVehicle, VehicleParams
from tubefly.planning.config import PlannerCounters, PlannerStatus, PlanReport
from tubefly.planning.map import DepthView, PlannerMap, points_within
from tubefly.planning.rtip import RtipPlanner
from tubefly.planning.tube import BufferMode, CountPhiLaw, collision_buffer, make_phi_law
from tubefly.rotation import quat_from_yaw
from tubefly.sensing.depth import DepthCamera
from tubefly.sensing.imu import Imu
from tubefly.sensing.obstacles import CountSource, count_obstacles
from tubefly.sensing.pose import PoseSensor
from tubefly.sim.checks import (
    STATE_COLLISION,
    STATE_NOT_FINITE,
    STATE_OK,
    STATE_OUT_OF_BOUNDS,
    STATE_TRACKING_LOST,
    check_mission_state,
    check_world_state,
)
from tubefly.sim.compiled import CompiledLoop, not_covered
from tubefly.sim.events import CloudEvent, MapEvent, PlanEvent, RecordingEvent
from tubefly.sim.failure import failure_cause
from tubefly.sim.faults import (
    FaultMonitor,
    FaultSchedule,
    GustDisturbance,
    SlowDownReference,
    reacts,
)
from tubefly.sim.kernel import (
    EV_CHECK,
    EV_INIT,
    EV_REACT,
    EV_SENSED,
    PHASE_AFTER_IMU,
    PHASE_CONTROL,
    PHASE_TOP,
)
from tubefly.sim.kernel import F_CODE as K_F_CODE
from tubefly.sim.kernel import F_HIT as K_F_HIT
from tubefly.sim.kernel import F_POLE as K_F_POLE
from tubefly.sim.kernel import F_REACT_RATE as K_F_REACT_RATE
from tubefly.sim.kernel import F_REACT_T as K_F_REACT_T
from tubefly.sim.kernel import F_TICK as K_F_TICK
from tubefly.sim.log import Channel, FlightLog, LogRecorder
from tubefly.sim.metrics import (
    control_effort,
    estimation_metrics,
    reference_clearance,
    section_metrics,
    tracking_metrics,
)
from tubefly.sim.mission import ReferenceSource, make_reference_source
from tubefly.sim.scenario import MissionKind, Scenario
from tubefly.types import Command, Reference, State
from tubefly.world.collision import Hit
from tubefly.world.forest import World, resolve_world


class FlightAbortedError(RuntimeError):
    """The flight was stopped from outside (``should_stop``): its result is not wanted."""


class ExitStatus(StrEnum):
    """Why a flight ended."""

    GOAL_REACHED = "GOAL_REACHED"
    """The vehicle came within the goal radius."""
    COMPLETED = "COMPLETED"
    """The mission (e.g. hover) ran its full length."""
    COLLISION = "COLLISION"
    """The vehicle's sphere touched an obstacle."""
    TIMEOUT = "TIMEOUT"
    """The time limit passed before the goal was reached."""
    OUT_OF_BOUNDS = "OUT_OF_BOUNDS"
    """The vehicle left the world's box."""
    NUMERICAL_FAILURE = "NUMERICAL_FAILURE"
    """A non-finite value appeared in the state or in the flight software."""
    TRACKING_LOST = "TRACKING_LOST"
    """Hover or track: the true position left the reference by more than
    ``mission.tracking_limit_m``."""
    STOPPED = "STOPPED"
    """Hover or track: the mission ran its length, but the fault monitor's reaction
    held the vehicle stopped at the end (an alarm stood: :mod:`tubefly.sim.faults`)."""


@dataclass(frozen=True)
class FlightResult:
    """What a flight gives back: its status, a flat JSON-able summary and the log."""

    status: ExitStatus
    summary: dict[str, Any]
    log: FlightLog
    events: list[RecordingEvent] = field(default_factory=list)


def log_channels(controller_diagnostics: dict[str, np.ndarray]) -> list[Channel]:
    """The channels every flight logs, plus the controller's own diagnostics."""
    chans = [
        Channel("t", "s"),
        Channel("truth_position", "m", 3, "W"),
        Channel("truth_velocity", "m/s", 3, "W"),
        Channel("truth_quat", "1", 4, "B->W"),
        Channel("truth_omega", "rad/s", 3, "B"),
        Channel("truth_acceleration", "m/s^2", 3, "W"),
        Channel("rotor_speed", "rad/s", 4),
        Channel("est_position", "m", 3, "W"),
        Channel("est_velocity", "m/s", 3, "W"),
        Channel("est_quat", "1", 4, "B->W"),
        Channel("ref_position", "m", 3, "W"),
        Channel("ref_velocity", "m/s", 3, "W"),
        Channel("ref_acceleration", "m/s^2", 3, "W"),
        Channel("ref_yaw", "rad"),
        Channel("throttle", "1", 4),
        Channel("thrust_cmd", "N"),
        Channel("moment_cmd", "N m", 3, "B"),
        Channel("quat_desired", "1", 4, "B->W"),
        Channel("attitude_sliding", "rad/s", 3, "B"),
        Channel("disturbance", "m/s^2", 3, "W"),
        Channel("b_inv_hat_throttle_per_mps2", "throttle/(m/s^2)"),
        Channel("b_inv_true_throttle_per_mps2", "throttle/(m/s^2)"),
    ]
    for name, value in controller_diagnostics.items():
        chans.append(Channel(name, unit_of(name), int(np.size(value))))
    return chans


_UNIT_SUFFIXES = (
    ("_throttle_per_mps2", "throttle/(m/s^2)"),
    ("_per_m", "1/m"),
    ("_m_s", "m s"),
    ("_mps2", "m/s^2"),
    ("_mps", "m/s"),
    ("_radps", "rad/s"),
    ("_rad", "rad"),
    ("_ms", "ms"),
    ("_m", "m"),
    ("_s", "s"),
    ("_N", "N"),
    ("_throttle", "1"),
    ("_count", "1"),
)
"""Name suffix -> unit, in the spelling of the log's own channels (longest suffix first)."""


def unit_of(name: str) -> str:
    """The unit of a logged signal named with its unit as suffix (``casc_s_mps``: m/s)."""
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return "-"


class Perception:
    """Depth camera -> point cloud -> obstacle count -> Phi law -> buffer -> planner.

    The camera casts its rays from the true pose (truth side) and builds the cloud with
    the estimated pose; everything after it is flight software and sees only the cloud,
    the depth image and the estimated pose.

    The boundary layer gives way to the plan (not in the paper): Phi may grow only if
    the plan the planner has committed to keeps the larger buffer that the thicker tube
    needs (:meth:`~tubefly.planning.rtip.RtipPlanner.plan_clear`); it is held otherwise.
    And when no candidate could be committed to, the Phi law is asked for its thinnest
    layer (``squeeze``), so clutter tightens the tube before the vehicle must stop.

    In ``tube`` mode the buffer also holds ``scenario.tube.uncertainty_sigmas`` times the
    observer's horizontal position uncertainty (``position_uncertainty_m``): the tube
    bounds the error to the estimate, this the estimate's error to the truth.
    """

    def __init__(
        self,
        scenario: Scenario,
        world: World,
        nominal: NominalVehicle,
        controller: FlightController,
        planner: RtipPlanner,
        position_uncertainty_m: Callable[[float], float] | None = None,
    ) -> None:
        self.camera = DepthCamera(scenario.camera)
        self.geometry = world.geometry
        self.count_config = scenario.obstacle_count
        law = scenario.phi_law
        if "cloud_period_s" not in law.model_fields_set:  # the camera's actual period
            law = law.model_copy(update={"cloud_period_s": 1.0 / scenario.rates.camera_hz})
        self.phi_law = make_phi_law(law)
        self._law_reads_count = isinstance(self.phi_law, CountPhiLaw)
        self.controller = controller
        self.planner = planner
        has_tube = controller.bound_m() is not None
        auto = BufferMode.TUBE if has_tube else BufferMode.FIXED
        self.buffer_mode = scenario.tube.buffer or auto
        if self.buffer_mode is BufferMode.TUBE and not has_tube:
            raise ConfigError(
                f"scenario.tube.buffer: 'tube' needs a controller with a tube "
                f"({controller.name} has none; allowed: fixed)"
            )
        self.radius_m = nominal.radius_m
        # the observer's n-sigma horizontal position uncertainty (m), added to a tube
        # buffer: CASC's tube bounds the error to the estimate, this covers estimate-truth
        self._uncertainty = position_uncertainty_m
        self._sigmas = scenario.tube.uncertainty_sigmas
        self.uncertainty_m = 0.0
        fixed = scenario.tube.fixed_buffer_m
        if fixed is None:  # the buffer of CASC's default tube, at the law's first Phi
            fixed = collision_buffer(
                BufferMode.TUBE, self.radius_m, self.phi_law.phi / CascGains().lam
            )
        self.fixed_buffer_m = float(fixed)
        self._lam = (
            np.asarray(controller.position_loop.gains.lam, dtype=float) if has_tube else None
        )
        self.n_obstacles = 0
        self.buffer_m = float("nan")
        self.phi_applied = self.phi_law.phi
        self.phi_holds = 0
        self.seen_first_s: dict[int, float] = {}  # truth: pole -> first frame that met it
        self.record_every = 0  # > 0: collect recording events every this many frames
        self.events: list[RecordingEvent] = []
        self._frames = 0
        self.before_first_frame: Callable[[], None] | None = None
        """Called once, before the first frame is perceived (a compile helper's wait,
        :mod:`tubefly.bench.warm`)."""
        self.latencies_ms: list[float] = []
        self.last_report: PlanReport | None = None
        if has_tube:
            controller.set_phi(self.phi_law.phi)

    def on_frame(self, t: float, true_x: np.ndarray, est: State, rng: np.random.Generator) -> None:
        """One depth frame: perceive, set Phi, replan."""
        if self.before_first_frame is not None:
            hook, self.before_first_frame = self.before_first_frame, None
            hook()
        frame, hits = self.camera.render_with_hits(
            self.geometry, true_x[POS], true_x[QUAT], est.position, est.quat, rng, stamp=t
        )
        seen = hits[hits >= 0]  # truth, for the metrics only
        if seen.size:  # the poles seen, in increasing order (np.unique's, cheaper)
            for pole in np.flatnonzero(np.bincount(seen)).tolist():
                self.seen_first_s.setdefault(pole, t)
        # ground segmentation (flight software, from the cloud alone): the planner keeps
        # its paths above the ground by its altitude band, so ground returns only cost time
        # (the depth image keeps them: they are the free-space record)
        points = frame.points_world
        points = points[points[:, 2] >= self.count_config.ground_z_m]
        cc = self.count_config
        memory = getattr(self.planner, "memory", None)
        counted = points  # the view; the map count adds the kept points around, where
        # the law reads N (the others log the view's count: the map's costs ~1 ms a frame)
        if cc.source is CountSource.MAP and memory is not None and self._law_reads_count:
            p, r = est.position, cc.map_radius_m
            kept = (
                memory.points_near(p, r)
                if isinstance(memory, PlannerMap)
                else points_within(memory.points(), p, r)
            )
            counted = np.concatenate([kept, points])
        self.n_obstacles = count_obstacles(counted, cc)
        report = self.last_report
        clear = report.goal_path_clear if report is not None else False
        squeeze = report.blocked if report is not None else False
        phi = self.phi_law.update(t, self.n_obstacles, clear, squeeze=squeeze)
        bound = self.controller.bound_m()
        if bound is not None:
            assert self._lam is not None
            if phi > self.phi_applied + 1e-12:
                wide = self.uncertainty_m + collision_buffer(
                    self.buffer_mode, self.radius_m, np.maximum(bound, phi / self._lam)
                )
                if not self.planner.plan_clear(t, wide):
                    phi = self.phi_applied  # the plan cannot take the thicker tube
                    self.phi_holds += 1
            self.phi_applied = phi
            self.controller.set_phi(phi)
        # the bound the tube is heading for: after Phi grew, z (z_dot = -lambda z + Phi)
        # rises toward Phi / lambda, and a plan certified with today's z would lose its
        # buffer on the way
        if bound is not None:
            assert self._lam is not None
            bound = np.maximum(bound, self.phi_applied / self._lam)
        self.buffer_m = collision_buffer(
            self.buffer_mode,
            self.radius_m,
            bound if bound is not None else 0.0,
            self.fixed_buffer_m,
        )
        if self.buffer_mode is BufferMode.TUBE and self._uncertainty is not None:
            self.uncertainty_m = self._uncertainty(self._sigmas)
            self.buffer_m += self.uncertainty_m
        R_wc = frame.R_world_optical  # the estimated pose's, as the cloud was built with
        view = DepthView(
            stamp_s=t,
            depth=frame.depth,
            R_world_optical=R_wc,
            origin_m=frame.origin_world,
            focal_px=self.camera.focal_px,
            max_range_m=self.camera.config.max_range_m,
        )
        # the ground: the vehicle's radius plus the vertical tube (often wider than the
        # horizontal one: the thrust-gain uncertainty acts on gravity)
        floor = self.buffer_m
        if bound is not None and self.buffer_mode is BufferMode.TUBE:
            floor = self.radius_m + float(np.atleast_1d(bound)[-1])
        self.last_report = self.planner.on_cloud(
            t,
            points,
            est,
            self.buffer_m,
            view=view,
            floor_buffer_m=floor,
            layer_can_thin=bound is not None and self.phi_applied > self.phi_law.thinnest + 1e-9,
        )
        self.latencies_ms.append(self.last_report.latency_ms)
        if self.record_every > 0 and self._frames % self.record_every == 0:
            self._record(t, points)
        self._frames += 1

    def _record(self, t: float, points: np.ndarray) -> None:
        """Recording events of this frame: its cloud, the planning cycle, the map."""
        pl = self.planner
        self.events.append(CloudEvent(t, points.copy()))
        free, blocked = [], []
        for path, ok in pl.checked_paths():
            (free if ok else blocked).append(path)
        committed, backup = pl.plan_paths(t)
        self.events.append(
            PlanEvent(
                t,
                candidates_free=free,
                candidates_blocked=blocked,
                committed=committed,
                backup=backup,
                emergency_stop=pl.status is PlannerStatus.EMERGENCY_STOP,
            )
        )
        if self._frames % (60 * self.record_every) == 0:
            self.events.append(MapEvent(t, pl.memory.points()))


class Planner(Protocol):
    """What the loop and :class:`Perception` ask of a world flight's planner.

    :class:`~tubefly.planning.rtip.RtipPlanner` is the one flown; another (a learning
    agent's stand-in, :mod:`tubefly.envs`) implements these. A ``memory`` with
    ``distance(points, max_m)`` is used for the failure causes when there is one;
    recordings (``record_every``) need R-TIP's own queries.
    """

    record_checks: bool

    def reference(self, t_s: float) -> Reference:
        """Flat outputs at ``t_s`` (s), continuous (:class:`ReferenceSource`)."""

    def on_cloud(
        self,
        t_s: float,
        points_world: np.ndarray,
        est: State,
        buffer_m: float,
        *,
        view: DepthView | None = None,
        floor_buffer_m: float = 0.0,
        layer_can_thin: bool = False,
    ) -> PlanReport:
        """One cycle on a depth frame's cloud ((n, 3) m, W) with the buffer (m).

        ``floor_buffer_m``: how far above the ground planned positions must stay, m.
        ``layer_can_thin``: the Phi law can still give a thinner layer.
        """

    def plan_clear(self, t_s: float, buffer_m: float) -> bool:
        """Whether the committed plan keeps ``buffer_m`` (m) from ``t_s`` on."""

    @property
    def counters(self) -> PlannerCounters:
        """Event counts (the summary's replans and stops)."""


class Flight:
    """All subsystems of one flight, wired; :meth:`run` flies it once.

    ``controller`` and ``planner`` replace the scenario's flight controller and R-TIP
    (a learning agent's stand-ins, :mod:`tubefly.envs`); everything else is the
    scenario's. :meth:`start`, :meth:`advance` and :meth:`finish` fly it in steps.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        record_every: int = 0,
        truth: VehicleParams | None = None,
        world: World | None = None,
        controller: FlightController | None = None,
        planner: Planner | None = None,
        compiled: bool = True,
    ) -> None:
        self.scenario = scenario
        rates = scenario.rates
        self.truth: VehicleParams = scenario.truth_vehicle() if truth is None else truth
        self.nominal: NominalVehicle = scenario.nominal_vehicle(self.truth)
        # independent random streams per subsystem, all from the scenario seed
        seeds = np.random.SeedSequence(scenario.seed).spawn(4)
        rng_imu, rng_pose, rng_wind, self._rng_camera = (np.random.default_rng(s) for s in seeds)
        self.dt = 1.0 / rates.physics_hz
        self.n_ticks = round(scenario.duration_s * rates.physics_hz)
        start = np.asarray(scenario.initial.position_m, dtype=float)
        self.world: World | None = None
        if scenario.world is not None:
            seed = scenario.seed if scenario.world.seed is None else scenario.world.seed
            if world is None:
                world = resolve_world(scenario.world.name, seed, **scenario.world.options())
            self.world = world
            start = np.array(self.world.start, dtype=float)
        self.plant = Plant(self.truth, start, quat_from_yaw(scenario.initial.yaw_rad))
        self.disturbance = make_disturbance(
            scenario.disturbance,
            dt_s=self.dt,
            duration_s=scenario.duration_s,
            seed=int(rng_wind.integers(2**63)),
        )
        if scenario.faults.gusts:
            self.disturbance = GustDisturbance(self.disturbance, scenario.faults)
        self.imu = Imu(self.truth.imu, rates.imu_hz, rng_imu)
        self.fault_schedule = FaultSchedule(scenario.faults, rates.physics_hz, self.plant, self.imu)
        faults = scenario.faults
        self.pose = PoseSensor(
            self.truth.pose_sensor,
            rng_pose,
            dropouts_s=faults.pose_dropouts_s,
            outliers=[(o.t_s, np.asarray(o.offset_m)) for o in faults.pose_outliers],
        )
        self.estimator: Estimator
        if scenario.perfect_state:
            self.estimator = PerfectState(self.plant)
        else:
            if self.nominal.imu is None or self.nominal.pose_sensor is None:
                raise ConfigError(
                    "scenario.nominal: the observer needs the imu and pose_sensor specs"
                )
            self.estimator = ErrorStateObserver(
                self.nominal.imu,
                self.nominal.pose_sensor,
                imu_rate_hz=rates.imu_hz,
                pose_latency_s=self.nominal.pose_sensor.latency_s,
            )
        if controller is None:
            controller = make_flight_controller(
                scenario.controller.kind, self.nominal, idle_until_motion=True
            )
        self.controller = controller
        self.reference: ReferenceSource
        self.perception: Perception | None = None
        if planner is not None and scenario.mission.kind is not MissionKind.WORLD:
            raise ConfigError(
                f"planner: replaces R-TIP in world missions only (mission.kind is "
                f"{scenario.mission.kind.value!r})"
            )
        if scenario.mission.kind is MissionKind.WORLD:
            assert self.world is not None  # the scenario validator guarantees it
            if planner is None:
                planner = RtipPlanner(
                    scenario.planner,
                    start_position=start,
                    goal=np.array(self.world.goal, dtype=float),
                    start_yaw=scenario.initial.yaw_rad,
                    fence=(self.world.bounds_min, self.world.bounds_max),
                )
            self.planner = planner
            self.reference = self.planner
            observer = self.estimator if isinstance(self.estimator, ErrorStateObserver) else None
            self.perception = Perception(
                scenario,
                self.world,
                self.nominal,
                self.controller,
                self.planner,
                None if observer is None else observer.position_uncertainty_xy_m,
            )
            self.perception.record_every = int(record_every)
            self.planner.record_checks = record_every > 0
        else:
            self.reference = make_reference_source(scenario.mission, start)
        self.slowdown: SlowDownReference | None = None
        if reacts(scenario):
            self.slowdown = SlowDownReference(self.reference, scenario.monitor.stop_s)
            self.reference = self.slowdown
        self.monitor = FaultMonitor(scenario, rates.log_hz, self.slowdown)
        self._outside_layer: Callable[[], bool] | None = getattr(
            self.controller.position_loop, "outside_layer", None
        )
        self._observer = self.estimator if isinstance(self.estimator, ErrorStateObserver) else None
        self._mass_nominal_over_4 = self.nominal.mass_kg / 4.0
        self.min_clearance_m = float("inf")
        self.collision: tuple[float, str, int | None] | None = None
        extra = (
            {}
            if self.perception is None
            else {"obstacle_count": 0.0, "buffer_m": 0.0, "plan_latency_ms": 0.0}
        )
        self.recorder = LogRecorder(
            log_channels(self.controller.position_loop.diagnostics() | extra),
            self.n_ticks // rates.ticks("log_hz") + 2,
        )
        self.compiled_reason: str | None = not_covered(self) if compiled else "compiled=False"
        """Why the flight runs in the Python loop (None: in the compiled one from its first
        tick; :func:`tubefly.sim.compiled.not_covered`)."""

    def _failure(self, status: str, log: FlightLog) -> dict[str, Any]:
        """Failure cause of a world flight (:mod:`tubefly.sim.failure`), from truth."""
        p = self.perception
        memory = None if p is None else getattr(self.planner, "memory", None)
        goal = None if self.world is None else np.asarray(self.world.goal, dtype=float)
        return failure_cause(
            status,
            log,
            world=self.world,
            vehicle_radius_m=self.nominal.radius_m,
            seen_first_s={} if p is None else p.seen_first_s,
            collision=self.collision,
            goal=goal if self.scenario.mission.kind is MissionKind.WORLD else None,
            goal_radius_m=self.scenario.planner.goal_radius_m,
            map_distance=None if memory is None else (lambda q: memory.distance(q, 5.0)),
        )

    def _mission_failure(self, status: ExitStatus, t: float) -> dict[str, Any]:
        """Collision and failure keys of a hover or track flight (no world)."""
        hit = self.collision
        cause = None
        if status is not ExitStatus.COMPLETED:
            cause = "hit_ground" if status is ExitStatus.COLLISION else status.value.lower()
        return {
            "collision_time_s": None if hit is None else round(hit[0], 4),
            "collision_with": None if hit is None else hit[1],
            "failure_cause": cause,
            "failure_time_s": None if cause is None else round(t, 4),
        }

    def _world_summary(self) -> dict[str, Any]:
        """Keys of a flight through a world: clearance, collision, planner figures."""
        assert self.world is not None
        out: dict[str, Any] = {
            "world": self.world.name,
            "world_seed": self.world.seed,
            "min_clearance_m": round(self.min_clearance_m, 4)
            if np.isfinite(self.min_clearance_m)
            else None,
            "collision_time_s": None if self.collision is None else round(self.collision[0], 4),
            "collision_with": None if self.collision is None else self.collision[1],
        }
        p = self.perception
        if p is None:
            return out
        lat = np.asarray(p.latencies_ms)
        counters = self.planner.counters
        goal = np.asarray(self.world.goal, dtype=float)
        sections = [(s.name, s.x_min, s.x_max) for s in self.world.sections]
        log = self.recorder.finish({})
        return {
            **out,
            **section_metrics(log, sections, self.truth.hover_throttle),
            **reference_clearance(log, self.world),
            "phi_law": self.scenario.phi_law.kind.value,
            "buffer": p.buffer_mode.value,
            "goal_distance_final_m": round(float(np.linalg.norm(self.plant.x[POS] - goal)), 3),
            "plan_ms_median": round(float(np.median(lat)), 4) if lat.size else None,
            "plan_ms_p99": round(float(np.percentile(lat, 99)), 4) if lat.size else None,
            "replans": counters.replans,
            "emergency_stops": counters.emergency_stops,
            "backup_stops": counters.backup_stops,
            "phi_holds": p.phi_holds,
        }

    def _true_b_inv(self) -> float:
        """Secant thrust gain of the true rotor map where the rotors are now (metrics).

        m delta / sum F_i with F_i = k w_i^2 the rotors' forces and delta the mean throttle
        their speeds w_i correspond to in steady state: the collective the rotors are
        following after the ESC lag (the one CASC's model a = b lag(u) meets), not the
        command of this instant, which the rotors have not reached yet.
        """
        r = self.truth.rotors
        w = self.plant.x[ROTOR]
        delta = float(
            np.mean((w / r.rotor_speed_max_radps - r.idle_fraction) / (1 - r.idle_fraction))
        )
        total = float(np.sum(r.thrust_coefficient_N_per_radps2 * w * w))
        return self.truth.body.mass_kg * delta / total if total > 0 and delta > 0 else np.nan

    def _log(self, t: float, est, ref, cmd: Command, d: np.ndarray) -> None:
        x = self.plant.x
        values = {
            "t": t,
            "truth_position": x[POS],
            "truth_velocity": x[VEL],
            "truth_quat": x[QUAT],
            "truth_omega": x[OMEGA],
            "truth_acceleration": self.plant.acceleration,
            "rotor_speed": x[ROTOR],
            "est_position": est.position,
            "est_velocity": est.velocity,
            "est_quat": est.quat,
            "ref_position": ref.position,
            "ref_velocity": ref.velocity,
            "ref_acceleration": ref.acceleration,
            "ref_yaw": ref.yaw,
            "throttle": cmd.throttles,
            "thrust_cmd": cmd.thrust_N,
            "moment_cmd": cmd.moment_Nm,
            "quat_desired": self.controller.last_quat_desired,
            "attitude_sliding": self.controller.last_attitude_sliding,
            "disturbance": d,
            "b_inv_hat_throttle_per_mps2": self._mass_nominal_over_4
            / self.controller.last_thrust_per_throttle,
            "b_inv_true_throttle_per_mps2": self._true_b_inv(),
        }
        values.update(self.controller.position_loop.diagnostics())
        p = self.perception
        if p is not None:
            values["obstacle_count"] = p.n_obstacles
            values["buffer_m"] = p.buffer_m
            values["plan_latency_ms"] = p.last_report.latency_ms if p.last_report else np.nan
        self.recorder.record(values)

    def _monitor_step(self, t: float) -> None:
        """One sample of the fault monitor (flight software: s and Phi on the estimate, health)."""
        outside = None if self._outside_layer is None else self._outside_layer()
        degraded = self._observer is not None and self._observer.health is ObserverHealth.DEGRADED
        self.monitor.update(t, outside, degraded)

    def run(self, should_stop: Callable[[], bool] | None = None) -> FlightResult:
        """Fly until the mission ends or something ends the flight.

        ``should_stop``: asked once per simulated second; True ends the flight with
        :class:`FlightAbortedError` (its result is not wanted, e.g. its sweep is gone).
        The composition of :meth:`start`, :meth:`advance` to the end and :meth:`finish`.
        """
        self.start(should_stop)
        self.advance()
        return self.finish()

    def start(self, should_stop: Callable[[], bool] | None = None) -> None:
        """Make the flight ready to :meth:`advance` from tick 0 (nothing runs yet).

        ``should_stop``: as for :meth:`run`.
        """
        if self.compiled_reason is None:  # what the caller changed since construction
            self.compiled_reason = not_covered(self)
        self._pause_tick = -1
        self.tick = -1
        self.estimate: State | None = None
        self._ended: tuple[ExitStatus, str, float, float] | None = None
        self._ticks = self._fly(should_stop)

    @property
    def ended(self) -> bool:
        """Whether the flight has ended (its status is known; :meth:`finish` may follow)."""
        return self._ended is not None

    def advance(self, until_tick: int | None = None) -> bool:
        """Fly up to the sense phase of tick ``until_tick``; True while the flight goes on.

        The flight then stands at that control tick with the sensors read, the estimate
        made (:attr:`estimate`) and the depth frame of that tick perceived, before the
        reference and the flight controller run: whatever the caller changes now (the
        reference source, the position loop's input) acts from this tick on. None: fly
        to the end. ``until_tick`` must be a control tick (a multiple of the control
        period in ticks) after the current one. False: the flight ended first.
        """
        if self._ended is not None:
            return False
        ctrl_every = self.scenario.rates.ticks("control_hz")
        if until_tick is None:
            until_tick = -1
        elif until_tick <= self.tick or until_tick % ctrl_every:
            raise ValueError(
                f"until_tick: {until_tick} must be a control tick (a multiple of "
                f"{ctrl_every}) after the current tick {self.tick}"
            )
        self._pause_tick = int(until_tick)
        try:
            next(self._ticks)
        except StopIteration as stop:
            self._ended = stop.value
            return False
        return True

    def finish(self) -> FlightResult:
        """The flight's result, once it has ended (:meth:`advance` returned False)."""
        if self._ended is None:
            raise RuntimeError("Flight.finish: the flight has not ended (advance it to the end)")
        status, reason, t, wall = self._ended
        if status is ExitStatus.COMPLETED and self.monitor.stopped:
            status = ExitStatus.STOPPED
            reason = (
                f"held stopped by the fault monitor at the end ({self.monitor.cause} alarm); "
                f"mission {self.slowdown.delay_s(t) if self.slowdown else 0.0:.1f} s behind"
            )
        summary = self._summary(status, reason, t, wall)
        log = self.recorder.finish(summary)
        events = [] if self.perception is None else self.perception.events
        return FlightResult(status=status, summary=summary, log=log, events=events)

    def _fly(
        self, should_stop: Callable[[], bool] | None
    ) -> Generator[None, None, tuple[ExitStatus, str, float, float]]:
        """The tick loop; yields at the pause tick, returns (status, reason, t, wall s)."""
        sc = self.scenario
        rates = sc.rates
        imu_every, pose_every = rates.ticks("imu_hz"), rates.ticks("pose_hz")
        ctrl_every, log_every = rates.ticks("control_hz"), rates.ticks("log_hz")
        cam_every = rates.ticks("camera_hz")
        if self.world is not None:
            lo, hi = self.world.bounds_min.copy(), self.world.bounds_max.copy()
            lo[2] = -1.0  # the ground is checked as a collision, not as a bound
        else:
            lo = np.array([sc.bounds.x_m[0], sc.bounds.y_m[0], -1.0])
            hi = np.array([sc.bounds.x_m[1], sc.bounds.y_m[1], sc.bounds.z_max_m])
        plant, dt = self.plant, self.dt
        perception = self.perception
        goal = None  # only a world mission flies to the goal
        if self.world is not None and sc.mission.kind is MissionKind.WORLD:
            goal = np.asarray(self.world.goal, dtype=float)
        goal_radius = sc.planner.goal_radius_m
        goal_or_nan = np.full(3, np.nan) if goal is None else goal
        radius = self.truth.body.radius_m
        geometry_args = None
        if self.world is not None:
            w = self.world
            geometry_args = (*w.geometry.args, w.bounds_min, w.bounds_max)
        airborne = False
        mission_airborne = np.zeros(1)
        limit = np.inf
        if sc.mission.kind is not MissionKind.WORLD and sc.mission.tracking_limit_m is not None:
            limit = float(sc.mission.tracking_limit_m)
        schedule = self.fault_schedule
        fault_tick = schedule.next_tick
        stop_every = max(1, round(rates.physics_hz))
        status, reason = ExitStatus.COMPLETED, "mission completed"
        if goal is not None:
            status, reason = ExitStatus.TIMEOUT, f"goal not reached in {sc.duration_s:g} s"
        cmd = Command(np.zeros(4), 0.0, np.zeros(3))
        est = ref = None
        pause = self._pause_tick
        compiled = None
        if self.compiled_reason is None:
            compiled = CompiledLoop(self, lo, hi, limit)
        wall0 = time.perf_counter()
        t = 0.0
        k_first = 0
        ended = False
        while not ended:
            handover = False
            for k in range(k_first, self.n_ticks + 1):
                t = k * dt
                if compiled is not None and k % ctrl_every == 0:
                    handover = True
                    break
                if k >= fault_tick:
                    schedule.apply(k)
                    fault_tick = schedule.next_tick
                d = self.disturbance.sample(t, plant.x[POS])
                try:
                    if k % imu_every == 0:
                        x = plant.x
                        self.estimator.on_imu(
                            self.imu.sample(t, x[QUAT], x[OMEGA], plant.acceleration)
                        )
                    if k % pose_every == 0:
                        self.pose.measure(t, plant.x[POS], plant.x[QUAT])
                    for sample in self.pose.arrived(t):
                        self.estimator.on_pose(sample)
                    if k % ctrl_every == 0:
                        est = self.estimator.estimate()
                    if perception is not None and k % cam_every == 0:
                        perception.on_frame(t, plant.x, est, self._rng_camera)
                    if k % ctrl_every == 0:
                        if k == pause:
                            self.tick, self.estimate = k, est
                            yield
                            pause = self._pause_tick
                        ref = self.reference.reference(t)
                        cmd = self.controller.update(t, est, ref)
                except (FloatingPointError, ZeroDivisionError, np.linalg.LinAlgError) as err:
                    status, reason = ExitStatus.NUMERICAL_FAILURE, f"flight software: {err}"
                    break
                if k % log_every == 0:
                    self._log(t, est, ref, cmd, d)
                    self._monitor_step(t)
                    if should_stop is not None and k % stop_every == 0 and should_stop():
                        raise FlightAbortedError(f"flight stopped from outside at t = {t:.3f} s")
                if k == self.n_ticks:
                    break
                plant.step(cmd.throttles, d, dt)
                t = (k + 1) * dt
                if geometry_args is None:
                    code = check_mission_state(
                        plant.x, lo, hi, ref.position, limit, radius, mission_airborne
                    )
                    pole, hit = -1, int(Hit.GROUND)
                else:
                    airborne = airborne or plant.x[2] > radius
                    code, clearance, pole, hit = check_world_state(
                        plant.x, lo, hi, radius, airborne, goal_or_nan, goal_radius, *geometry_args
                    )
                    self.min_clearance_m = min(self.min_clearance_m, clearance)
                    if code == STATE_OK and limit < np.inf:
                        err = plant.x[POS] - ref.position
                        if float(err @ err) > limit * limit:
                            code = STATE_TRACKING_LOST
                if code != STATE_OK:
                    status, reason = self._check_end(code, t, pole, hit, ref.position, limit)
                    self._log(t, est, ref, cmd, d)
                    break
            if not handover:
                break
            assert compiled is not None
            outcome = yield from self._fly_compiled(
                compiled, k, airborne, mission_airborne, should_stop, stop_every
            )
            if outcome is None:  # ended in the compiled loop
                status, reason, t, k = self._compiled_end
                ended = True
            else:  # the monitor reacted: the flight goes on in the Python loop
                k_first, est, ref, cmd, airborne = outcome
                pause = self._pause_tick
                compiled = None
        self.tick = k
        return status, reason, t, time.perf_counter() - wall0

    def _check_end(
        self, code: int, t: float, pole: int, hit: int, ref_position: np.ndarray, limit: float
    ) -> tuple[ExitStatus, str]:
        """(status, reason) of a truth check's code that ends the flight at ``t``."""
        if code == STATE_TRACKING_LOST:
            err_m = float(np.linalg.norm(self.plant.x[POS] - ref_position))
            return (
                ExitStatus.TRACKING_LOST,
                f"{err_m:.2f} m from the reference (limit {limit:g} m) at t = {t:.3f} s",
            )
        if code == STATE_NOT_FINITE:
            return ExitStatus.NUMERICAL_FAILURE, "non-finite plant state"
        if code == STATE_OUT_OF_BOUNDS:
            pos = self.plant.x[POS]
            return ExitStatus.OUT_OF_BOUNDS, f"left the world box at {pos.round(2)}"
        if code == STATE_COLLISION:
            what = f"pole {pole}" if hit == Hit.POLE else Hit(hit).name.lower()
            self.collision = (t, what, int(pole) if hit == Hit.POLE else None)
            return ExitStatus.COLLISION, f"hit {what} at t = {t:.3f} s"
        return ExitStatus.GOAL_REACHED, "within the goal radius"

    def _fly_compiled(
        self,
        compiled: CompiledLoop,
        k: int,
        airborne: bool,
        mission_airborne: np.ndarray,
        should_stop: Callable[[], bool] | None,
        stop_every: int,
    ) -> Generator[None, None, tuple[int, State, Reference, Command, bool] | None]:
        """Fly from the top of control tick ``k`` in the compiled loop (:mod:`tubefly.sim.kernel`).

        Python runs only at the events: depth frames (perception and planning), pauses,
        the once-per-second ``should_stop``, the observer's initialisation. Returns None
        when the flight ended (``_compiled_end`` holds status, reason, t, tick), or, when
        the fault monitor reacted, (next tick, estimate, reference, command, airborne) for
        the Python loop.
        """
        sc = self.scenario
        n = self.n_ticks
        cam_every = sc.rates.ticks("camera_hz")
        perception = self.perception
        compiled.enter(airborne, mission_airborne)
        phase = PHASE_TOP
        f = compiled.f
        while True:
            sensed = phase == PHASE_CONTROL  # tick k's sensing done (its events handled)
            k_stop = n + 1
            if perception is not None:
                k_stop = (k // cam_every + 1) * cam_every if sensed or k % cam_every else k
            if self._pause_tick > k or (self._pause_tick == k and not sensed):
                k_stop = min(k_stop, self._pause_tick)
            # back in Python once a simulated second, should_stop or not: a kernel call
            # holds the GIL, and a flight without camera events (hover, track) was one
            # call, seconds long, during which a sweep worker's orphan watchdog could not
            # run (its workers outlived a killed sweep by a whole flight)
            nxt = k if not sensed and k % stop_every == 0 else (k // stop_every + 1) * stop_every
            k_stop = min(k_stop, nxt)
            extra = None
            if perception is not None:
                rep = perception.last_report
                latency = rep.latency_ms if rep else np.nan
                extra = np.array([perception.n_obstacles, perception.buffer_m, latency])
            try:
                ev = compiled.window(k, phase, k_stop, extra)
            except (FloatingPointError, ZeroDivisionError) as err:
                compiled.sync_out()
                k = int(f[K_F_TICK])
                self._compiled_end = (
                    ExitStatus.NUMERICAL_FAILURE,
                    f"flight software: {err}",
                    k * self.dt,
                    k,
                )
                return None
            compiled.sync_out()
            k = int(f[K_F_TICK])
            if not np.isnan(f[K_F_REACT_T]):
                assert self.slowdown is not None
                self.slowdown.set_rate(float(f[K_F_REACT_T]), float(f[K_F_REACT_RATE]))
            if ev == EV_INIT:  # the observer's ground initialisation (Python), then on
                compiled.initialise_observer(k)
                phase = PHASE_AFTER_IMU
                continue
            if ev == EV_SENSED:
                t = k * self.dt
                est = compiled.estimate()
                if should_stop is not None and k % stop_every == 0 and should_stop():
                    raise FlightAbortedError(f"flight stopped from outside at t = {t:.3f} s")
                if perception is not None and k % cam_every == 0:
                    perception.on_frame(t, self.plant.x, est, self._rng_camera)
                if k == self._pause_tick:
                    self.tick, self.estimate = k, est
                    yield
                phase = PHASE_CONTROL
                continue
            if ev == EV_REACT:
                est, ref, cmd, airborne = compiled.leave()
                return k + 1, est, ref, cmd, airborne
            goal = self.perception is not None
            status, reason = ExitStatus.COMPLETED, "mission completed"
            if goal:
                status, reason = ExitStatus.TIMEOUT, f"goal not reached in {sc.duration_s:g} s"
            t = k * self.dt
            if ev == EV_CHECK:
                t = (k + 1) * self.dt
                status, reason = self._check_end(
                    int(f[K_F_CODE]),
                    t,
                    int(f[K_F_POLE]),
                    int(f[K_F_HIT]),
                    compiled.ref[0:3].copy(),
                    compiled.limit,
                )
            compiled.leave()
            self._compiled_end = (status, reason, t, k)
            return None

    def _summary(self, status: ExitStatus, reason: str, t: float, wall: float) -> dict[str, Any]:
        log = self.recorder.finish({})
        sc = self.scenario
        summary: dict[str, Any] = {
            "status": status.value,
            "reason": reason,
            "scenario": sc.name,
            "controller": self.controller.name,
            "disturbance": sc.disturbance.kind.value,
            "seed": sc.seed,
            "state_source": self.estimator.name,
            "perfect_state": sc.perfect_state,
            "sim_time_s": round(t, 6),
            "wall_time_s": round(wall, 4),
            "realtime_factor": round(t / wall, 2) if wall > 0 else None,
            "tubefly_version": __version__,
        }
        budget = getattr(self.controller.position_loop, "budget", None)
        eta = None if budget is None else self.controller.position_loop.gains.eta_mps2
        summary.update(tracking_metrics(log, sc, self.truth.drag, eta_mps2=eta))
        if budget is not None:  # CASC states the uncertainty budget its K comes from
            summary.update(budget())
        summary.update(estimation_metrics(log, sc.mission.wait_s))
        summary.update(control_effort(log, self.truth.hover_throttle))
        if self.world is not None:
            summary.update(self._world_summary())
            summary.update(self._failure(status.value, log))
        else:
            summary.update(self._mission_failure(status, t))
        summary.update(self.monitor.summary(t))
        status = getattr(self.estimator, "status", None)
        if status is not None:
            summary["observer_health"] = status.health.value
            summary["observer_poses_rejected"] = status.poses_rejected
            summary["observer_resets"] = status.resets
        return summary


def fly(
    scenario: Scenario,
    *,
    record_every: int = 0,
    truth: VehicleParams | None = None,
    world: World | None = None,
    should_stop: Callable[[], bool] | None = None,
    compiled: bool = True,
    before_first_frame: Callable[[], None] | None = None,
) -> FlightResult:
    """Build and fly one scenario.

    ``record_every`` > 0 also collects recording events (:mod:`tubefly.sim.events`): the
    cloud and the planning cycle of every such depth frame, the map every 60th frame.
    ``truth`` and ``world``: the true vehicle and the world, if already loaded (e.g.
    shipped to a sweep's worker as :class:`~tubefly.sim.scenario.FlightInputs`); by
    default they are read from the scenario's files. ``should_stop``: see
    :meth:`Flight.run`. ``compiled`` False flies the Python tick loop throughout (the
    reference the compiled loop is checked against; the results are the same).
    ``before_first_frame``: called once before a world flight's first depth frame
    (:attr:`Perception.before_first_frame`).
    """
    flight = Flight(
        scenario, record_every=record_every, truth=truth, world=world, compiled=compiled
    )
    if flight.perception is not None:
        flight.perception.before_first_frame = before_first_frame
    return flight.run(should_stop)
