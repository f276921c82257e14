"""Vehicle parameters: the true vehicle (plant) and the nominal one (flight software).

A vehicle file (TOML, ``vehicles/*.toml``) describes the physical, *true* vehicle; every
value carries its unit in its key and its source in a comment. The flight software never
sees it: it gets a :class:`NominalVehicle`, derived from the truth through a
:class:`Mismatch` (default: thrust gain 20 % low, drag unknown, inertia off by 10 %, the
project's assumptions; named presets in :data:`MISMATCH_PRESETS`) or given explicitly.
"""

from __future__ import annotations

import functools
import math
import tomllib
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from tubefly.config import StrictModel, one_line, validated
from tubefly.errors import ConfigError
from tubefly.types import GRAVITY_MPS2

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]


MAX_FILE_BYTES = 16 * 1024 * 1024
"""Largest input file read (a world file of 100 000 poles is about 6 MB)."""


def check_inertia(value: tuple[Vec3, Vec3, Vec3]) -> tuple[Vec3, Vec3, Vec3]:
    """Refuse an inertia tensor no rigid body has (ValueError with the reason).

    It must be symmetric and positive definite, and its principal moments must satisfy
    the triangle inequality (each at most the sum of the other two: true of every mass
    distribution, since J_xx = integral of y^2 + z^2, etc.); each at most 1e4 kg m^2.
    """
    J = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(J)):
        raise ValueError("must be finite")
    scale = max(float(np.abs(J).max()), 1e-300)
    if not np.allclose(J, J.T, rtol=1e-9, atol=1e-12 * scale):
        raise ValueError("must be symmetric")
    moments = np.linalg.eigvalsh(J)
    if moments.min() <= 0:
        raise ValueError("must be positive definite (principal moments > 0)")
    if moments.max() > 1e4:
        raise ValueError("principal moments above 1e4 kg m^2 are not a quadrotor's")
    a, b, c = sorted(moments)
    if c > (a + b) * (1.0 + 1e-9):
        raise ValueError(
            f"principal moments {a:.3g}, {b:.3g}, {c:.3g} kg m^2 violate the triangle "
            "inequality (the largest exceeds the sum of the others): no rigid body has them"
        )
    return value


# Motor layout of the X configuration, in the order front-right, front-left, rear-left,
# rear-right: (sign of x, sign of y) of each rotor's position, and its spin (+1 = CCW
# seen from above, whose reaction torque on the body is -kappa * F about body z).
MOTOR_XY_SIGNS = np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])
MOTOR_SPIN = np.array([1.0, -1.0, 1.0, -1.0])


class BodyParams(StrictModel):
    """Rigid body. ``inertia_kgm2`` is the full 3x3 tensor in B (symmetric, pos. def.)."""

    mass_kg: Annotated[float, Field(gt=1e-3, le=1000.0, allow_inf_nan=False)]
    inertia_kgm2: tuple[Vec3, Vec3, Vec3]
    radius_m: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = Field(
        description="collision sphere radius"
    )

    @field_validator("inertia_kgm2")
    @classmethod
    def _inertia_is_physical(cls, value: tuple[Vec3, Vec3, Vec3]) -> tuple[Vec3, Vec3, Vec3]:
        return check_inertia(value)


class RotorParams(StrictModel):
    """Rotors and ESCs (eq. 21): throttle -> rotor speed (first-order lag) -> force.

    The ESC's steady rotor speed is affine in throttle,
    ``w_ss = w_max * (idle + (1 - idle) * throttle)``, and force and reaction torque
    grow with speed squared, so the true throttle-to-force map is nonlinear.
    """

    arm_length_m: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)]
    thrust_coefficient_N_per_radps2: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)]
    yaw_torque_coefficient_m: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = Field(
        description="reaction torque / thrust"
    )
    rotor_speed_max_radps: Annotated[float, Field(gt=0.0, le=1e5, allow_inf_nan=False)]
    idle_fraction: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)]
    esc_time_constant_s: Annotated[float, Field(ge=1e-4, le=10.0, allow_inf_nan=False)]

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


Drag = Annotated[float, Field(ge=0, le=10.0, allow_inf_nan=False)]
"""A quadratic drag coefficient, 1/m (at most 10: 250 m/s^2 of drag at 5 m/s)."""


class AeroParams(StrictModel):
    """Quadratic drag of eq. (17): accel = -c * |v| * v per world axis, c in 1/m."""

    drag_coefficient_per_m: tuple[Drag, Drag, Drag]


