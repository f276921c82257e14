"""Vehicle parameters: the true vehicle (plant) and the nominal one (flight software).

A vehicle file (TOML, ``vehicles/*.toml``) describes the physical, *true* vehicle; every
value carries its unit in its key and its source in a comment. The flight software never
sees it: it gets a :class:`NominalVehicle`, derived from the truth through a
:class:`Mismatch` (the paper's default: thrust gain 20 % low, drag unknown, inertia off
by 10 %) or given explicitly.
"""

from __future__ import annotations

import math
import tomllib
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import Field, field_validator, model_validator

from tubefly.config import StrictModel, validated
from tubefly.errors import ConfigError
from tubefly.types import GRAVITY_MPS2

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
Vec3 = tuple[float, float, float]

# Motor layout of the X configuration, in the order front-right, front-left, rear-left,
# rear-right: (sign of x, sign of y) of each rotor's position, and its spin (+1 = CCW
# seen from above, whose reaction torque on the body is -kappa * F about body z).
MOTOR_XY_SIGNS = np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])
MOTOR_SPIN = np.array([1.0, -1.0, 1.0, -1.0])


class BodyParams(StrictModel):
    """Rigid body. ``inertia_kgm2`` is the full 3x3 tensor in B (symmetric, pos. def.)."""

    mass_kg: PositiveFloat
    inertia_kgm2: tuple[Vec3, Vec3, Vec3]
    radius_m: PositiveFloat = Field(description="collision sphere radius")

    @field_validator("inertia_kgm2")
    @classmethod
    def _inertia_is_physical(cls, value: tuple[Vec3, Vec3, Vec3]) -> tuple[Vec3, Vec3, Vec3]:
        J = np.asarray(value, dtype=float)
        if not np.allclose(J, J.T, atol=1e-12):
            raise ValueError("must be symmetric")
        if np.linalg.eigvalsh(J).min() <= 0:
            raise ValueError("must be positive definite")
        return value


class RotorParams(StrictModel):
    """Rotors and ESCs (eq. 21): throttle -> rotor speed (first-order lag) -> force.

    The ESC's steady rotor speed is affine in throttle,
    ``w_ss = w_max * (idle + (1 - idle) * throttle)``, and force and reaction torque
    grow with speed squared, so the true throttle-to-force map is nonlinear.
    """

    arm_length_m: PositiveFloat
    thrust_coefficient_N_per_radps2: PositiveFloat
    yaw_torque_coefficient_m: PositiveFloat = Field(description="reaction torque / thrust")
    rotor_speed_max_radps: PositiveFloat
    idle_fraction: Annotated[float, Field(ge=0, lt=1)]
    esc_time_constant_s: PositiveFloat

    def force_at_throttle(self, throttle: float | np.ndarray) -> float | np.ndarray:
        """Steady-state force of one rotor, N, at a throttle in [0, 1] (eq. 21, truth)."""
        w = self.rotor_speed_max_radps * (
            self.idle_fraction + (1.0 - self.idle_fraction) * np.clip(throttle, 0.0, 1.0)
        )
        return self.thrust_coefficient_N_per_radps2 * w * w

    def throttle_for_force(self, force_N: float) -> float:
        """Inverse of :meth:`force_at_throttle` (unclipped), for one rotor."""
        w = math.sqrt(max(force_N, 0.0) / self.thrust_coefficient_N_per_radps2)
        return (w / self.rotor_speed_max_radps - self.idle_fraction) / (1.0 - self.idle_fraction)


class AeroParams(StrictModel):
    """Quadratic drag of eq. (17): accel = -c * |v| * v per world axis, c in 1/m."""

    drag_coefficient_per_m: tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat]


class ImuParams(StrictModel):
    """IMU noise: white noise densities, bias random walks and initial bias spreads."""

    accel_noise_density_mps2_per_rthz: NonNegativeFloat
    gyro_noise_density_radps_per_rthz: NonNegativeFloat
    accel_bias_random_walk_mps3_per_rthz: NonNegativeFloat
    gyro_bias_random_walk_radps2_per_rthz: NonNegativeFloat
    accel_bias_initial_std_mps2: NonNegativeFloat
    gyro_bias_initial_std_radps: NonNegativeFloat


class PoseSensorParams(StrictModel):
    """Pose sensor standing in for visual-inertial SLAM: noise and latency."""

    position_noise_std_m: NonNegativeFloat
    attitude_noise_std_deg: NonNegativeFloat
    latency_s: NonNegativeFloat


