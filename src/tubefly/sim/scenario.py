"""Scenarios: what is flown (mission), by what (vehicle, controller), in what (wind).

A scenario file is TOML; shipped ones live in ``scenarios/`` and are named without the
extension (``hover``). Every table is strict: unknown keys are refused and each value is
validated, with a one-line error naming the field. The true vehicle comes from a vehicle
file; the nominal vehicle the flight software believes is derived from it through the
``[mismatch]`` table, or given whole as ``[nominal]``.
"""

from __future__ import annotations

import functools
import math
import sys
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import Field, field_validator, model_validator

from tubefly.config import StrictModel, validated
from tubefly.control.factory import ControllerKind
from tubefly.dynamics.disturbance import DisturbanceConfig
from tubefly.errors import ConfigError
from tubefly.params import (
    MISMATCH_PRESETS,
    Mismatch,
    NominalVehicle,
    VehicleParams,
    is_path,
    load_vehicle,
    parse_toml,
    read_text,
    resolve_shipped,
    vehicle_from_text,
)
from tubefly.planning.config import PlannerConfig
from tubefly.planning.tube import BufferMode, PhiLawConfig, PhiLawKind
from tubefly.sensing.depth import DepthCameraConfig
from tubefly.sensing.obstacles import ObstacleCountConfig
from tubefly.world.forest import PRESETS, World, resolve_world, world_from_text

