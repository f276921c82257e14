"""Sweep specs: the TOML format, its axes, and the flights (:class:`FlightTask`) of a spec.

A sweep spec is a TOML file that names a base scenario and the axes to vary; the sweep is
the Cartesian product of the axes, one flight per combination::

    name = "paper_conditions"          # optional; default: the file's stem
    description = "..."                # optional
    base = "world1"                    # shipped scenario name, or a TOML path (relative
                                       # to the spec file)
    [overrides]                        # optional: applied to every flight, as
    timeout_s = 60.0                   # load_scenario(base, **overrides)

    [axes]
    controller = ["casc", "pid"]
    wind = ["sine", "steps"]
    wind_amplitude_mps2 = { start = 0.0, stop = 5.0, num = 6 }   # inclusive linspace
    seeds = { start = 0, count = 50 }

Axes and the scenario overrides they map onto (:data:`AXES`):

- ``controller`` (names): ``controller.kind``.
- ``wind`` (disturbance kinds): ``disturbance.kind``; a kind other than the base's
  replaces the base's disturbance table (its other values take their defaults).
- ``wind_amplitude_mps2`` (m/s^2, numbers), by the flight's disturbance kind: ``sine``:
  ``amplitude_mps2``; ``steps``: the levels (the base's own if the base flies steps,
  else the default staircase, max 2.5) scaled so that their largest magnitude equals the
  value; ``gusts``: ``sigma_mps2`` on x and y (z kept); ``constant``: ``vector_mps2``
  scaled to that norm (``(0, A, 0)`` when the base has no constant wind); ``none``:
  refused.
- ``speed_mps`` (m/s, numbers): ``planner.v_max_mps`` (world missions only).
- ``n_poles`` (integers): ``world.n_poles`` (world1 bases only).
- ``density_per_100m2`` (poles per 100 m^2, numbers): converted to
  ``world.n_poles = round(density * 1200 / 100)`` for world1's 60 x 20 m forest. At most
  one of ``n_poles`` and ``density_per_100m2``.
- ``phi_law`` (kinds): ``phi_law.kind``; a kind other than the base's replaces the table.
- ``seeds`` (integers, a list or ``{start, count}``): ``seed`` (sensor noise, wind and,
  for preset worlds, the forest).

Numeric axes take a list or an inclusive linspace table ``{start, stop, num}``. An
unknown axis or key, an empty range, a duplicate value or a value a scenario refuses is
refused with a one-line :class:`~tubefly.errors.ConfigError` naming it; every flight's
scenario is built (validated) before any flight runs.
"""

from __future__ import annotations

import itertools
import math
import os
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from tubefly.dynamics.disturbance import DisturbanceConfig, DisturbanceKind
from tubefly.errors import ConfigError
from tubefly.experiments.sweeps.keys import flight_key
from tubefly.sim.scenario import MissionKind, Scenario, load_scenario

__all__ = [
    "AXES",
    "WORLD1_FOREST_AREA_M2",
    "AxisInfo",
    "FlightTask",
    "SweepSpec",
    "build_tasks",
    "load_spec",
    "parse_spec",
    "wind_amplitude_of",
]

WORLD1_FOREST_AREA_M2 = 1200.0
"""Area of world 1's forest (60 x 20 m, paper Sec. VII-A), for ``density_per_100m2``."""


# --------------------------------------------------------------------------------------
# The spec
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AxisInfo:
    """One sweep axis: its value type, column type and documentation."""

    kind: str
    """``str``, ``float``, ``int`` or ``seed``: how its range is read."""
    column_type: pa.DataType
    """Type of its column in :data:`SCHEMA`."""
    doc: str
    """What it sets (see the module docstring)."""


