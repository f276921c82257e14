"""Build a flight controller by name, from nominal parameters only, with validated gains.

:func:`make_flight_controller` is the library's entry point: every gain and assumption of
the stack is settable through ``gains`` (a typed object or a mapping), checked at
construction, and the first problem is reported as one line naming the field
(:class:`~tubefly.errors.ConfigError`), e.g. ``gains.esc_time_constant_s: must be >= 0
(got -0.01)``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from enum import StrEnum
from typing import Any

import numpy as np

from tubefly.config import validated
from tubefly.control.casc import CascGains, CascPositionLoop
from tubefly.control.pid import PidGains, bandwidth_matched_gains
from tubefly.control.se3 import Se3Gains, Se3PositionLoop
from tubefly.control.stack import (
    AttitudeGains,
    FlightController,
    FlightGains,
    PidPositionLoop,
    PositionLoop,
)
from tubefly.errors import ConfigError
from tubefly.params import NominalVehicle
from tubefly.types import ActuatorMode

MAX_POLE_TIMES_PERIOD = 0.5
"""Largest accepted (fastest closed-loop pole, rad/s) x (control period, s): a sampled
loop stays close to its continuous design well below 1 (not in paper)."""


class ControllerKind(StrEnum):
    """Position loop on the shared attitude loop and mixer."""

    CASC = "casc"
    """The paper's composite adaptive sliding controller."""
    PID = "pid"
    """The paper's PID baseline (gains: ``tubefly.control.pid``, with the measurement)."""
    PID_MATCHED = "pid-matched"
    """PID with CASC's closed-loop bandwidth (poles at -lambda and -K/Phi)."""
    SE3 = "se3"
    """Geometric tracking control on SE(3) (Lee, Leok, McClamroch 2010), own attitude law."""


GAINS_CLASS: dict[ControllerKind, type] = {
    ControllerKind.CASC: CascGains,
    ControllerKind.PID: PidGains,
    ControllerKind.PID_MATCHED: PidGains,
    ControllerKind.SE3: Se3Gains,
}
"""The position-gains class of each kind."""

StackKeys = ("attitude", "acceleration_filter_s", "min_thrust_ratio")
"""Keys of a gains mapping that are not the position loop's."""


def _kind(kind: ControllerKind | str) -> ControllerKind:
    try:
        return ControllerKind(kind)
    except ValueError:
        allowed = ", ".join(k.value for k in ControllerKind)
        raise ConfigError(f"kind: unknown controller {kind!r} (allowed: {allowed})") from None


def default_position_gains(kind: ControllerKind | str) -> CascGains | PidGains | Se3Gains:
    """The default position gains of a kind (pid-matched: CASC's bandwidth)."""
    kind = _kind(kind)
    if kind is ControllerKind.PID_MATCHED:
        casc = CascGains()
        return bandwidth_matched_gains(casc.lam, casc.layer_pole_radps())
    return GAINS_CLASS[kind]()


def _numbers(name: str, value: Any, n: int | None) -> np.ndarray:
    """The value as float64: a scalar (n None) or shape (n,); one-line errors."""
    if isinstance(value, bool) or (
        isinstance(value, list | tuple | np.ndarray) and any(isinstance(v, bool) for v in value)
    ):
        raise ConfigError(f"{name}: must be a number, not a bool (got {value!r})")
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: must be numbers (got {value!r:.60})") from None
    if n is None:
        if arr.shape != ():
            raise ConfigError(f"{name}: must be one number (got {value!r:.60})")
    elif arr.shape != (n,):
        raise ConfigError(
            f"{name}: must be {'one number or ' if n == 3 else ''}{n} numbers "
            f"(got shape {arr.shape}: {value!r:.60})"
        )
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name}: must be finite (got {value!r:.60})")
    return arr


def validated_gains(gains: Any, prefix: str = "gains") -> Any:
    """A copy of a gains dataclass with every field coerced and checked.

    Per-axis fields (array defaults of shape (3,)) take one number or three; pairs take
    two numbers; scalars one. Bounds come from each field's metadata (``gt``/``ge``),
    then the class's own ``check(prefix)`` refuses inconsistent combinations.
    """
    defaults = type(gains)()
    updates: dict[str, Any] = {}
    for f in dataclasses.fields(gains):
        name = f"{prefix}.{f.name}"
        value, default = getattr(gains, f.name), getattr(defaults, f.name)
        if value is None and default is None:  # optional: taken from elsewhere
            updates[f.name] = None
            continue
        if isinstance(default, np.ndarray):
            arr = _numbers(name, value, None if np.ndim(value) == 0 else default.shape[0])
            arr = np.full(default.shape, float(arr)) if arr.ndim == 0 else arr
            out: Any = arr
        elif isinstance(default, tuple):
            arr = _numbers(name, value, len(default))
            out = tuple(float(v) for v in arr)
        else:
            arr = _numbers(name, value, None)
            out = float(arr)
        if "gt" in f.metadata and not np.all(arr > f.metadata["gt"]):
            raise ConfigError(f"{name}: must be > {f.metadata['gt']:g} (got {value!r:.60})")
        if "ge" in f.metadata and not np.all(arr >= f.metadata["ge"]):
            raise ConfigError(f"{name}: must be >= {f.metadata['ge']:g} (got {value!r:.60})")
        updates[f.name] = out
    result = dataclasses.replace(gains, **updates)
    result.check(prefix)
    return result