MAX_DURATION_S = 3600.0
"""Longest flight, s (the log of an hour at 100 Hz is 360 000 samples)."""
MAX_PHYSICS_HZ = 100_000.0
"""Fastest physics rate, Hz."""

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Seconds = Annotated[float, Field(ge=0, le=MAX_DURATION_S, allow_inf_nan=False)]
"""A time or duration within one flight, s (finite, at most an hour)."""
PositiveSeconds = Annotated[float, Field(gt=0, le=MAX_DURATION_S, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Metres = Annotated[float, Field(ge=-1e5, le=1e5, allow_inf_nan=False)]
"""A coordinate, m (finite, within 100 km)."""
Rate = Annotated[float, Field(gt=0, le=MAX_PHYSICS_HZ, allow_inf_nan=False)]


class Rates(StrictModel):
    """Loop rates, Hz. Every rate must divide the physics rate (an integer tick count).

    Defaults: DESIGN.md, except pose and camera, whose paper rates (30 and 60 Hz) do not
    divide 1 kHz: the nearest rates that do, 31.25 Hz (every 32 ms) and 62.5 Hz (16 ms).
    """

    physics_hz: Rate = 1000.0
    imu_hz: Rate = 500.0
    control_hz: Rate = 500.0
    pose_hz: Rate = 31.25
    camera_hz: Rate = 62.5
    log_hz: Rate = 100.0

    @model_validator(mode="after")
    def _divide_physics(self) -> Rates:
        for name in ("imu_hz", "control_hz", "pose_hz", "camera_hz", "log_hz"):
            rate = getattr(self, name)
            ratio = self.physics_hz / rate
            if rate > self.physics_hz or abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise ValueError(
                    f"{name} = {rate} Hz does not divide physics_hz = {self.physics_hz} Hz "
                    f"(allowed: physics_hz / n for an integer n)"
                )
        return self

    def ticks(self, name: str) -> int:
        """Physics ticks per period of the named rate."""
        return round(self.physics_hz / getattr(self, name))


class MissionKind(StrEnum):
    """What the vehicle is asked to do."""

    HOVER = "hover"
    """Wait on the ground, climb to ``altitude_m`` (quintic, ``climb_s``), hold ``hold_s``."""
    WORLD = "world"
    """Fly from the world's start to its goal with the R-TIP planner, seeing the world
    only through the depth camera; ends at the goal, at a collision or at ``timeout_s``."""
    TRACK = "track"
    """Take off as for hover, hold ``settle_s``, then fly a horizontal figure-eight for
    ``eight_s`` (x = A_x sin th, y = A_y sin 2th, th_dot ramped up over ``ramp_s``) with
    peak speed ``peak_speed_mps``."""


class Mission(StrictModel):
    """The reference the position loop follows (a planner replaces it in forest flights).

    tracking_limit_m: a hover or track flight ends ``TRACKING_LOST`` when the true
    position is farther than this from the reference (m, 3-D; None: no limit). Hover and
    track flights also end ``COLLISION`` when, once airborne, the vehicle's sphere
    touches the ground. World flights are judged by the world (collision, goal).
    """

    kind: MissionKind = MissionKind.HOVER
    altitude_m: Annotated[float, Field(gt=0, le=1000.0, allow_inf_nan=False)] = 2.0
    wait_s: Seconds = 1.0
    climb_s: PositiveSeconds = 3.0
    hold_s: Seconds = 10.0
    yaw_rad: Annotated[float, Field(ge=-100.0, le=100.0, allow_inf_nan=False)] = 0.0
    settle_s: Seconds = 1.0
    eight_s: PositiveSeconds = 36.0
    ramp_s: PositiveSeconds = 3.0
    eight_amplitude_m: tuple[
        Annotated[float, Field(gt=0, le=1e4, allow_inf_nan=False)],
        Annotated[float, Field(gt=0, le=1e4, allow_inf_nan=False)],
    ] = (8.0, 4.0)
    peak_speed_mps: Annotated[float, Field(gt=0, le=100.0, allow_inf_nan=False)] = 5.0
    tracking_limit_m: Annotated[float, Field(gt=0, le=1e4, allow_inf_nan=False)] | None = 1.0

    @property
    def takeoff_end_s(self) -> float:
        """When the climb ends."""
        return self.wait_s + self.climb_s

    @property
    def tracking_start_s(self) -> float:
        """When the figure-eight starts (track) or the hold starts (hover)."""
        if self.kind is MissionKind.TRACK:
            return self.takeoff_end_s + self.settle_s
        return self.takeoff_end_s

    @property
    def duration_s(self) -> float:
        """Length of the mission."""
        if self.kind is MissionKind.TRACK:
            return self.tracking_start_s + self.eight_s
        return self.wait_s + self.climb_s + self.hold_s


class ControllerConfig(StrictModel):
    """Which position loop flies."""

    kind: ControllerKind = ControllerKind.CASC


PoleCount = Annotated[int, Field(ge=0, le=10_000)]
"""Poles of one preset section (at most 10 000: more cannot stand apart in any section)."""


class WorldChoice(StrictModel):
    """Which world to fly in: a preset (``world1``, ``world2``) or a world file path.

    seed: the world generator's seed; None uses the scenario seed, so ``--seed N``
    changes the forest and the noise together, and every controller flies the same ones.
    """

    name: Annotated[str, Field(min_length=1, max_length=4096)] = "world1"
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] | None = None
    n_poles: (
        PoleCount | Annotated[tuple[PoleCount, ...], Field(min_length=1, max_length=16)] | None
    ) = None
    """Poles of a preset (world1: one count; world2: one per section); None: the paper's."""

    @property
    def is_file(self) -> bool:
        """Whether ``name`` is a world file rather than a preset."""
        return self.name not in PRESETS

    def options(self) -> dict[str, Any]:
        """Generator options of a preset."""
        return {} if self.n_poles is None else {"n_poles": self.n_poles}


class TubeConfig(StrictModel):
    """The planner's collision buffer (``tubefly.planning.tube``).

    buffer: ``tube`` (vehicle radius + the controller's bound) or ``fixed``; None picks
    ``tube`` for controllers that have a tube (CASC) and ``fixed`` for the others.
    fixed_buffer_m: the buffer of ``fixed``, m; None: the buffer of CASC's default tube
    at the Phi law's first Phi (so a PID flies the same buffer as CASC, and a
    comparison isolates the controller; the authors' setup had 0.4 m).
    """

    buffer: BufferMode | None = None
    fixed_buffer_m: PositiveFloat | None = None
    uncertainty_sigmas: Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False)] = 3.0
    """Mode ``tube``: the buffer also covers this many standard deviations of the
    observer's horizontal position estimate
    (``ErrorStateObserver.position_uncertainty_xy_m``), so the tube, which CASC
    guarantees on the estimate, holds for the truth too (0: the tube alone); applied
    by :class:`~tubefly.sim.loop.Perception` at every depth frame (docs/adaptation_laws.md,
    sec. 9)."""


