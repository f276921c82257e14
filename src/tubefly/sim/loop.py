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
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
from numba import njit

from tubefly import __version__
from tubefly.control.factory import make_flight_controller
from tubefly.control.stack import FlightController
from tubefly.dynamics.disturbance import make_disturbance
from tubefly.dynamics.plant import OMEGA, POS, QUAT, ROTOR, VEL, Plant
from tubefly.errors import ConfigError
from tubefly.estimation.base import Estimator, PerfectState
from tubefly.estimation.observer import ErrorStateObserver
from tubefly.params import NominalVehicle, VehicleParams
from tubefly.planning.config import PlanReport
from tubefly.planning.rtip import RtipPlanner
from tubefly.planning.tube import BufferMode, collision_buffer, make_phi_law
from tubefly.rotation import quat_from_yaw
from tubefly.sensing.depth import DepthCamera
from tubefly.sensing.imu import Imu
from tubefly.sensing.obstacles import count_obstacles
from tubefly.sensing.pose import PoseSensor
from tubefly.sim.log import Channel, FlightLog, LogRecorder
from tubefly.sim.metrics import (
    control_effort,
    estimation_metrics,
    section_metrics,
    tracking_metrics,
)
from tubefly.sim.mission import ReferenceSource, make_reference_source
from tubefly.sim.scenario import MissionKind, Scenario
from tubefly.types import Command, State
from tubefly.world.collision import Hit, check_collision_nb
from tubefly.world.forest import World, resolve_world

STATE_OK, STATE_NOT_FINITE, STATE_OUT_OF_BOUNDS = 0, 1, 2