class VehicleParams(StrictModel):
    """The true vehicle, as a vehicle file describes it."""

    name: str
    body: BodyParams
    rotors: RotorParams
    aero: AeroParams
    imu: ImuParams
    pose_sensor: PoseSensorParams

    @model_validator(mode="after")
    def _can_hover(self) -> VehicleParams:
        max_total = 4.0 * float(self.rotors.force_at_throttle(1.0))
        weight = self.body.mass_kg * GRAVITY_MPS2
        if max_total <= weight:
            raise ValueError(
                f"rotors: full throttle gives {max_total:.2f} N, below the weight "
                f"{weight:.2f} N: the vehicle cannot hover"
            )
        return self

    @cached_property
    def inertia(self) -> np.ndarray:
        """(3, 3) kg m^2, B."""
        return np.asarray(self.body.inertia_kgm2, dtype=float)

    @cached_property
    def drag(self) -> np.ndarray:
        """(3,) 1/m, W."""
        return np.asarray(self.aero.drag_coefficient_per_m, dtype=float)

    @property
    def hover_throttle(self) -> float:
        """Throttle at which the true vehicle hovers (eq. 21 inverted, truth)."""
        return self.rotors.throttle_for_force(self.body.mass_kg * GRAVITY_MPS2 / 4.0)

    @property
    def hover_thrust_per_throttle_N(self) -> float:
        """Secant gain of one rotor's true map at hover: F_hover / throttle_hover, N."""
        return self.body.mass_kg * GRAVITY_MPS2 / 4.0 / self.hover_throttle


class Mismatch(StrictModel):
    """How the nominal model differs from the truth (paper defaults, Sec. VIII-A).

    thrust_gain_ratio: true force per throttle / nominal (0.8: the truth makes 20 %
    less thrust than the software believes).  drag_known: if false the nominal drag is
    zero.  inertia_ratio: nominal inertia / true (1.1: off by 10 %).
    """

    thrust_gain_ratio: PositiveFloat = 0.8
    drag_known: bool = False
    inertia_ratio: PositiveFloat = 1.1