class Bounds(StrictModel):
    """World box the vehicle must stay inside (m, W); leaving it ends the flight.

    Hover and track flights only (a world has its own bounds). ``x_m`` and ``y_m`` are
    (min, max) with min < max; ``z_max_m`` is the ceiling above the ground.
    """

    x_m: tuple[Metres, Metres] = (-50.0, 200.0)
    y_m: tuple[Metres, Metres] = (-50.0, 50.0)
    z_max_m: Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False)] = 30.0

    @model_validator(mode="after")
    def _ordered(self) -> Bounds:
        for name in ("x_m", "y_m"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: must be (min, max) with min < max (got ({lo}, {hi}))")
        return self


Vector3 = tuple[Finite, Finite, Finite]


class PoseOutlier(StrictModel):
    """One corrupted pose: the first pose measured at or after ``t_s`` is offset."""

    t_s: Seconds
    offset_m: tuple[Metres, Metres, Metres]


class RotorLoss(StrictModel):
    """A rotor that loses part of its thrust (and reaction torque) from ``t_s`` on.

    rotor: 0..3 (front-right, front-left, rear-left, rear-right). fraction: the share of
    its thrust lost, in (0, 1) (0.3: the rotor makes 70 % of what it should).
    """

    rotor: Annotated[int, Field(ge=0, le=3)] = 0
    fraction: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)]
    t_s: Seconds


class Gust(StrictModel):
    """A gust: ``vector_mps2`` (W, m/s^2, added to the disturbance) over [t_s, t_s + duration_s).

    Beyond the budget when its magnitude exceeds the disturbance bound D the controller
    was designed for (CASC's budget declares D = 3 m/s^2 horizontally, 1 m/s^2
    vertically: ``CascGains.D_mps2``). At most 100 m/s^2 (10 g).
    """

    t_s: Seconds
    duration_s: PositiveSeconds = 1.0
    vector_mps2: tuple[
        Annotated[float, Field(ge=-100, le=100, allow_inf_nan=False)],
        Annotated[float, Field(ge=-100, le=100, allow_inf_nan=False)],
        Annotated[float, Field(ge=-100, le=100, allow_inf_nan=False)],
    ]


class ImuBiasStep(StrictModel):
    """A step in the IMU's true biases at ``t_s`` (added to them; B frame).

    accel_mps2: at most 10 m/s^2 per axis; gyro_radps: at most 1 rad/s per axis.
    """

    t_s: Seconds
    accel_mps2: tuple[
        Annotated[float, Field(ge=-10, le=10, allow_inf_nan=False)],
        Annotated[float, Field(ge=-10, le=10, allow_inf_nan=False)],
        Annotated[float, Field(ge=-10, le=10, allow_inf_nan=False)],
    ] = (0.0, 0.0, 0.0)
    gyro_radps: tuple[
        Annotated[float, Field(ge=-1, le=1, allow_inf_nan=False)],
        Annotated[float, Field(ge=-1, le=1, allow_inf_nan=False)],
        Annotated[float, Field(ge=-1, le=1, allow_inf_nan=False)],
    ] = (0.0, 0.0, 0.0)


class Faults(StrictModel):
    """Faults injected on purpose (the observer's tests; faults beyond the budget).

    pose_dropouts_s: intervals [start, end) in s with no pose measurement at all.
    pose_outliers: single poses offset by a fixed vector.
    rotor_losses: rotors losing part of their thrust mid-flight (:class:`RotorLoss`).
    gusts: gusts added to the disturbance (:class:`Gust`).
    imu_bias_steps: steps of the IMU's true biases (:class:`ImuBiasStep`).

    The flight's summary names the faults injected and what the flight software noticed
    (:mod:`tubefly.sim.faults`). Every fault must start within the flight.
    """

    pose_dropouts_s: Annotated[tuple[tuple[Seconds, Seconds], ...], Field(max_length=1000)] = ()
    pose_outliers: Annotated[tuple[PoseOutlier, ...], Field(max_length=1000)] = ()
    rotor_losses: Annotated[tuple[RotorLoss, ...], Field(max_length=4)] = ()
    gusts: Annotated[tuple[Gust, ...], Field(max_length=1000)] = ()
    imu_bias_steps: Annotated[tuple[ImuBiasStep, ...], Field(max_length=1000)] = ()

    @model_validator(mode="after")
    def _intervals(self) -> Faults:
        for i, (a, b) in enumerate(self.pose_dropouts_s):
            if not 0 <= a < b:
                raise ValueError(f"pose_dropouts_s[{i}] must be [start, end) with 0 <= start < end")
        rotors = [r.rotor for r in self.rotor_losses]
        if len(set(rotors)) < len(rotors):
            raise ValueError("rotor_losses: one entry per rotor")
        return self

    def start_times(self) -> list[tuple[str, float]]:
        """(kind, start time s) of every injected fault, in time order."""
        out = [("pose_dropout", a) for a, _ in self.pose_dropouts_s]
        out += [("pose_outlier", o.t_s) for o in self.pose_outliers]
        out += [("rotor_loss", r.t_s) for r in self.rotor_losses]
        out += [("gust", g.t_s) for g in self.gusts]
        out += [("imu_bias_step", b.t_s) for b in self.imu_bias_steps]
        return sorted(out, key=lambda kt: kt[1])