class ImuParams(StrictModel):
    """IMU noise: white noise densities, bias random walks and initial bias spreads.

    Upper limits (sane, far above any MEMS datasheet): noise densities 1 m/s^2/sqrt(Hz)
    and 0.1 rad/s/sqrt(Hz), bias walks 1 m/s^3/sqrt(Hz) and 0.1 rad/s^2/sqrt(Hz), initial
    bias spreads 5 m/s^2 and 1 rad/s.
    """

    accel_noise_density_mps2_per_rthz: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
    gyro_noise_density_radps_per_rthz: Annotated[float, Field(ge=0.0, le=0.1, allow_inf_nan=False)]
    accel_bias_random_walk_mps3_per_rthz: Annotated[
        float, Field(ge=0.0, le=1.0, allow_inf_nan=False)
    ]
    gyro_bias_random_walk_radps2_per_rthz: Annotated[
        float, Field(ge=0.0, le=0.1, allow_inf_nan=False)
    ]
    accel_bias_initial_std_mps2: Annotated[float, Field(ge=0.0, le=5.0, allow_inf_nan=False)]
    gyro_bias_initial_std_radps: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]


class PoseSensorParams(StrictModel):
    """Pose sensor standing in for visual-inertial SLAM: noise and latency."""

    position_noise_std_m: Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False)]
    attitude_noise_std_deg: Annotated[float, Field(ge=0.0, le=30.0, allow_inf_nan=False)]
    latency_s: Annotated[float, Field(ge=0.0, le=0.5, allow_inf_nan=False)]


class VehicleParams(StrictModel):
    """The true vehicle, as a vehicle file describes it."""

    name: Annotated[str, Field(min_length=1, max_length=200)]
    body: BodyParams
    rotors: RotorParams
    aero: AeroParams
    imu: ImuParams
    pose_sensor: PoseSensorParams

    @model_validator(mode="after")
    def _can_hover(self) -> VehicleParams:
        max_total = 4.0 * float(self.rotors.force_at_throttle(1.0))
        idle_total = 4.0 * float(self.rotors.force_at_throttle(0.0))
        weight = self.body.mass_kg * GRAVITY_MPS2
        if max_total <= weight:
            raise ValueError(
                f"rotors: full throttle gives {max_total:.2f} N, below the weight "
                f"{weight:.2f} N: the vehicle cannot hover"
            )
        if idle_total >= weight:
            raise ValueError(
                f"rotors: idle throttle already gives {idle_total:.3g} N, above the weight "
                f"{weight:.3g} N: the vehicle would take off at idle and could not descend"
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
    """How the nominal model differs from the truth: one entry per nominal parameter.

    Ratios are true / nominal unless said otherwise (``inertia_ratio`` keeps its
    historical nominal / true). The defaults are the project's assumptions, not the
    paper's numbers (Sec. VIII-A only says that the thrust gain and the drag are unknown):

    thrust_gain_ratio: true force per throttle / nominal (0.8: the truth makes 20 % less
    thrust than the software believes; assumed).  drag_known: if false the nominal drag
    is zero (the paper: unknown).  inertia_ratio: nominal inertia / true (1.1: off by
    10 %; assumed).  mass_ratio: true mass / nominal (1: weighed).  arm_length_ratio,
    yaw_coefficient_ratio: true / nominal arm length and rotor reaction-torque coefficient
    (1: measured).  esc_time_constant_ratio: true ESC + motor time constant / the one the
    software assumes (1: bench-tested).  pose_latency_error_s: true pose latency minus the
    one the observer assumes, s (0: calibrated; the nominal latency is clamped at 0).
    imu_noise_ratio, pose_noise_ratio: true noise (IMU densities, bias walks and initial
    spreads; pose position and attitude noise) / the datasheet values the observer is
    given (1: the datasheet is right).  Named presets: :data:`MISMATCH_PRESETS`.
    """

    thrust_gain_ratio: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] = 0.8
    drag_known: bool = False
    inertia_ratio: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] = 1.1
    mass_ratio: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] = 1.0
    arm_length_ratio: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] = 1.0
    yaw_coefficient_ratio: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] = 1.0
    esc_time_constant_ratio: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] = 1.0
    pose_latency_error_s: Annotated[float, Field(ge=-0.5, le=0.5, allow_inf_nan=False)] = 0.0
    imu_noise_ratio: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] = 1.0
    pose_noise_ratio: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] = 1.0