class NominalVehicle(StrictModel):
    """What the flight software believes. It never sees :class:`VehicleParams`.

    The nominal throttle map is linear, ``F = thrust_per_throttle_N * throttle`` per
    rotor (the software's b of eq. 21); CASC learns the true gain online. A vehicle that
    takes rotor thrusts or a wrench has no throttle map: ``thrust_per_throttle_N`` may
    then be left out (a throttle-mode controller refuses that, see :meth:`command_map`).
    ``max_rotor_thrust_N``: the largest force one rotor makes, N (nominal); limits the
    rotor-thrust and wrench commands; default the force at full throttle, if known.
    """

    mass_kg: PositiveFloat
    inertia_kgm2: tuple[Vec3, Vec3, Vec3]
    arm_length_m: PositiveFloat
    yaw_torque_coefficient_m: PositiveFloat
    thrust_per_throttle_N: PositiveFloat | None = None
    drag_coefficient_per_m: tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat]
    radius_m: PositiveFloat
    max_rotor_thrust_N: PositiveFloat | None = None
    imu: ImuParams | None = Field(default=None, description="datasheet noise of the IMU")
    pose_sensor: PoseSensorParams | None = Field(
        default=None, description="specified noise and latency of the pose source"
    )

    @cached_property
    def inertia(self) -> np.ndarray:
        """(3, 3) kg m^2, B."""
        return np.asarray(self.inertia_kgm2, dtype=float)

    @property
    def hover_throttle(self) -> float:
        """Throttle at which the nominal model hovers (NaN without a throttle map)."""
        if self.thrust_per_throttle_N is None:
            return float("nan")
        return self.mass_kg * GRAVITY_MPS2 / 4.0 / self.thrust_per_throttle_N

    @property
    def rotor_thrust_limit_N(self) -> float:
        """Largest nominal force of one rotor, N.

        ``max_rotor_thrust_N``, else the force at full throttle, else infinite (unknown).
        """
        if self.max_rotor_thrust_N is not None:
            return self.max_rotor_thrust_N
        if self.thrust_per_throttle_N is not None:
            return self.thrust_per_throttle_N
        return math.inf

    def command_map(self, output: str = "throttles") -> tuple[float, float]:
        """(k, c_max): the nominal map of one rotor's command for an actuator mode.

        A command c (per rotor, in [0, c_max]) asks for the force ``k * c`` N under the
        nominal model. ``"throttles"``: c is the throttle, k = ``thrust_per_throttle_N``,
        c_max = 1 (refused with a :class:`ConfigError` if the throttle map is missing).
        ``"rotor_thrusts"`` and ``"wrench"``: c is a virtual throttle with the nominal
        hover at c = 0.5 (k = m g / 2, not in paper; it keeps the meaning of CASC's
        adaptation rates, tuned for a hover throttle near 0.4), and
        c_max = ``rotor_thrust_limit_N / k`` (infinite if unknown).
        """
        if output == "throttles":
            if self.thrust_per_throttle_N is None:
                raise ConfigError(
                    "nominal.thrust_per_throttle_N: output 'throttles' needs the nominal "
                    "throttle map (N per unit throttle per rotor); give it, or choose "
                    "output 'rotor_thrusts' or 'wrench'"
                )
            return self.thrust_per_throttle_N, 1.0
        if output in ("rotor_thrusts", "wrench"):
            k = self.mass_kg * GRAVITY_MPS2 / 2.0
            return k, self.rotor_thrust_limit_N / k
        raise ConfigError(
            f"output: unknown actuator mode {output!r} (allowed: throttles, rotor_thrusts, wrench)"
        )

    @model_validator(mode="after")
    def _can_hover(self) -> NominalVehicle:
        if self.thrust_per_throttle_N is not None and self.hover_throttle >= 1.0:
            raise ValueError(
                f"thrust_per_throttle_N: hover needs throttle {self.hover_throttle:.2f} >= 1"
            )
        hover_per_rotor = self.mass_kg * GRAVITY_MPS2 / 4.0
        if self.max_rotor_thrust_N is not None and self.max_rotor_thrust_N <= hover_per_rotor:
            raise ValueError(
                f"max_rotor_thrust_N: {self.max_rotor_thrust_N:.3g} N per rotor cannot "
                f"hover (needs more than {hover_per_rotor:.3g} N)"
            )
        return self

    @classmethod
    def from_truth(cls, truth: VehicleParams, mismatch: Mismatch) -> NominalVehicle:
        """Derive the nominal model from the truth and a mismatch (see :class:`Mismatch`)."""
        drag = truth.aero.drag_coefficient_per_m if mismatch.drag_known else (0.0, 0.0, 0.0)
        J = (truth.inertia * mismatch.inertia_ratio).tolist()
        return cls(
            mass_kg=truth.body.mass_kg,
            inertia_kgm2=tuple(tuple(row) for row in J),
            arm_length_m=truth.rotors.arm_length_m,
            yaw_torque_coefficient_m=truth.rotors.yaw_torque_coefficient_m,
            thrust_per_throttle_N=truth.hover_thrust_per_throttle_N / mismatch.thrust_gain_ratio,
            drag_coefficient_per_m=drag,
            radius_m=truth.body.radius_m,
            # sensor specs are datasheet values, known to the software as they are
            imu=truth.imu,
            pose_sensor=truth.pose_sensor,
        )


def motor_positions_m(arm_length_m: float) -> np.ndarray:
    """(4, 2) rotor positions (x, y) in B, m, X configuration, order of MOTOR_SPIN."""
    return MOTOR_XY_SIGNS * (arm_length_m / math.sqrt(2.0))


SHIPPED_DIR = Path(__file__).resolve().parent / "data"


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Read a TOML file, turning parse errors into a one-line ConfigError."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{what}: no such file {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{what}: {path.name} is not valid TOML ({err})") from None


def resolve_shipped(name_or_path: str, kind: str) -> Path:
    """A shipped file name (``paper_quad``) or a path to a TOML file."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        return path
    shipped = SHIPPED_DIR / kind / f"{name_or_path}.toml"
    if not shipped.exists():
        names = sorted(p.stem for p in (SHIPPED_DIR / kind).glob("*.toml"))
        raise ConfigError(f"{kind}: unknown name {name_or_path!r} (shipped: {', '.join(names)})")
    return shipped


def load_vehicle(name_or_path: str) -> VehicleParams:
    """Load and validate a vehicle file (shipped name or TOML path)."""
    path = resolve_shipped(name_or_path, "vehicles")
    return validated(VehicleParams, read_toml(path, "vehicle"), "vehicle")