class MonitorReaction(StrEnum):
    """What the flight software does when its fault monitor raises an alarm."""

    SLOW = "slow"
    """Hover and track: slow the mission's clock to a stop (a smooth brake along the
    reference, over ``stop_s``) while the alarm lasts, and resume after it has been
    clear for ``clear_s``. World flights: report only (the planner has its own stops)."""
    NONE = "none"
    """Report only."""


class MonitorConfig(StrictModel):
    """The flight software's fault monitor (:mod:`tubefly.sim.faults`; not in paper).

    It sees what the flight software sees: an alarm is raised when CASC's sliding
    variable on the estimate leaves its boundary layer (|s_i| > Phi_i on some axis for
    ``persist_s``; controllers without a tube have no Phi to check) or when the observer
    reports DEGRADED (no accepted pose for a while); it clears after ``clear_s`` without
    either. ``reaction``: see :class:`MonitorReaction`. Times in s.
    """

    reaction: MonitorReaction = MonitorReaction.SLOW
    persist_s: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] = 0.1
    clear_s: Annotated[float, Field(gt=0, le=60.0, allow_inf_nan=False)] = 1.0
    stop_s: Annotated[float, Field(gt=0, le=60.0, allow_inf_nan=False)] = 2.0


class Initial(StrictModel):
    """Where the vehicle starts: landed at ``position_m`` with heading ``yaw_rad``.

    Hover and track flights only (a world gives its own start). ``position_m[2]`` must
    not be below the ground (z >= 0).
    """

    position_m: tuple[Metres, Metres, Metres] = (0.0, 0.0, 0.0)
    yaw_rad: Annotated[float, Field(ge=-100.0, le=100.0, allow_inf_nan=False)] = 0.0

    @model_validator(mode="after")
    def _above_ground(self) -> Initial:
        if self.position_m[2] < 0.0:
            raise ValueError(
                f"position_m: z = {self.position_m[2]:g} m is below the ground (z >= 0)"
            )
        return self