AXES: dict[str, AxisInfo] = {
    "controller": AxisInfo("str", pa.string(), "controller.kind"),
    "wind": AxisInfo("str", pa.string(), "disturbance.kind"),
    "wind_amplitude_mps2": AxisInfo(
        "float", pa.float64(), "sine amplitude / steps max level / gusts sigma x, y (m/s^2)"
    ),
    "speed_mps": AxisInfo("float", pa.float64(), "planner.v_max_mps (m/s)"),
    "n_poles": AxisInfo("int", pa.int64(), "world.n_poles (world1)"),
    "density_per_100m2": AxisInfo(
        "float", pa.float64(), "world.n_poles = round(density * 12) (world1, 1200 m^2)"
    ),
    "phi_law": AxisInfo("str", pa.string(), "phi_law.kind"),
    "seeds": AxisInfo("seed", pa.int64(), "seed"),
}
"""Every axis a spec may vary, in the order of the columns."""

_SPEC_KEYS = ("name", "description", "base", "overrides", "axes")


def _axis_column(axis: str) -> str:
    """Column of an axis: its name, but ``seed`` for ``seeds``."""
    return "seed" if axis == "seeds" else axis


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep spec.

    Attributes:
        name: the sweep's name.
        base: the base scenario as the spec gives it (a shipped name or a path).
        base_ref: what ``load_scenario`` is given: the name, or the path resolved
            against the spec's folder.
        overrides: scenario overrides applied to every flight.
        axes: axis name -> its values, in the spec's order (the Cartesian product).
        description: free text.
        raw: the spec table as read (for the manifest).
    """

    name: str
    base: str
    base_ref: str
    overrides: dict[str, Any]
    axes: dict[str, tuple[Any, ...]]
    description: str = ""
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def n_flights(self) -> int:
        """Number of flights of the product."""
        return math.prod(len(v) for v in self.axes.values())


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _linspace(axis: str, table: Mapping[str, Any]) -> list[float]:
    """The inclusive linspace ``{start, stop, num}`` as a list (values rounded to 1e-10)."""
    where = f"sweep.axes.{axis}"
    unknown = sorted(set(table) - {"start", "stop", "num"})
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key (a range is {{start, stop, num}})")
    missing = [k for k in ("start", "stop", "num") if k not in table]
    if missing:
        raise ConfigError(f"{where}: a range needs {missing[0]} (a range is {{start, stop, num}})")
    start, stop, num = table["start"], table["stop"], table["num"]
    for key, value in (("start", start), ("stop", stop)):
        if not _is_number(value) or not math.isfinite(value):
            raise ConfigError(f"{where}.{key}: must be a finite number (got {value!r})")
    if not isinstance(num, int) or isinstance(num, bool) or num < 0:
        raise ConfigError(f"{where}.num: must be an integer >= 0 (got {num!r})")
    if num == 0:
        raise ConfigError(f"{where}: empty range (num = 0)")
    if num == 1:
        return [float(start)]
    step = (stop - start) / (num - 1)
    return [round(start + i * step, 10) if i < num - 1 else float(stop) for i in range(num)]


def _axis_values(axis: str, raw: Any) -> tuple[Any, ...]:
    """The values of one axis, validated (type, finiteness, non-empty, no duplicates)."""
    where = f"sweep.axes.{axis}"
    kind = AXES[axis].kind
    if kind == "seed" and isinstance(raw, dict):
        unknown = sorted(set(raw) - {"start", "count"})
        if unknown:
            raise ConfigError(f"{where}.{unknown[0]}: unknown key (seeds are {{start, count}})")
        start, count = raw.get("start", 0), raw.get("count")
        for key, value in (("start", start), ("count", count)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ConfigError(f"{where}.{key}: must be an integer >= 0 (got {value!r})")
        if count == 0:
            raise ConfigError(f"{where}: empty range (count = 0)")
        return tuple(range(start, start + count))
    if isinstance(raw, dict):
        if kind in ("str", "seed"):
            raise ConfigError(f"{where}: must be a list (got a table)")
        values: list[Any] = _linspace(axis, raw)
    elif isinstance(raw, list):
        values = list(raw)
    else:
        allowed = "a list" if kind in ("str", "seed") else "a list or a {start, stop, num} table"
        raise ConfigError(f"{where}: must be {allowed} (got {raw!r})")
    if not values:
        raise ConfigError(f"{where}: empty range")
    out: list[Any] = []
    for i, value in enumerate(values):
        at = f"{where}[{i}]"
        if kind == "str":
            if not isinstance(value, str) or not value:
                raise ConfigError(f"{at}: must be a non-empty string (got {value!r})")
        elif kind == "float":
            if not _is_number(value) or not math.isfinite(value):
                raise ConfigError(f"{at}: must be a finite number (got {value!r})")
            value = float(value)
        else:  # int, seed
            if not _is_number(value) or not float(value).is_integer() or value < 0:
                raise ConfigError(f"{at}: must be an integer >= 0 (got {value!r})")
            value = int(value)
        if value in out:
            raise ConfigError(f"{at}: duplicate value {value!r}")
        out.append(value)
    return tuple(out)


def parse_spec(
    data: Mapping[str, Any], *, name: str = "sweep", root: Path | None = None
) -> SweepSpec:
    """Validate a spec table (as read from TOML) into a :class:`SweepSpec`.

    Args:
        data: the spec table.
        name: the sweep's name when the table has none.
        root: folder that relative base paths are resolved against (default: cwd).

    Raises:
        ConfigError: one line naming the first refused key or axis.
    """
    unknown = sorted(set(data) - set(_SPEC_KEYS))
    if unknown:
        raise ConfigError(f"sweep.{unknown[0]}: unknown key (allowed: {', '.join(_SPEC_KEYS)})")
    base = data.get("base")
    if not isinstance(base, str) or not base:
        raise ConfigError(f"sweep.base: must name a scenario (got {base!r})")
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise ConfigError(f"sweep.{key}: must be a string (got {data[key]!r})")
    overrides = data.get("overrides", {})
    if not isinstance(overrides, dict):
        raise ConfigError(f"sweep.overrides: must be a table (got {overrides!r})")
    axes_raw = data.get("axes", {})
    if not isinstance(axes_raw, dict):
        raise ConfigError(f"sweep.axes: must be a table (got {axes_raw!r})")
    axes: dict[str, tuple[Any, ...]] = {}
    for axis, raw in axes_raw.items():
        if axis not in AXES:
            raise ConfigError(f"sweep.axes.{axis}: unknown axis (allowed: {', '.join(AXES)})")
        axes[axis] = _axis_values(axis, raw)
    if "n_poles" in axes and "density_per_100m2" in axes:
        raise ConfigError("sweep.axes.density_per_100m2: cannot be combined with n_poles")
    base_ref = base
    if base.endswith(".toml") or "/" in base or os.sep in base:
        path = Path(base)
        if not path.is_absolute():
            path = (root or Path.cwd()) / path
        base_ref = str(path.resolve())
    return SweepSpec(
        name=str(data.get("name", name)),
        base=base,
        base_ref=base_ref,
        overrides=dict(overrides),
        axes=axes,
        description=str(data.get("description", "")),
        raw=dict(data),
    )


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec file (TOML); see the module docstring."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"sweep: no such file {path}") from None
    except IsADirectoryError:
        raise ConfigError(f"sweep: {path} is a folder, not a spec file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"sweep: {path.name} is not valid TOML ({err})") from None
    return parse_spec(data, name=path.stem, root=path.parent)


# --------------------------------------------------------------------------------------
# Tasks
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FlightTask:
    """One flight of a sweep: everything a worker needs, and nothing else.

    The flight is a pure function of ``(base, overrides)``:
    ``fly(load_scenario(base, **overrides))``.

    Attributes:
        key: :func:`flight_key` of the scenario (computed when the task is built).
        base: what ``load_scenario`` is given (shipped name or absolute path).
        overrides: the scenario overrides (the spec's, merged with the axes').
        labels: the row's leading columns: sweep name, base, mission and every axis
            column (the swept value, or the flight's effective value if not swept).
    """

    key: str
    base: str
    overrides: dict[str, Any]
    labels: dict[str, Any]


def _merge(into: dict[str, Any], extra: Mapping[str, Any], base: Scenario) -> dict[str, Any]:
    """Merge overrides as ``load_scenario`` does: tables updated, a new ``kind`` replaces.

    A table of ``into`` without a ``kind`` has the base's kind of that table.
    """
    out = dict(into)
    for key, value in extra.items():
        old = out.get(key)
        if isinstance(value, dict) and isinstance(old, dict):
            base_kind = getattr(getattr(base, key, None), "kind", None)
            old_kind = old.get("kind", getattr(base_kind, "value", base_kind))
            if "kind" in value and value["kind"] != old_kind:
                out[key] = dict(value)
            else:
                out[key] = {**old, **value}
        else:
            out[key] = value
    return out


def wind_amplitude_of(dist: DisturbanceConfig) -> float:
    """The amplitude of a disturbance as the ``wind_amplitude_mps2`` axis defines it, m/s^2."""
    if dist.kind is DisturbanceKind.SINE:
        return float(dist.amplitude_mps2)
    if dist.kind is DisturbanceKind.STEPS:
        return float(max(abs(v) for v in dist.levels_mps2))
    if dist.kind is DisturbanceKind.GUSTS:
        return float(max(dist.sigma_mps2[0], dist.sigma_mps2[1]))
    if dist.kind is DisturbanceKind.CONSTANT:
        return float(math.hypot(*dist.vector_mps2))
    return 0.0


def _wind_table(kind: str, amplitude: float, base: DisturbanceConfig) -> dict[str, Any]:
    """The disturbance override of ``kind`` with amplitude ``amplitude`` (module docstring)."""
    where = "sweep.axes.wind_amplitude_mps2"
    try:
        kind_enum = DisturbanceKind(kind)
    except ValueError:
        allowed = ", ".join(k.value for k in DisturbanceKind)
        raise ConfigError(f"sweep.axes.wind: unknown kind {kind!r} (allowed: {allowed})") from None
    same = base.kind is kind_enum
    if kind_enum is DisturbanceKind.SINE:
        return {"kind": kind, "amplitude_mps2": amplitude}
    if kind_enum is DisturbanceKind.STEPS:
        levels = base.levels_mps2 if same else DisturbanceConfig(kind="steps").levels_mps2
        peak = max(abs(v) for v in levels)
        if peak == 0.0:
            raise ConfigError(f"{where}: the steps levels are all zero and cannot be scaled")
        return {
            "kind": kind,
            "levels_mps2": [round(v * amplitude / peak, 12) + 0.0 for v in levels],
        }
    if kind_enum is DisturbanceKind.GUSTS:
        sigma_z = base.sigma_mps2[2] if same else DisturbanceConfig(kind="gusts").sigma_mps2[2]
        return {"kind": kind, "sigma_mps2": [amplitude, amplitude, sigma_z]}
    if kind_enum is DisturbanceKind.CONSTANT:
        vec = base.vector_mps2 if same else (0.0, 0.0, 0.0)
        norm = math.hypot(*vec)
        unit = [v / norm for v in vec] if norm > 0 else [0.0, 1.0, 0.0]
        return {"kind": kind, "vector_mps2": [round(u * amplitude, 12) + 0.0 for u in unit]}
    raise ConfigError(f"{where}: does not apply to wind 'none' (drop 'none' or this axis)")


def _check_axis_applies(spec: SweepSpec, base: Scenario) -> None:
    """Refuse axes that the base scenario would silently ignore."""
    world = base.world
    if "speed_mps" in spec.axes and base.mission.kind is not MissionKind.WORLD:
        raise ConfigError(
            f"sweep.axes.speed_mps: base {spec.base!r} flies no world (mission "
            f"{base.mission.kind.value!r}), so the planner's speed does not apply"
        )
    for axis in ("n_poles", "density_per_100m2"):
        if axis in spec.axes and (world is None or world.name != "world1"):
            what = "no world" if world is None else f"world {world.name!r}"
            raise ConfigError(f"sweep.axes.{axis}: needs a world1 base ({spec.base!r} has {what})")


def _axis_overrides(point: Mapping[str, Any], base: Scenario) -> dict[str, Any]:
    """Scenario overrides of one point of the product (axis -> value)."""
    over: dict[str, Any] = {}
    if "controller" in point:
        over["controller"] = {"kind": point["controller"]}
    if "phi_law" in point:
        over["phi_law"] = {"kind": point["phi_law"]}
    if "seeds" in point:
        over["seed"] = point["seeds"]
    if "speed_mps" in point:
        over["planner"] = {"v_max_mps": point["speed_mps"]}
    if "n_poles" in point:
        over["world"] = {"n_poles": point["n_poles"]}
    if "density_per_100m2" in point:
        n = round(point["density_per_100m2"] * WORLD1_FOREST_AREA_M2 / 100.0)
        over["world"] = {"n_poles": n}
    if "wind" in point or "wind_amplitude_mps2" in point:
        kind = point.get("wind", base.disturbance.kind.value)
        if "wind_amplitude_mps2" in point:
            amplitude = point["wind_amplitude_mps2"]
            over["disturbance"] = _wind_table(kind, amplitude, base.disturbance)
        else:
            over["disturbance"] = {"kind": kind}
    return over


def _labels(spec: SweepSpec, point: Mapping[str, Any], sc: Scenario) -> dict[str, Any]:
    """The row's leading columns: swept values, else the flight's effective values."""
    world1 = sc.world is not None and sc.world.name == "world1"
    n_poles = sc.world.n_poles if sc.world is not None else None
    n_poles = n_poles if isinstance(n_poles, int) else None
    effective: dict[str, Any] = {
        "controller": sc.controller.kind.value,
        "wind": sc.disturbance.kind.value,
        "wind_amplitude_mps2": wind_amplitude_of(sc.disturbance),
        "speed_mps": sc.planner.v_max_mps if sc.mission.kind is MissionKind.WORLD else None,
        "n_poles": n_poles,
        "density_per_100m2": (
            n_poles * 100.0 / WORLD1_FOREST_AREA_M2 if world1 and n_poles is not None else None
        ),
        "phi_law": sc.phi_law.kind.value,
        "seeds": sc.seed,
    }
    effective.update(point)
    labels: dict[str, Any] = {
        "sweep": spec.name,
        "base": spec.base,
        "mission": sc.mission.kind.value,
    }
    labels.update({_axis_column(axis): effective[axis] for axis in AXES})
    return labels


def _points(spec: SweepSpec) -> Iterator[dict[str, Any]]:
    """The product's points, seeds outermost (a partial sweep covers every cell evenly)."""
    names = list(spec.axes)
    if "seeds" in names:
        names.remove("seeds")
        names.insert(0, "seeds")
    for combo in itertools.product(*(spec.axes[n] for n in names)):
        yield dict(zip(names, combo, strict=True))


def _describe(point: Mapping[str, Any]) -> str:
    return ", ".join(f"{_axis_column(k)}={v!r}" for k, v in point.items()) or "the base"


def build_tasks(spec: SweepSpec) -> list[FlightTask]:
    """Every flight of the sweep, each scenario built (validated) now.

    Raises:
        ConfigError: one line naming the axis (or the flight's axis values and the
            scenario field) of the first refused value, or two points that would fly
            the same configuration.
    """
    try:
        base = load_scenario(spec.base_ref, **spec.overrides)
    except ConfigError as err:
        raise ConfigError(f"sweep.base/overrides: {err}") from None
    _check_axis_applies(spec, base)
    tasks: list[FlightTask] = []
    seen: dict[str, dict[str, Any]] = {}
    for point in _points(spec):
        overrides = _merge(spec.overrides, _axis_overrides(point, base), base)
        try:
            scenario = load_scenario(spec.base_ref, **overrides)
        except ConfigError as err:
            raise ConfigError(f"sweep.axes: flight ({_describe(point)}): {err}") from None
        key = flight_key(scenario)
        if key in seen:
            raise ConfigError(
                f"sweep.axes: flights ({_describe(seen[key])}) and ({_describe(point)}) "
                "have the same configuration"
            )
        seen[key] = point
        tasks.append(FlightTask(key, spec.base_ref, overrides, _labels(spec, point, scenario)))
    return tasks
