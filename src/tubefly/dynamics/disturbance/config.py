"""The disturbance table (:class:`DisturbanceConfig`), its kinds, and shared helpers."""

from __future__ import annotations

import itertools
import math
from enum import StrEnum
from typing import Annotated, Any

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from tubefly.config import StrictModel

# Tolerance (in grid steps) when turning a time into a grid index, so that a time computed
# as ``k * dt`` in a different way (e.g. accumulated) still maps to index ``k``.
_INDEX_EPS = 1e-9

Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]

MAX_ACCEL_MPS2 = 100.0
"""Largest disturbance parameter, m/s^2 (10 g: far beyond any wind a quadrotor meets)."""
Accel = Annotated[float, Field(ge=-MAX_ACCEL_MPS2, le=MAX_ACCEL_MPS2, allow_inf_nan=False)]
AccelMagnitude = Annotated[float, Field(ge=0.0, le=MAX_ACCEL_MPS2, allow_inf_nan=False)]
AccelVec3 = tuple[Accel, Accel, Accel]
Time = Annotated[float, Field(ge=0.0, le=3600.0, allow_inf_nan=False)]


def _read_only(array: np.ndarray) -> np.ndarray:
    """``array`` marked read-only, so that views handed out by ``sample`` are safe."""
    array.setflags(write=False)
    return array


_ZERO3 = _read_only(np.zeros(3))


# --------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------


class DisturbanceKind(StrEnum):
    """Which disturbance profile to apply.

    - ``none``: ``d = 0``.
    - ``constant``: ``d = vector_mps2`` (after ``start_s``).
    - ``sine``: ``d = amplitude_mps2 * sin(2 pi (t - start_s) / period_s + phase_rad) * axis``
      (paper Fig. 6a).
    - ``steps``: a piecewise-constant level along ``axis`` (paper Fig. 6b), levels
      ``levels_mps2`` starting at ``times_s``, repeating every ``steps_period_s``.
    - ``gusts``: Dryden turbulence in acceleration units: ``mean_mps2`` plus coloured noise
      of per-axis standard deviation ``sigma_mps2`` and correlation time
      ``length_scale_m / airspeed_mps`` (not in paper).
    """

    NONE = "none"
    """No disturbance: d = 0."""
    CONSTANT = "constant"
    """A constant world-frame acceleration ``vector_mps2``."""
    SINE = "sine"
    """A sinusoid along ``axis`` (paper Fig. 6a)."""
    STEPS = "steps"
    """A staircase of levels along ``axis`` (paper Fig. 6b)."""
    GUSTS = "gusts"
    """Dryden turbulence, exactly discretised (not in paper)."""


# Which parameters each kind reads; ``start_s`` applies to every kind but ``none``. Setting
# a parameter that the chosen kind does not read is refused, naming the field.
_FIELDS_OF_KIND: dict[DisturbanceKind, frozenset[str]] = {
    DisturbanceKind.NONE: frozenset(),
    DisturbanceKind.CONSTANT: frozenset({"start_s", "vector_mps2"}),
    DisturbanceKind.SINE: frozenset({"start_s", "amplitude_mps2", "period_s", "phase_rad", "axis"}),
    DisturbanceKind.STEPS: frozenset(
        {"start_s", "axis", "times_s", "levels_mps2", "steps_period_s"}
    ),
    DisturbanceKind.GUSTS: frozenset(
        {"start_s", "mean_mps2", "sigma_mps2", "length_scale_m", "airspeed_mps"}
    ),
}


def _field_error(field: str, message: str, value: Any) -> ValidationError:
    """A pydantic ``ValidationError`` located at ``field`` (for cross-field checks)."""
    return ValidationError.from_exception_data(
        "DisturbanceConfig",
        [
            InitErrorDetails(
                type=PydanticCustomError("value_error", message),
                loc=(field,),
                input=value,
            )
        ],
    )