class Scenario(StrictModel):
    """One flight's whole configuration.

    Beyond each table's own checks, a scenario is refused when its values cannot
    describe a flight: a flight longer than :data:`MAX_DURATION_S` or with more log
    samples than :data:`MAX_LOG_SAMPLES`, a fault that starts after the flight's end, or
    ``[initial]`` given for a world mission (the world gives the start). Checks that
    need the vehicle and the world (a reference outside the bounds, a start touching a
    pole, ...) are made by :func:`load_inputs`.
    """

    name: Annotated[str, Field(max_length=200)] = "custom"
    vehicle: Annotated[str, Field(min_length=1, max_length=4096)] = "paper_quad"
    mismatch: Mismatch = Field(
        default=Mismatch(),
        description="a [mismatch] table, or a preset's name (MISMATCH_PRESETS)",
    )
    nominal: NominalVehicle | None = None
    rates: Rates = Rates()
    disturbance: DisturbanceConfig = DisturbanceConfig(kind="none")
    mission: Mission = Mission()
    controller: ControllerConfig = ControllerConfig()
    initial: Initial = Initial()
    bounds: Bounds = Bounds()
    faults: Faults = Faults()
    monitor: MonitorConfig = MonitorConfig()
    world: WorldChoice | None = None
    camera: DepthCameraConfig = DepthCameraConfig()
    obstacle_count: ObstacleCountConfig = ObstacleCountConfig()
    planner: PlannerConfig = PlannerConfig()
    phi_law: PhiLawConfig = PhiLawConfig(kind=PhiLawKind.FIXED, phi_fixed=0.5)
    tube: TubeConfig = TubeConfig()
    perfect_state: bool = Field(
        default=False,
        description="ablations only: the flight software sees truth instead of the observer",
    )
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0
    timeout_s: PositiveSeconds | None = None

    @field_validator("mismatch", mode="before")
    @classmethod
    def _mismatch_preset(cls, value: Any) -> Any:
        """A preset's name (``mismatch = "harsh"``) stands for its table."""
        if isinstance(value, str):
            if value not in MISMATCH_PRESETS:
                names = ", ".join(MISMATCH_PRESETS)
                raise ValueError(f"unknown preset {value!r} (shipped: {names})")
            return MISMATCH_PRESETS[value].model_dump()
        return value

    def truth_vehicle(self) -> VehicleParams:
        """The true vehicle (for the plant, sensors and metrics only)."""
        return load_vehicle(self.vehicle)

    def nominal_vehicle(self, truth: VehicleParams) -> NominalVehicle:
        """What the flight software believes."""
        return self.nominal or NominalVehicle.from_truth(truth, self.mismatch)

    @model_validator(mode="after")
    def _world_mission(self) -> Scenario:
        if self.mission.kind is MissionKind.WORLD and self.world is None:
            raise ValueError("mission.kind 'world' needs a [world] table")
        if self.world is not None and self.initial.model_fields_set:
            raise ValueError("initial: does not apply with a [world] (the world gives the start)")
        duration = self.duration_s
        if duration > MAX_DURATION_S:
            raise ValueError(
                f"mission: lasts {duration:g} s, longer than {MAX_DURATION_S:g} s "
                "(shorten it or set timeout_s)"
            )
        samples = duration * self.rates.log_hz
        if samples > MAX_LOG_SAMPLES:
            raise ValueError(
                f"rates.log_hz: {self.rates.log_hz:g} Hz over {duration:g} s is {samples:.3g} "
                f"log samples (at most {MAX_LOG_SAMPLES:g})"
            )
        if duration * self.rates.physics_hz > MAX_PHYSICS_TICKS:
            raise ValueError(
                f"rates.physics_hz: {self.rates.physics_hz:g} Hz over {duration:g} s is more "
                f"than {MAX_PHYSICS_TICKS:g} physics steps"
            )
        for kind, t in self.faults.start_times():
            if t >= duration:
                raise ValueError(
                    f"faults: the {kind} at t = {t:g} s starts after the flight's end "
                    f"({duration:g} s)"
                )
        return self

    @property
    def duration_s(self) -> float:
        """Simulated time limit: ``timeout_s`` if given, else the mission's length."""
        if self.timeout_s is not None:
            return self.timeout_s
        if self.mission.kind is MissionKind.WORLD:
            return 90.0
        return self.mission.duration_s


MAX_LOG_SAMPLES = 2_000_000
"""Most log samples of one flight (about 2 GB of log at most)."""
MAX_PHYSICS_TICKS = 1e8
"""Most physics steps of one flight."""


# --------------------------------------------------------------------------------------
# Loading: the scenario and the contents of the files it reads
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FlightInputs:
    """One flight's scenario and the contents of every file it reads, in memory.

    Built by :func:`load_inputs`, validated as a whole. A sweep ships it to its workers
    (so a Dask worker anywhere flies the same flight without the files) and hashes it
    into the flight's key.

    Attributes:
        scenario: the validated scenario (file paths in it absolute).
        vehicle_text: the vehicle file's text.
        vehicle_name: its file name (for messages).
        world_text: a world file's text, or None (no world, or a preset).
        world_format: ``.toml`` or ``.json`` (the world file's format).
    """

    scenario: Scenario
    vehicle_text: str
    vehicle_name: str = "vehicle.toml"
    world_text: str | None = None
    world_format: str = ".toml"

    def truth_vehicle(self) -> VehicleParams:
        """The true vehicle, from the shipped text."""
        return vehicle_from_text(self.vehicle_text, self.vehicle_name)

    def world(self) -> World | None:
        """The world flown (a preset generated, or the shipped world file), or None."""
        choice = self.scenario.world
        if choice is None:
            return None
        seed = self.scenario.seed if choice.seed is None else choice.seed
        if self.world_text is None:
            return resolve_world(choice.name, seed, **choice.options())
        if choice.n_poles is not None:
            raise ConfigError("scenario.world.n_poles: applies to presets only")
        return world_from_text(self.world_text, self.world_format, Path(choice.name).name)