def _from_mapping(cls: type, base: Any, values: Mapping[str, Any], prefix: str) -> Any:
    """``base`` with the fields of ``values`` replaced; unknown keys refused by name."""
    names = [f.name for f in dataclasses.fields(cls)]
    for key in values:
        if key not in names:
            raise ConfigError(
                f"{prefix}.{key}: unknown key (allowed: {', '.join(names)})"
                if prefix
                else f"{key}: unknown key"
            )
    return dataclasses.replace(base, **dict(values))


def resolve_gains(kind: ControllerKind | str, gains: Any = None) -> FlightGains:
    """Every gain of a kind's stack, from None, a typed object or a mapping, validated.

    ``gains`` may be None (defaults), the kind's position gains (``CascGains``,
    ``PidGains``, ``Se3Gains``), a :class:`FlightGains`, or a mapping with the position
    gains' field names plus ``attitude`` (a mapping or :class:`AttitudeGains`) and
    ``acceleration_filter_s``. pid-matched starts from CASC's bandwidth. Unknown keys,
    wrong types and values out of range raise one-line :class:`ConfigError`.
    """
    kind = _kind(kind)
    cls = GAINS_CLASS[kind]
    position: Any = default_position_gains(kind)
    attitude: Any = None
    accel_filter: Any = FlightGains().acceleration_filter_s
    thrust_min: Any = FlightGains().min_thrust_ratio
    if gains is None:
        pass
    elif isinstance(gains, FlightGains):
        if gains.position is not None:
            if not isinstance(gains.position, cls):
                raise ConfigError(
                    f"gains.position: the {kind.value} controller takes {cls.__name__} "
                    f"(got {type(gains.position).__name__})"
                )
            position = gains.position
        attitude, accel_filter = gains.attitude, gains.acceleration_filter_s
        thrust_min = gains.min_thrust_ratio
    elif isinstance(gains, cls):
        position = gains
    elif isinstance(gains, Mapping):
        own = {k: v for k, v in gains.items() if k not in StackKeys}
        names = [f.name for f in dataclasses.fields(cls)]
        for key in own:
            if key not in names:
                allowed = ", ".join([*names, *StackKeys])
                raise ConfigError(
                    f"gains.{key}: unknown key for the {kind.value} controller (allowed: {allowed})"
                )
        position = dataclasses.replace(position, **own)
        attitude = gains.get("attitude")
        accel_filter = gains.get("acceleration_filter_s", accel_filter)
        thrust_min = gains.get("min_thrust_ratio", thrust_min)
    else:
        raise ConfigError(
            f"gains: expected None, {cls.__name__}, FlightGains or a mapping "
            f"(got {type(gains).__name__})"
        )
    if attitude is not None and kind is ControllerKind.SE3:
        raise ConfigError(
            "gains.attitude: the se3 controller flies its own attitude law "
            "(set k_R_per_J and k_W_per_J instead)"
        )
    if isinstance(attitude, Mapping):
        attitude = _from_mapping(AttitudeGains, AttitudeGains(), attitude, "gains.attitude")
    elif attitude is not None and not isinstance(attitude, AttitudeGains):
        raise ConfigError(
            f"gains.attitude: expected AttitudeGains or a mapping (got {type(attitude).__name__})"
        )
    accel_filter = float(_numbers("gains.acceleration_filter_s", accel_filter, None))
    if accel_filter < 0.0:
        raise ConfigError(f"gains.acceleration_filter_s: must be >= 0 (got {accel_filter:g})")
    thrust_min = float(_numbers("gains.min_thrust_ratio", thrust_min, None))
    if not 0.0 <= thrust_min < 1.0:
        raise ConfigError(f"gains.min_thrust_ratio: must be in [0, 1) (got {thrust_min:g})")
    return FlightGains(
        position=validated_gains(position, "gains"),
        attitude=validated_gains(attitude or AttitudeGains(), "gains.attitude"),
        acceleration_filter_s=accel_filter,
        min_thrust_ratio=thrust_min,
    )