MISMATCH_PRESETS: dict[str, Mismatch] = {
    "paper": Mismatch(),
    "harsh": Mismatch(
        thrust_gain_ratio=0.7,
        mass_ratio=1.15,
        inertia_ratio=0.8,
        arm_length_ratio=1.05,
        yaw_coefficient_ratio=1.25,
        esc_time_constant_ratio=2.0,
        pose_latency_error_s=0.015,
        imu_noise_ratio=2.0,
        pose_noise_ratio=2.0,
    ),
    "exact": Mismatch(thrust_gain_ratio=1.0, drag_known=True, inertia_ratio=1.0),
}
"""Named mismatches (``[scenario] mismatch = "harsh"``, ``tubefly fly ... --mismatch harsh``).

``paper``: the default (:class:`Mismatch`'s defaults). ``harsh``: every nominal parameter
off: the truth 15 % heavier and with 30 % less thrust per throttle than believed (so its
thrust gain b is 0.7 / 1.15 = 0.61 of nominal at the nominal hover point), nominal
inertia 20 % low, arm 5 % and yaw coefficient 25 % longer / larger than believed, the ESC
twice as slow, the pose 15 ms later and both sensors twice as noisy as the observer
assumes, drag unknown. ``exact``: the software knows the truth (ablations).
"""


def mismatch_preset(name: str) -> Mismatch:
    """The named :data:`MISMATCH_PRESETS` entry, or a one-line :class:`ConfigError`."""
    try:
        return MISMATCH_PRESETS[name]
    except KeyError:
        names = ", ".join(MISMATCH_PRESETS)
        raise ConfigError(
            f"scenario.mismatch: unknown preset {name!r} (shipped: {names})"
        ) from None


class NominalVehicle(StrictModel):
    """What the flight software believes. It never sees :class:`VehicleParams`.

    The nominal throttle map is linear, ``F = thrust_per_throttle_N * throttle`` per
    rotor (the software's b of eq. 21); CASC learns the true gain online. A vehicle that
    takes rotor thrusts or a wrench has no throttle map: ``thrust_per_throttle_N`` may
    then be left out (a throttle-mode controller refuses that, see :meth:`command_map`).
    ``max_rotor_thrust_N``: the largest force one rotor makes, N (nominal); limits the
    rotor-thrust and wrench commands; default the force at full throttle, if known.
    """

    mass_kg: Annotated[float, Field(gt=1e-3, le=1000.0, allow_inf_nan=False)]
    inertia_kgm2: tuple[Vec3, Vec3, Vec3]
    arm_length_m: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)]
    yaw_torque_coefficient_m: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)]
    thrust_per_throttle_N: Annotated[float, Field(gt=0.0, le=1e5, allow_inf_nan=False)] | None = (
        None
    )
    drag_coefficient_per_m: tuple[Drag, Drag, Drag]
    radius_m: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)]
    max_rotor_thrust_N: Annotated[float, Field(gt=0.0, le=1e5, allow_inf_nan=False)] | None = None
    esc_time_constant_s: Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False)] | None = (
        Field(default=None, description="the ESC + motor lag the software assumes, s")
    )
    imu: ImuParams | None = Field(default=None, description="datasheet noise of the IMU")
    pose_sensor: PoseSensorParams | None = Field(
        default=None, description="specified noise and latency of the pose source"
    )

    @field_validator("inertia_kgm2")
    @classmethod
    def _inertia_is_physical(cls, value: tuple[Vec3, Vec3, Vec3]) -> tuple[Vec3, Vec3, Vec3]:
        return check_inertia(value)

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
        """Derive the nominal model from the truth and a mismatch (see :class:`Mismatch`).

        Raises:
            ConfigError: the derived model is refused (e.g. a thrust-gain ratio with
                which the nominal model could not hover), in one line naming the field.
        """
        m = mismatch
        drag = truth.aero.drag_coefficient_per_m if m.drag_known else (0.0, 0.0, 0.0)
        J = (truth.inertia * m.inertia_ratio).tolist()
        imu = truth.imu
        if m.imu_noise_ratio != 1.0:  # the datasheet the observer is given
            imu = imu.model_copy(
                update={k: v / m.imu_noise_ratio for k, v in imu.model_dump().items()}
            )
        pose = truth.pose_sensor
        if m.pose_noise_ratio != 1.0 or m.pose_latency_error_s != 0.0:
            pose = pose.model_copy(
                update={
                    "position_noise_std_m": pose.position_noise_std_m / m.pose_noise_ratio,
                    "attitude_noise_std_deg": pose.attitude_noise_std_deg / m.pose_noise_ratio,
                    "latency_s": max(0.0, pose.latency_s - m.pose_latency_error_s),
                }
            )
        try:
            return cls(
                mass_kg=truth.body.mass_kg / m.mass_ratio,
                inertia_kgm2=tuple(tuple(row) for row in J),
                arm_length_m=truth.rotors.arm_length_m / m.arm_length_ratio,
                yaw_torque_coefficient_m=truth.rotors.yaw_torque_coefficient_m
                / m.yaw_coefficient_ratio,
                thrust_per_throttle_N=truth.hover_thrust_per_throttle_N / m.thrust_gain_ratio,
                drag_coefficient_per_m=drag,
                radius_m=truth.body.radius_m,
                esc_time_constant_s=truth.rotors.esc_time_constant_s / m.esc_time_constant_ratio,
                # sensor specs: datasheet values, as they are unless the mismatch says not
                imu=imu,
                pose_sensor=pose,
            )
        except ValidationError as err:
            line = one_line(err, "nominal")
            raise ConfigError(
                f"scenario.mismatch: the nominal vehicle derived from the truth is refused: {line}"
            ) from None