class DisturbanceConfig(StrictModel):
    """Disturbance table of a scenario: the world-frame acceleration d(t) of eq. (17).

    Every acceleration is at most :data:`MAX_ACCEL_MPS2` per component, times at most an
    hour, and every value finite.

    The defaults reproduce the paper's crosswind (world y): ``kind="sine"`` gives Fig. 6a,
    ``kind="steps"`` the staircase described below for Fig. 6b. Only the parameters of the
    chosen ``kind`` may be set (see :class:`DisturbanceKind`); for every kind but ``none``
    the disturbance is zero before ``start_s`` and the profile's clock starts at
    ``start_s``.

    Step profile (paper Fig. 6b gives only "a series of steps with a maximum magnitude of
    2.5 m/s^2"; times and levels are assumed here): a staircase up and down along world y,
    2.5 s per level, repeating every 20 s::

        t - start_s [s]  0.0   2.5   5.0   7.5  10.0  12.5  15.0  17.5  (20.0: repeat)
        d_y [m/s^2]      0.0  1.25  2.5   1.25  0.0  -1.25 -2.5  -1.25

    Gusts: Dryden turbulence (MIL-F-8785C shaping filters), in acceleration units, with
    world x taken as the longitudinal axis and world y, z as lateral and vertical. With
    correlation time ``tau = L / V`` (``length_scale_m / airspeed_mps``) the unit-sigma
    filters are ``H_u(s) = sqrt(2 tau / pi) / (1 + tau s)`` (x) and
    ``H_v(s) = H_w(s) = sqrt(tau / pi) (1 + sqrt(3) tau s) / (1 + tau s)^2`` (y, z), each
    scaled by its ``sigma_mps2`` entry. Only ``tau`` matters; L and V are kept because
    they are the quantities one knows. See :class:`DrydenGusts` for the exact
    discretisation that makes the standard deviation of the samples equal ``sigma_mps2``
    for every time step.
    """

    kind: DisturbanceKind = DisturbanceKind.NONE
    """Which profile; see :class:`DisturbanceKind`."""
    start_s: Time = 0.0
    """Time before which d = 0 and at which the profile's clock starts, s (assumed)."""

    vector_mps2: AccelVec3 = (0.0, 0.0, 0.0)
    """``constant``: the acceleration, world frame, m/s^2."""

    amplitude_mps2: AccelMagnitude = 2.5
    """``sine``: amplitude, m/s^2 (paper Fig. 6a: 2.5)."""
    period_s: Annotated[float, Field(ge=0.01, le=3600.0, allow_inf_nan=False)] = 5.0
    """``sine``: period, s (paper Fig. 6a: 5)."""
    phase_rad: Annotated[float, Field(ge=-100.0, le=100.0, allow_inf_nan=False)] = 0.0
    """``sine``: phase at ``start_s``, rad (assumed 0)."""
    axis: Vec3 = (0.0, 1.0, 0.0)
    """``sine``, ``steps``: direction in the world frame, normalised on load (paper: y)."""

    times_s: Annotated[tuple[Time, ...], Field(max_length=10_000)] = (
        0.0,
        2.5,
        5.0,
        7.5,
        10.0,
        12.5,
        15.0,
        17.5,
    )
    """``steps``: start time of each level after ``start_s``, s, strictly increasing (assumed)."""
    levels_mps2: Annotated[tuple[Accel, ...], Field(max_length=10_000)] = (
        0.0,
        1.25,
        2.5,
        1.25,
        0.0,
        -1.25,
        -2.5,
        -1.25,
    )
    """``steps``: level along ``axis`` from each of ``times_s``, m/s^2 (assumed; max 2.5)."""
    steps_period_s: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] | None = 20.0
    """``steps``: repetition period, s, greater than the last time; ``None``: hold the last
    level for ever (assumed 20). Before ``times_s[0]`` of each period, d = 0."""

    mean_mps2: AccelVec3 = (0.0, 0.0, 0.0)
    """``gusts``: mean acceleration, world frame, m/s^2 (assumed 0)."""
    sigma_mps2: tuple[AccelMagnitude, AccelMagnitude, AccelMagnitude] = (1.0, 1.0, 0.0)
    """``gusts``: stationary standard deviation per world axis, m/s^2 (assumed)."""
    length_scale_m: Annotated[float, Field(ge=0.01, le=1e5, allow_inf_nan=False)] = 10.0
    """``gusts``: Dryden turbulence length scale L, m (assumed)."""
    airspeed_mps: Annotated[float, Field(ge=0.01, le=1000.0, allow_inf_nan=False)] = 5.0
    """``gusts``: airspeed V through the turbulence, m/s (assumed: the paper's 5 m/s)."""

    @field_validator("axis")
    @classmethod
    def _normalise_axis(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        norm = math.sqrt(sum(v * v for v in value))
        if norm <= 1e-12:
            raise ValueError("must be a non-zero direction")
        return (value[0] / norm, value[1] / norm, value[2] / norm)

    @field_validator("times_s")
    @classmethod
    def _check_times(cls, value: tuple[float, ...]) -> tuple[float, ...]:
        if not value:
            raise ValueError("must hold at least one time")
        if any(b <= a for a, b in itertools.pairwise(value)):
            raise ValueError("must be strictly increasing")
        return value

    @model_validator(mode="after")
    def _check_combination(self) -> DisturbanceConfig:
        allowed = _FIELDS_OF_KIND[self.kind]
        misplaced = sorted(self.model_fields_set - {"kind"} - allowed)
        if misplaced:
            name = misplaced[0]
            raise _field_error(
                name, f"does not apply to kind {self.kind.value!r}", getattr(self, name)
            )
        if len(self.levels_mps2) != len(self.times_s):
            raise _field_error(
                "levels_mps2",
                f"must have one level per entry of times_s ({len(self.times_s)}),"
                f" has {len(self.levels_mps2)}",
                self.levels_mps2,
            )
        if self.steps_period_s is not None and self.steps_period_s <= self.times_s[-1]:
            raise _field_error(
                "steps_period_s",
                f"must be greater than the last of times_s ({self.times_s[-1]})",
                self.steps_period_s,
            )
        return self

    @property
    def correlation_time_s(self) -> float:
        """Dryden correlation time ``tau = L / V``, s."""
        return self.length_scale_m / self.airspeed_mps