def _merge(data: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Overrides merged into the file's tables (a new ``kind`` replaces the table)."""
    data = dict(data)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            merged = dict(data[key])
            if "kind" in value and value["kind"] != merged.get("kind"):
                merged = {}
            merged.update(value)
            data[key] = merged
        else:
            data[key] = value
    return data


def _absolute(ref: Any, root: Path, *, presets: tuple[str, ...] = ()) -> Any:
    """A relative file path in ``ref`` made absolute against ``root``; other values as is."""
    if not isinstance(ref, str) or not ref or ref in presets or len(ref) > 4096 or "\x00" in ref:
        return ref
    path = Path(ref)
    if path.is_absolute():
        return ref
    try:
        here = (root / path).exists()
    except (OSError, ValueError):
        here = False
    if is_path(ref) or here:
        return str((root / path).absolute())
    return ref


def resolve_paths(data: dict[str, Any], root: Path) -> dict[str, Any]:
    """``data`` with its relative vehicle and world file paths made absolute against ``root``.

    A scenario file's paths are relative to its folder; a sweep's overrides to the spec's.
    """
    out = dict(data)
    if "vehicle" in out:
        out["vehicle"] = _absolute(out["vehicle"], root)
    world = out.get("world")
    if isinstance(world, dict) and "name" in world:
        out["world"] = {**world, "name": _absolute(world["name"], root, presets=tuple(PRESETS))}
    return out


def _reference_box(sc: Scenario, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box the reference of a hover or track mission stays in, m, W."""
    m = sc.mission
    lo, hi = start.copy(), start.copy()
    hi[2] += m.altitude_m
    if m.kind is MissionKind.TRACK:
        ax, ay = m.eight_amplitude_m
        lo[:2] -= (ax, ay)
        hi[:2] += (ax, ay)
    return lo, hi


def _check_world(sc: Scenario, world: World, radius_m: float) -> None:
    """The vehicle's sphere at the start and the goal clear of every pole; goal apart."""
    poles = world.poles
    for label, p in (("start", world.start), ("goal", world.goal)):
        if poles.shape[0] == 0:
            break
        d = np.hypot(poles[:, 0] - p[0], poles[:, 1] - p[1]) - poles[:, 2]
        touching = np.flatnonzero((d < radius_m) & (p[2] - radius_m < poles[:, 3]))
        if touching.size:
            i = int(touching[0])
            raise ConfigError(
                f"world.{label}: the vehicle's sphere (radius {radius_m:g} m) there overlaps "
                f"pole {i} ({d[i]:.3g} m from its surface)"
            )
    if sc.mission.kind is MissionKind.WORLD:
        apart = float(np.linalg.norm(world.goal - world.start))
        if apart <= sc.planner.goal_radius_m:
            raise ConfigError(
                f"world.goal: {apart:.3g} m from the start, within the goal radius "
                f"(planner.goal_radius_m = {sc.planner.goal_radius_m:g} m): nothing to fly"
            )


def check_inputs(inputs: FlightInputs, truth: VehicleParams | None = None) -> World | None:
    """Refuse inputs that validate table by table but cannot make a flight; the world.

    Needs the vehicle and the world: the ESC's time constant against the physics step
    (RK4 stability), a nominal vehicle derivable from the truth, the observer's sensor
    specifications, a hover or track reference inside the bounds, and in a world the
    start and goal clear of every pole and apart. Raises :class:`ConfigError`.
    """
    sc = inputs.scenario
    truth = truth or inputs.truth_vehicle()
    dt = 1.0 / sc.rates.physics_hz
    tau = truth.rotors.esc_time_constant_s
    if tau < dt:
        raise ConfigError(
            f"vehicle.rotors.esc_time_constant_s: {tau:g} s is shorter than the physics step "
            f"{dt:g} s (1 / scenario.rates.physics_hz): the integration would be unstable"
        )
    nominal = sc.nominal_vehicle(truth)
    if not sc.perfect_state and (nominal.imu is None or nominal.pose_sensor is None):
        raise ConfigError("scenario.nominal: the observer needs the imu and pose_sensor specs")
    world = inputs.world()
    if world is not None:
        _check_world(sc, world, truth.body.radius_m)
    if sc.mission.kind is MissionKind.WORLD:
        return world
    if world is not None:
        start = np.array(world.start, dtype=float)
        bounds_lo, bounds_hi = world.bounds_min.copy(), world.bounds_max.copy()
        where = "world.bounds"
    else:
        start = np.array(sc.initial.position_m, dtype=float)
        b = sc.bounds
        bounds_lo = np.array([b.x_m[0], b.y_m[0], -np.inf])
        bounds_hi = np.array([b.x_m[1], b.y_m[1], b.z_max_m])
        where = "scenario.bounds"
        if np.any(start < bounds_lo) or np.any(start > bounds_hi):
            raise ConfigError(
                f"scenario.initial.position_m: {start.tolist()} is outside the bounds "
                f"x {list(b.x_m)}, y {list(b.y_m)}, z below {b.z_max_m:g} m"
            )
    lo, hi = _reference_box(sc, start)
    if np.any(lo[:2] <= bounds_lo[:2]) or np.any(hi >= bounds_hi):  # the ground: a collision
        raise ConfigError(
            f"{where}: the {sc.mission.kind.value} reference spans {np.round(lo, 3).tolist()} "
            f"to {np.round(hi, 3).tolist()} m, not inside the bounds (the flight would end "
            "OUT_OF_BOUNDS)"
        )
    return world


@functools.lru_cache(maxsize=32)
def _parsed(text: str, name: str) -> dict[str, Any]:
    """A scenario file's table, cached by text (a sweep loads its base thousands of times).

    Shared: callers copy before they change it (:func:`_merge` and :func:`resolve_paths`
    build new tables).
    """
    return parse_toml(text, name, "scenario")


def load_inputs(name_or_path: str, *, root: Path | None = None, **overrides: Any) -> FlightInputs:
    """Load a scenario, every file it reads, and validate them together.

    ``name_or_path``: a shipped scenario name or a TOML path (relative to ``root``,
    default the working folder). ``overrides`` are merged into the file's tables
    (``disturbance={"kind": "sine"}`` updates that table; a new ``kind`` replaces it)
    before validation, so they are checked like file values. Relative vehicle and world
    file paths are taken relative to the scenario file's folder, those of ``overrides``
    relative to ``root``. Raises :class:`ConfigError` (one line naming the field).
    """
    root = Path.cwd() if root is None else root
    path = resolve_shipped(name_or_path, "scenarios", root)
    data = _parsed(read_text(path, "scenario"), path.name)
    if not data:
        raise ConfigError(
            f"scenario: {path.name} is empty (a scenario sets at least its mission or vehicle)"
        )
    data = _merge(resolve_paths(data, path.parent), resolve_paths(overrides, root))
    scenario = validated(Scenario, data, "scenario", strict=True)
    vpath = resolve_shipped(scenario.vehicle, "vehicles")
    vehicle_text = read_text(vpath, "vehicle")
    truth = vehicle_from_text(vehicle_text, vpath.name)
    world_text, world_format = None, ".toml"
    if scenario.world is not None and scenario.world.is_file:
        name = scenario.world.name
        wpath = Path(name)
        world_format = wpath.suffix.lower()
        if world_format not in (".toml", ".json"):
            raise ConfigError(
                f"scenario.world.name: unknown preset or world file {name[:80]!r} "
                f"(presets: {', '.join(PRESETS)}; files: .toml or .json)"
            )
        world_text = read_text(wpath, "world file")
    # interned: a sweep's thousands of flights share one copy of each file's text
    vehicle_text = sys.intern(vehicle_text)
    world_text = None if world_text is None else sys.intern(world_text)
    inputs = FlightInputs(scenario, vehicle_text, vpath.name, world_text, world_format)
    check_inputs(inputs, truth)
    return inputs


def load_scenario(name_or_path: str, **overrides: Any) -> Scenario:
    """Load and validate a shipped scenario (by name) or a TOML file, with overrides.

    See :func:`load_inputs` (this returns its scenario).
    """
    return load_inputs(name_or_path, **overrides).scenario


def check_finite(name: str, value: float) -> None:
    """Refuse NaN or infinite values with a one-line message."""
    if not math.isfinite(value):
        raise ConfigError(f"{name}: must be finite (got {value})")
