"""Scenarios: what is flown (mission), by what (vehicle, controller), in what (wind).

A scenario file is TOML; shipped ones live in ``scenarios/`` and are named without the
extension (``hover``). Every table is strict: unknown keys are refused and each value is
validated, with a one-line error naming the field. The true vehicle comes from a vehicle
file; the nominal vehicle the flight software believes is derived from it through the
``[mismatch]`` table, or given whole as ``[nominal]``.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Annotated, Any

from pydantic import Field, model_validator

from tubefly.config import StrictModel, validated
from tubefly.control.factory import ControllerKind
from tubefly.dynamics.disturbance import DisturbanceConfig
from tubefly.errors import ConfigError
from tubefly.params import (
    Mismatch,
    NominalVehicle,
    VehicleParams,
    load_vehicle,
    read_toml,
    resolve_shipped,
)
from tubefly.planning.config import PlannerConfig
from tubefly.planning.tube import BufferMode, PhiLawConfig, PhiLawKind
from tubefly.sensing.depth import DepthCameraConfig
from tubefly.sensing.obstacles import ObstacleCountConfig

PositiveFloat = Annotated[float, Field(gt=0)]


class Rates(StrictModel):
    """Loop rates, Hz. Every rate must divide the physics rate (an integer tick count).

    Defaults: DESIGN.md, except pose and camera, whose paper rates (30 and 60 Hz) do not
    divide 1 kHz: the nearest rates that do, 31.25 Hz (every 32 ms) and 62.5 Hz (16 ms).
    """

    physics_hz: PositiveFloat = 1000.0
    imu_hz: PositiveFloat = 500.0
    control_hz: PositiveFloat = 500.0
    pose_hz: PositiveFloat = 31.25
    camera_hz: PositiveFloat = 62.5
    log_hz: PositiveFloat = 100.0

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
    """The reference the position loop follows (a planner replaces it in forest flights)."""

    kind: MissionKind = MissionKind.HOVER
    altitude_m: PositiveFloat = 2.0
    wait_s: Annotated[float, Field(ge=0)] = 1.0
    climb_s: PositiveFloat = 3.0
    hold_s: Annotated[float, Field(ge=0)] = 10.0
    yaw_rad: float = 0.0
    settle_s: Annotated[float, Field(ge=0)] = 1.0
    eight_s: PositiveFloat = 36.0
    ramp_s: PositiveFloat = 3.0
    eight_amplitude_m: tuple[PositiveFloat, PositiveFloat] = (8.0, 4.0)
    peak_speed_mps: PositiveFloat = 5.0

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


class WorldChoice(StrictModel):
    """Which world to fly in: a preset (``world1``, ``world2``) or a world file path.

    seed: the world generator's seed; None uses the scenario seed, so ``--seed N``
    changes the forest and the noise together, and every controller flies the same ones.
    """

    name: str = "world1"
    seed: Annotated[int, Field(ge=0)] | None = None
    n_poles: Annotated[int, Field(ge=0)] | tuple[Annotated[int, Field(ge=0)], ...] | None = None
    """Poles of a preset (world1: one count; world2: one per section); None: the paper's."""

    def options(self) -> dict[str, Any]:
        """Generator options of a preset."""
        return {} if self.n_poles is None else {"n_poles": self.n_poles}


class TubeConfig(StrictModel):
    """The planner's collision buffer (``tubefly.planning.tube``).

    buffer: ``tube`` (vehicle radius + the controller's bound) or ``fixed``; None picks
    ``tube`` for controllers that have a tube (CASC) and ``fixed`` for the others.
    """

    buffer: BufferMode | None = None
    fixed_buffer_m: PositiveFloat = 0.4


class Bounds(StrictModel):
    """World box the vehicle must stay inside (m, W); leaving it ends the flight."""

    x_m: tuple[float, float] = (-50.0, 200.0)
    y_m: tuple[float, float] = (-50.0, 50.0)
    z_max_m: PositiveFloat = 30.0


class PoseOutlier(StrictModel):
    """One corrupted pose: the first pose measured at or after ``t_s`` is offset."""

    t_s: Annotated[float, Field(ge=0)]
    offset_m: tuple[float, float, float]


class Faults(StrictModel):
    """Sensor faults injected on purpose (to test the observer).

    pose_dropouts_s: intervals [start, end) in s with no pose measurement at all.
    pose_outliers: single poses offset by a fixed vector.
    """

    pose_dropouts_s: tuple[tuple[float, float], ...] = ()
    pose_outliers: tuple[PoseOutlier, ...] = ()

    @model_validator(mode="after")
    def _intervals(self) -> Faults:
        for i, (a, b) in enumerate(self.pose_dropouts_s):
            if not 0 <= a < b:
                raise ValueError(f"pose_dropouts_s[{i}] must be [start, end) with 0 <= start < end")
        return self


class Initial(StrictModel):
    """Where the vehicle starts: landed at ``position_m`` with heading ``yaw_rad``."""

    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0


class Scenario(StrictModel):
    """One flight's whole configuration."""

    name: str = "custom"
    vehicle: str = "paper_quad"
    mismatch: Mismatch = Mismatch()
    nominal: NominalVehicle | None = None
    rates: Rates = Rates()
    disturbance: DisturbanceConfig = DisturbanceConfig(kind="none")
    mission: Mission = Mission()
    controller: ControllerConfig = ControllerConfig()
    initial: Initial = Initial()
    bounds: Bounds = Bounds()
    faults: Faults = Faults()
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
    seed: Annotated[int, Field(ge=0)] = 0
    timeout_s: PositiveFloat | None = None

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
        return self

    @property
    def duration_s(self) -> float:
        """Simulated time limit: ``timeout_s`` if given, else the mission's length."""
        if self.timeout_s is not None:
            return self.timeout_s
        if self.mission.kind is MissionKind.WORLD:
            return 90.0
        return self.mission.duration_s


def load_scenario(name_or_path: str, **overrides: Any) -> Scenario:
    """Load a shipped scenario (by name) or a TOML file, with top-level overrides.

    Overrides are merged into the file's tables (``disturbance={"kind": "sine"}``
    updates that table) before validation, so they are checked like file values.
    """
    path = resolve_shipped(name_or_path, "scenarios")
    data = read_toml(path, "scenario")
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            merged = dict(data[key])
            if "kind" in value and value["kind"] != merged.get("kind"):
                merged = {}
            merged.update(value)
            data[key] = merged
        else:
            data[key] = value
    scenario = validated(Scenario, data, "scenario")
    scenario.truth_vehicle()  # validate the vehicle file now, with its own message
    return scenario


def check_finite(name: str, value: float) -> None:
    """Refuse NaN or infinite values with a one-line message."""
    if not math.isfinite(value):
        raise ConfigError(f"{name}: must be finite (got {value})")