def motor_positions_m(arm_length_m: float) -> np.ndarray:
    """(4, 2) rotor positions (x, y) in B, m, X configuration, order of MOTOR_SPIN."""
    return MOTOR_XY_SIGNS * (arm_length_m / math.sqrt(2.0))


SHIPPED_DIR = Path(__file__).resolve().parent / "data"


def read_text(path: Path, what: str, *, max_bytes: int = MAX_FILE_BYTES) -> str:
    """The text of a regular UTF-8 file of at most ``max_bytes``, or a one-line ConfigError.

    Refused: a missing file, a folder, a device or pipe (``/dev/zero`` never ends), a
    file too large, one that cannot be read, and bytes that are not UTF-8 text.
    """
    shown = str(path) if len(str(path)) <= 200 else str(path)[:197] + "..."
    try:
        if not path.exists():
            raise ConfigError(f"{what}: no such file {shown}")
        if path.is_dir():
            raise ConfigError(f"{what}: {shown} is a folder, not a file")
        if not path.is_file():
            raise ConfigError(f"{what}: {shown} is not a regular file")
        size = path.stat().st_size
        if size > max_bytes:
            raise ConfigError(f"{what}: {shown} is {size} bytes (at most {max_bytes})")
        raw = path.read_bytes()
    except ConfigError:
        raise
    except OSError as err:
        raise ConfigError(f"{what}: cannot read {shown} ({err.strerror or err})") from None
    except ValueError as err:  # e.g. an embedded NUL in the path
        raise ConfigError(f"{what}: bad path {shown!r} ({err})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"{what}: {path.name} is not UTF-8 text (byte {err.start}: {err.reason})"
        ) from None


def parse_toml(text: str, name: str, what: str) -> dict[str, Any]:
    """Parse TOML text, turning every parse failure into a one-line ConfigError."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{what}: {name} is not valid TOML ({err})") from None
    except RecursionError:
        raise ConfigError(f"{what}: {name} is nested too deeply") from None


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Read a TOML file, turning every failure into a one-line ConfigError."""
    return parse_toml(read_text(path, what), path.name, what)


def is_path(name_or_path: str) -> bool:
    """Whether a scenario, vehicle or world reference is a path rather than a shipped name."""
    return name_or_path.endswith((".toml", ".json")) or "/" in name_or_path


def resolve_shipped(name_or_path: str, kind: str, root: Path | None = None) -> Path:
    """A shipped file name (``paper_quad``) or a path to a TOML file.

    A relative path is taken relative to ``root`` (default: the working folder).
    """
    if not name_or_path or len(name_or_path) > 4096 or "\x00" in name_or_path:
        shown = name_or_path[:60] + ("..." if len(name_or_path) > 60 else "")
        raise ConfigError(f"{kind}: not a name or path ({shown!r})")
    path = Path(name_or_path)
    if root is not None and not path.is_absolute():
        path = root / path
    try:
        exists = path.exists()
    except (OSError, ValueError):
        exists = False
    if is_path(name_or_path) or exists:
        return path
    shipped = SHIPPED_DIR / kind / f"{name_or_path}.toml"
    if not shipped.exists():
        names = sorted(p.stem for p in (SHIPPED_DIR / kind).glob("*.toml"))
        raise ConfigError(f"{kind}: unknown name {name_or_path!r} (shipped: {', '.join(names)})")
    return shipped


@functools.lru_cache(maxsize=32)
def vehicle_from_text(text: str, name: str = "vehicle.toml") -> VehicleParams:
    """Validate a vehicle file's text (the contents a sweep ships to its workers).

    Cached by text: a sweep builds thousands of flights of one vehicle (the result is
    immutable).
    """
    return validated(VehicleParams, parse_toml(text, name, "vehicle"), "vehicle", strict=True)


def load_vehicle(name_or_path: str, root: Path | None = None) -> VehicleParams:
    """Load and validate a vehicle file (shipped name or TOML path)."""
    path = resolve_shipped(name_or_path, "vehicles", root)
    return vehicle_from_text(read_text(path, "vehicle"), path.name)