@njit(cache=True)
def check_state(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> int:
    """STATE_NOT_FINITE, STATE_OUT_OF_BOUNDS (position outside [lo, hi]) or STATE_OK."""
    for v in x:
        if not np.isfinite(v):
            return STATE_NOT_FINITE
    for i in range(3):
        if x[i] < lo[i] or x[i] > hi[i]:
            return STATE_OUT_OF_BOUNDS
    return STATE_OK


STATE_COLLISION, STATE_AT_GOAL = 3, 4


@njit(cache=True)
def check_world_state(
    x: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    radius: float,
    airborne: bool,
    goal: np.ndarray,
    goal_radius: float,
    poles: np.ndarray,
    grid_f: np.ndarray,
    grid_i: np.ndarray,
    cell_start: np.ndarray,
    cell_items: np.ndarray,
    bounds_min: np.ndarray,
    bounds_max: np.ndarray,
) -> tuple[int, float, int, int]:
    """All truth checks of a tick in a world, in order: (code, clearance m, pole, hit).

    code: check_state's, then STATE_COLLISION (poles or, once airborne, the ground), then
    STATE_AT_GOAL (within ``goal_radius`` of ``goal``; pass a NaN goal to never stop).
    """
    code = check_state(x, lo, hi)
    if code != STATE_OK:
        return code, np.inf, -1, 0
    clearance, pole, collided, hit, _ = check_collision_nb(
        x[0:3],
        radius,
        airborne,
        poles,
        grid_f,
        grid_i,
        cell_start,
        cell_items,
        bounds_min,
        bounds_max,
    )
    if collided and hit != Hit.BOUNDS:
        return STATE_COLLISION, clearance, pole, hit
    d2 = (x[0] - goal[0]) ** 2 + (x[1] - goal[1]) ** 2 + (x[2] - goal[2]) ** 2
    if d2 <= goal_radius * goal_radius:
        return STATE_AT_GOAL, clearance, pole, hit
    return STATE_OK, clearance, pole, hit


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


@dataclass(frozen=True)
class FlightResult:
    """What a flight gives back: its status, a flat JSON-able summary and the log."""

    status: ExitStatus
    summary: dict[str, Any]
    log: FlightLog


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
        unit = name.rsplit("_", 1)[-1] if "_" in name else "-"
        chans.append(Channel(name, unit, int(np.size(value))))
    return chans


class Perception:
    """Depth camera -> point cloud -> obstacle count -> Phi law -> buffer -> planner.

    The camera casts its rays from the true pose (truth side) and builds the cloud with
    the estimated pose; everything after it is flight software and sees only the cloud.
    """

    def __init__(
        self,
        scenario: Scenario,
        world: World,
        nominal: NominalVehicle,
        controller: FlightController,
        planner: RtipPlanner,
    ) -> None:
        self.camera = DepthCamera(scenario.camera)
        self.geometry = world.geometry
        self.count_config = scenario.obstacle_count
        law = scenario.phi_law
        if "cloud_period_s" not in law.model_fields_set:  # the camera's actual period
            law = law.model_copy(update={"cloud_period_s": 1.0 / scenario.rates.camera_hz})
        self.phi_law = make_phi_law(law)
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
        self.fixed_buffer_m = scenario.tube.fixed_buffer_m
        self.radius_m = nominal.radius_m
        self.n_obstacles = 0
        self.buffer_m = float("nan")
        self.latencies_ms: list[float] = []
        self.last_report: PlanReport | None = None
        if has_tube:
            controller.set_phi(self.phi_law.phi)

    def on_frame(self, t: float, true_x: np.ndarray, est: State, rng: np.random.Generator) -> None:
        """One depth frame: perceive, set Phi, replan."""
        frame = self.camera.render(
            self.geometry, true_x[POS], true_x[QUAT], est.position, est.quat, rng, stamp=t
        )
        # ground segmentation (flight software, from the cloud alone): the planner keeps
        # its paths above the ground by its altitude band, so ground returns only cost time
        points = frame.points_world
        points = points[points[:, 2] >= self.count_config.ground_z_m]
        self.n_obstacles = count_obstacles(points, self.count_config)
        clear = self.last_report.goal_path_clear if self.last_report is not None else False
        phi = self.phi_law.update(t, self.n_obstacles, clear)
        bound = self.controller.bound_m()
        if bound is not None:
            self.controller.set_phi(phi)
        self.buffer_m = collision_buffer(
            self.buffer_mode,
            self.radius_m,
            bound if bound is not None else 0.0,
            self.fixed_buffer_m,
        )
        self.last_report = self.planner.on_cloud(t, points, est, self.buffer_m)
        self.latencies_ms.append(self.last_report.latency_ms)


class Flight:
    """All subsystems of one flight, wired; :meth:`run` flies it once."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        rates = scenario.rates
        self.truth: VehicleParams = scenario.truth_vehicle()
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
            self.world = resolve_world(scenario.world.name, seed, **scenario.world.options())
            start = np.array(self.world.start, dtype=float)
        self.plant = Plant(self.truth, start, quat_from_yaw(scenario.initial.yaw_rad))
        self.disturbance = make_disturbance(
            scenario.disturbance,
            dt_s=self.dt,
            duration_s=scenario.duration_s,
            seed=int(rng_wind.integers(2**63)),
        )
        self.imu = Imu(self.truth.imu, rates.imu_hz, rng_imu)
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
        self.controller = make_flight_controller(scenario.controller.kind, self.nominal)
        self.reference: ReferenceSource
        self.perception: Perception | None = None
        if scenario.mission.kind is MissionKind.WORLD:
            assert self.world is not None  # the scenario validator guarantees it
            self.planner = RtipPlanner(
                scenario.planner,
                start_position=start,
                goal=np.array(self.world.goal, dtype=float),
                start_yaw=scenario.initial.yaw_rad,
            )
            self.reference = self.planner
            self.perception = Perception(
                scenario, self.world, self.nominal, self.controller, self.planner
            )
        else:
            self.reference = make_reference_source(scenario.mission, start)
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
        return {
            **out,
            **section_metrics(self.recorder.finish({}), sections, self.truth.hover_throttle),
            "phi_law": self.scenario.phi_law.kind.value,
            "buffer": p.buffer_mode.value,
            "goal_distance_final_m": round(float(np.linalg.norm(self.plant.x[POS] - goal)), 3),
            "plan_ms_median": round(float(np.median(lat)), 4) if lat.size else None,
            "plan_ms_p99": round(float(np.percentile(lat, 99)), 4) if lat.size else None,
            "replans": counters.replans,
            "emergency_stops": counters.emergency_stops,
        }

    def _true_b_inv(self, throttles: np.ndarray) -> float:
        """Secant thrust gain of the true rotor map at the collective throttle (metrics)."""
        collective = float(np.mean(throttles))
        total = 4.0 * float(self.truth.rotors.force_at_throttle(collective))
        return self.truth.body.mass_kg * collective / total if total > 0 else np.nan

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
            "b_inv_true_throttle_per_mps2": self._true_b_inv(cmd.throttles),
        }
        values.update(self.controller.position_loop.diagnostics())
        p = self.perception
        if p is not None:
            values["obstacle_count"] = p.n_obstacles
            values["buffer_m"] = p.buffer_m
            values["plan_latency_ms"] = p.last_report.latency_ms if p.last_report else np.nan
        self.recorder.record(values)

    def run(self) -> FlightResult:
        """Fly until the mission ends or something ends the flight."""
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
        status, reason = ExitStatus.COMPLETED, "mission completed"
        if goal is not None:
            status, reason = ExitStatus.TIMEOUT, f"goal not reached in {sc.duration_s:g} s"
        cmd = Command(np.zeros(4), 0.0, np.zeros(3))
        est = ref = None
        wall0 = time.perf_counter()
        t = 0.0
        for k in range(self.n_ticks + 1):
            t = k * dt
            d = self.disturbance.sample(t, plant.x[POS])
            try:
                if k % imu_every == 0:
                    x = plant.x
                    self.estimator.on_imu(self.imu.sample(t, x[QUAT], x[OMEGA], plant.acceleration))
                if k % pose_every == 0:
                    self.pose.measure(t, plant.x[POS], plant.x[QUAT])
                for sample in self.pose.arrived(t):
                    self.estimator.on_pose(sample)
                if k % ctrl_every == 0:
                    est = self.estimator.estimate()
                if perception is not None and k % cam_every == 0:
                    perception.on_frame(t, plant.x, est, self._rng_camera)
                if k % ctrl_every == 0:
                    ref = self.reference.reference(t)
                    cmd = self.controller.update(t, est, ref)
            except (FloatingPointError, ZeroDivisionError, np.linalg.LinAlgError) as err:
                status, reason = ExitStatus.NUMERICAL_FAILURE, f"flight software: {err}"
                break
            if k % log_every == 0:
                self._log(t, est, ref, cmd, d)
            if k == self.n_ticks:
                break
            plant.step(cmd.throttles, d, dt)
            t = (k + 1) * dt
            if geometry_args is None:
                code = check_state(plant.x, lo, hi)
            else:
                airborne = airborne or plant.x[2] > radius
                code, clearance, pole, hit = check_world_state(
                    plant.x, lo, hi, radius, airborne, goal_or_nan, goal_radius, *geometry_args
                )
                self.min_clearance_m = min(self.min_clearance_m, clearance)
            if code == STATE_NOT_FINITE:
                status, reason = ExitStatus.NUMERICAL_FAILURE, "non-finite plant state"
                self._log(t, est, ref, cmd, d)
                break
            if code == STATE_OUT_OF_BOUNDS:
                pos = plant.x[POS]
                status, reason = ExitStatus.OUT_OF_BOUNDS, f"left the world box at {pos.round(2)}"
                self._log(t, est, ref, cmd, d)
                break
            if code == STATE_COLLISION:
                what = f"pole {pole}" if hit == Hit.POLE else Hit(hit).name.lower()
                self.collision = (t, what, int(pole) if hit == Hit.POLE else None)
                status, reason = ExitStatus.COLLISION, f"hit {what} at t = {t:.3f} s"
                self._log(t, est, ref, cmd, d)
                break
            if code == STATE_AT_GOAL:
                status, reason = ExitStatus.GOAL_REACHED, "within the goal radius"
                self._log(t, est, ref, cmd, d)
                break
        wall = time.perf_counter() - wall0
        summary = self._summary(status, reason, t, wall)
        log = self.recorder.finish(summary)
        return FlightResult(status=status, summary=summary, log=log)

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
        summary.update(tracking_metrics(log, sc, self.truth.drag))
        summary.update(estimation_metrics(log, sc.mission.wait_s))
        summary.update(control_effort(log, self.truth.hover_throttle))
        if self.world is not None:
            summary.update(self._world_summary())
        status = getattr(self.estimator, "status", None)
        if status is not None:
            summary["observer_health"] = status.health.value
            summary["observer_poses_rejected"] = status.poses_rejected
            summary["observer_resets"] = status.resets
        return summary


def fly(scenario: Scenario) -> FlightResult:
    """Build and fly one scenario."""
    return Flight(scenario).run()