def check_rate(kind: ControllerKind | str, gains: FlightGains, rate_hz: float) -> None:
    """Refuse a control rate too slow for the stack's fastest closed-loop pole.

    Each loop's fastest pole times the period must stay <= ``MAX_POLE_TIMES_PERIOD``
    (the attitude loop's only when it flies: not for SE(3), whose gains carry it).
    """
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float) or not rate_hz > 0:
        raise ConfigError(f"rate_hz: must be a number > 0, Hz (got {rate_hz!r})")
    if not math.isfinite(rate_hz):
        raise ConfigError(f"rate_hz: must be finite (got {rate_hz!r})")
    loops = [("gains", gains.position)]
    if _kind(kind) is not ControllerKind.SE3:
        loops.append(("gains.attitude", gains.attitude))
    for prefix, g in loops:
        name, pole = g.fastest_pole_radps()
        if pole / rate_hz > MAX_POLE_TIMES_PERIOD:
            need = pole / MAX_POLE_TIMES_PERIOD
            raise ConfigError(
                f"rate_hz: {rate_hz:g} Hz is too slow for {prefix} ({name} gives a "
                f"{pole:.3g} rad/s pole; pole/rate must be <= {MAX_POLE_TIMES_PERIOD:g}, "
                f"so rate_hz >= {need:.3g})"
            )


def make_position_loop(
    kind: ControllerKind | str,
    nominal: NominalVehicle,
    gains: CascGains | PidGains | Se3Gains | None = None,
    *,
    thrust_per_command_N: float | None = None,
) -> PositionLoop:
    """The position loop of that kind, with its default gains unless given.

    ``thrust_per_command_N``: the nominal force per unit command of one rotor
    (``NominalVehicle.command_map``; default the throttle map). Gains are used as given:
    validate them with :func:`resolve_gains` (``make_flight_controller`` does).
    """
    kind = _kind(kind)
    pos = gains if gains is not None else default_position_gains(kind)
    k = thrust_per_command_N
    if kind is ControllerKind.CASC:
        return CascPositionLoop(nominal, pos, thrust_per_command_N=k)
    if kind is ControllerKind.SE3:
        return Se3PositionLoop(nominal, pos, thrust_per_command_N=k)
    name = "pid-matched" if kind is ControllerKind.PID_MATCHED else "pid"
    return PidPositionLoop(nominal, pos, name=name, thrust_per_command_N=k)


def make_flight_controller(
    kind: ControllerKind | str,
    nominal: NominalVehicle | Mapping[str, Any],
    *,
    gains: FlightGains | CascGains | PidGains | Se3Gains | Mapping[str, Any] | None = None,
    rate_hz: float = 500.0,
    output: ActuatorMode | str = ActuatorMode.THROTTLES,
    idle_until_motion: bool = False,
) -> FlightController:
    """A complete flight controller (position loop, attitude loop, mixer).

    Args:
        kind: ``"casc"``, ``"pid"``, ``"pid-matched"`` or ``"se3"``.
        nominal: what the flight software believes (a :class:`NominalVehicle`, or a
            mapping of its fields, validated).
        gains: every gain and assumption, see :func:`resolve_gains` (e.g.
            ``{"esc_time_constant_s": 0.005, "attitude": {"lam": 12.0}}`` for CASC).
        rate_hz: the rate ``update`` will be called at, Hz; refused if too slow for the
            gains (:func:`check_rate`).
        output: what the vehicle receives (:class:`ActuatorMode`): ``"throttles"``
            (needs ``nominal.thrust_per_throttle_N``), ``"rotor_thrusts"`` or
            ``"wrench"``; the command carries the thrust-gain estimate in every mode.
        idle_until_motion: motors idle, loops not run, until the reference first moves
            (landed before take-off; see :class:`FlightController`).

    Raises :class:`ConfigError` (one line naming the field) for any refused value.
    """
    kind = _kind(kind)
    if isinstance(nominal, Mapping):
        nominal = validated(NominalVehicle, dict(nominal), "nominal")
    elif not isinstance(nominal, NominalVehicle):
        raise ConfigError(
            f"nominal: expected a NominalVehicle or a mapping (got {type(nominal).__name__})"
        )
    try:
        mode = ActuatorMode(output)
    except ValueError:
        allowed = ", ".join(m.value for m in ActuatorMode)
        raise ConfigError(
            f"output: unknown actuator mode {output!r} (allowed: {allowed})"
        ) from None
    k_nominal, _ = nominal.command_map(mode.value)
    resolved = resolve_gains(kind, gains)
    check_rate(kind, resolved, rate_hz)
    loop = make_position_loop(kind, nominal, resolved.position, thrust_per_command_N=k_nominal)
    return FlightController(
        nominal,
        loop,
        resolved.attitude,
        output=mode,
        rate_hz=float(rate_hz),
        acceleration_filter_s=resolved.acceleration_filter_s,
        idle_until_motion=idle_until_motion,
        min_thrust_ratio=resolved.min_thrust_ratio,
    )
