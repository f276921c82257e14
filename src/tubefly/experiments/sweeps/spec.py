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
- ``fault`` (names): the ``faults`` table (:class:`~tubefly.sim.scenario.Faults`), replaced
  whole by a named set of faults: one of :data:`FAULT_PRESETS` (``none``,
  ``rotor_loss_20`` / ``_30`` / ``_40``, ``gust``, ``gust_10``, ``pose_dropout``,
  ``imu_bias``: faults
  beyond the budget, mid-flight at t = 10 s) or one the spec defines itself in a
  ``[fault_presets.NAME]`` table (a ``faults`` table).
- ``seeds`` (integers, a list or ``{start, count}``): ``seed`` (sensor noise, wind and,
  for preset worlds, the forest).

Numeric axes take a list or an inclusive linspace table ``{start, stop, num}``. An
unknown axis or key, an empty range, a duplicate value, more than :data:`MAX_FLIGHTS`
flights or a value a scenario refuses is refused with a one-line
:class:`~tubefly.errors.ConfigError` naming it; every flight's scenario, with the files
it reads, is built (validated) before any flight runs. Relative paths (the base, and a
``vehicle`` or ``world.name`` in the overrides) are taken relative to the spec's folder;
each flight's task carries the contents of its files
(:class:`~tubefly.sim.scenario.FlightInputs`), so workers need none of them.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from tubefly.config import check_plain
from tubefly.dynamics.disturbance import DisturbanceConfig, DisturbanceKind
from tubefly.errors import ConfigError
from tubefly.experiments.sweeps.keys import flight_key
from tubefly.params import parse_toml, read_text
from tubefly.sim.scenario import FlightInputs, MissionKind, Scenario, load_inputs, resolve_paths

__all__ = [
    "AXES",
    "FAULT_PRESETS",
    "MAX_FLIGHTS",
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

MAX_FLIGHTS = 1_000_000
"""Most flights of one sweep."""

_NO_FAULTS: dict[str, Any] = {
    "pose_dropouts_s": [],
    "pose_outliers": [],
    "rotor_losses": [],
    "gusts": [],
    "imu_bias_steps": [],
}

FAULT_PRESETS: dict[str, dict[str, Any]] = {
    "none": {},
    **{
        f"rotor_loss_{pct}": {"rotor_losses": [{"rotor": 0, "fraction": pct / 100, "t_s": 10.0}]}
        for pct in (20, 30, 40)
    },
    "gust": {"gusts": [{"t_s": 10.0, "duration_s": 2.0, "vector_mps2": [0.0, 6.0, 0.0]}]},
    "gust_10": {"gusts": [{"t_s": 10.0, "duration_s": 2.0, "vector_mps2": [0.0, 10.0, 0.0]}]},
    "pose_dropout": {"pose_dropouts_s": [[10.0, 11.0]]},
    "imu_bias": {
        "imu_bias_steps": [{"t_s": 10.0, "accel_mps2": [0.3, 0.0, 0.0], "gyro_radps": [0, 0, 0.01]}]
    },
}
"""Named faults of the ``fault`` axis (the ``faults`` table each sets), at t = 10 s.

``rotor_loss_N``: the front-right rotor loses N % of its thrust. ``gust``, ``gust_10``:
6 or 10 m/s^2 along y for 2 s, above the horizontal disturbance bound CASC's gain is
designed for (the paper's 2.5 m/s^2 crosswind; CASC declares 3 m/s^2). ``pose_dropout``:
no pose for 1 s. ``imu_bias``: the accelerometer's bias steps by 0.3 m/s^2 on x, the
gyro's by 0.01 rad/s on z. ``none``: no fault.
"""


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
    "fault": AxisInfo("str", pa.string(), "faults (a named set: FAULT_PRESETS or the spec's)"),
    "seeds": AxisInfo("seed", pa.int64(), "seed"),
}
"""Every axis a spec may vary, in the order of the columns."""

_SPEC_KEYS = ("name", "description", "base", "overrides", "axes", "fault_presets", "parts")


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
        root: the spec's folder: relative paths of the overrides are taken against it.
        fault_presets: the ``fault`` axis's names -> their ``faults`` tables.
        parts: sub-sweeps whose union this sweep is (``[[parts]]`` tables, each with its
            own base, overrides and axes); then ``axes`` lists every part's axes and
            ``base`` as one more, with the values of all parts, for the report.
    """

    name: str
    base: str
    base_ref: str
    overrides: dict[str, Any]
    axes: dict[str, tuple[Any, ...]]
    description: str = ""
    raw: dict[str, Any] = field(default_factory=dict)
    root: Path = field(default_factory=Path.cwd)
    fault_presets: dict[str, dict[str, Any]] = field(default_factory=dict)
    parts: tuple[SweepSpec, ...] = ()

    @property
    def n_flights(self) -> int:
        """Number of flights of the product (of every part's product, with parts)."""
        if self.parts:
            return sum(part.n_flights for part in self.parts)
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
    if not isinstance(num, int) or isinstance(num, bool) or num < 0 or num > MAX_FLIGHTS:
        raise ConfigError(f"{where}.num: must be an integer in [0, {MAX_FLIGHTS}] (got {num!r})")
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
        for key, value, top in (("start", start, 2**62), ("count", count, MAX_FLIGHTS)):
            if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= top:
                raise ConfigError(
                    f"{where}.{key}: must be an integer in [0, {top}] (got {value!r})"
                )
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
    seen: set[Any] = set()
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
            ok = _is_number(value) and math.isfinite(value) and float(value).is_integer()
            if not ok or not 0 <= value < 2**62:
                raise ConfigError(f"{at}: must be an integer >= 0 (got {value!r})")
            value = int(value)
        if value in seen:
            raise ConfigError(f"{at}: duplicate value {value!r}")
        seen.add(value)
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
    if not isinstance(data, Mapping):
        raise ConfigError(f"sweep: must be a table (got {type(data).__name__})")
    check_plain(dict(data), "sweep")
    unknown = sorted(set(data) - set(_SPEC_KEYS))
    if unknown:
        raise ConfigError(f"sweep.{unknown[0]}: unknown key (allowed: {', '.join(_SPEC_KEYS)})")
    if "parts" in data:
        return _parse_parts(data, name=name, root=root)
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
    n_flights = math.prod(len(v) for v in axes.values())
    if n_flights > MAX_FLIGHTS:
        raise ConfigError(
            f"sweep.axes: {n_flights} flights, more than {MAX_FLIGHTS} (split the sweep)"
        )
    presets = _fault_presets(data.get("fault_presets", {}))
    for i, value in enumerate(axes.get("fault", ())):
        if value not in presets:
            raise ConfigError(
                f"sweep.axes.fault[{i}]: unknown fault {value!r} (allowed: {', '.join(presets)}"
                ", or a [fault_presets.NAME] table)"
            )
    root = (root or Path.cwd()).absolute()
    base_ref = base
    if base.endswith(".toml") or "/" in base or os.sep in base:
        path = Path(base)
        if not path.is_absolute():
            path = root / path
        base_ref = str(path.absolute())
    return SweepSpec(
        name=str(data.get("name", name)),
        base=base,
        base_ref=base_ref,
        overrides=resolve_paths(dict(overrides), root),
        axes=axes,
        description=str(data.get("description", "")),
        raw=dict(data),
        root=root,
        fault_presets=presets,
    )


def _parse_parts(data: Mapping[str, Any], *, name: str, root: Path | None) -> SweepSpec:
    """A sweep that is the union of ``[[parts]]``: each a spec of its own (base, axes).

    Keys beside ``parts`` (other than name and description) are refused: each part
    carries its own base, overrides, axes and fault presets.
    """
    parts_raw = data["parts"]
    extra = sorted(set(data) - {"name", "description", "parts"})
    if extra:
        raise ConfigError(f"sweep.{extra[0]}: goes inside each [[parts]] table of a sweep of parts")
    if not isinstance(parts_raw, list) or not parts_raw:
        raise ConfigError("sweep.parts: must be a non-empty list of [[parts]] tables")
    sweep_name = str(data.get("name", name))
    parts = []
    for i, part in enumerate(parts_raw):
        if not isinstance(part, Mapping):
            raise ConfigError(f"sweep.parts[{i}]: must be a table")
        if "parts" in part or "name" in part:
            raise ConfigError(f"sweep.parts[{i}]: a part has no name or parts of its own")
        try:
            parts.append(parse_spec(part, name=sweep_name, root=root))
        except ConfigError as err:
            raise ConfigError(f"sweep.parts[{i}].{str(err).removeprefix('sweep.')}") from None
    axes: dict[str, list[Any]] = {"base": []}
    for part in parts:
        if part.base not in axes["base"]:
            axes["base"].append(part.base)
        for axis, values in part.axes.items():
            known = axes.setdefault(axis, [])
            known.extend(v for v in values if v not in known)
    total = sum(part.n_flights for part in parts)
    if total > MAX_FLIGHTS:
        raise ConfigError(f"sweep.parts: {total} flights, more than {MAX_FLIGHTS} (split it)")
    return SweepSpec(
        name=sweep_name,
        base=", ".join(axes["base"]),
        base_ref="",
        overrides={},
        axes={axis: tuple(values) for axis, values in axes.items()},
        description=str(data.get("description", "")),
        raw=dict(data),
        root=(root or Path.cwd()).absolute(),
        parts=tuple(parts),
    )


def _fault_presets(table: Any) -> dict[str, dict[str, Any]]:
    """:data:`FAULT_PRESETS` and the spec's own ``[fault_presets.NAME]`` tables."""
    if not isinstance(table, dict):
        raise ConfigError(f"sweep.fault_presets: must be a table of tables (got {table!r})")
    out = dict(FAULT_PRESETS)
    for name, faults in table.items():
        if not isinstance(faults, dict):
            raise ConfigError(f"sweep.fault_presets.{name}: must be a faults table")
        out[name] = dict(faults)
    return out


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec file (TOML); see the module docstring."""
    path = Path(path)
    data = parse_toml(read_text(path, "sweep"), path.name, "sweep")
    return parse_spec(data, name=path.stem, root=path.parent)


# --------------------------------------------------------------------------------------
# Tasks
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FlightTask:
    """One flight of a sweep: everything a worker needs, and nothing else.

    The flight is a pure function of ``inputs``: the validated scenario and the contents
    of the files it reads (built from ``load_inputs(base, **overrides)`` by the
    submitting process), so a worker reads no file.

    Attributes:
        key: :func:`flight_key` of the inputs (computed when the task is built).
        base: what ``load_inputs`` was given (shipped name or absolute path).
        overrides: the scenario overrides (the spec's, merged with the axes'), for the row.
        labels: the row's leading columns: sweep name, base, mission and every axis
            column (the swept value, or the flight's effective value if not swept).
        inputs: what the worker flies.
    """

    key: str
    base: str
    overrides: dict[str, Any]
    labels: dict[str, Any]
    inputs: FlightInputs | None = None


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


def _axis_overrides(
    point: Mapping[str, Any], base: Scenario, presets: Mapping[str, dict[str, Any]]
) -> dict[str, Any]:
    """Scenario overrides of one point of the product (axis -> value)."""
    over: dict[str, Any] = {}
    if "controller" in point:
        over["controller"] = {"kind": point["controller"]}
    if "phi_law" in point:
        over["phi_law"] = {"kind": point["phi_law"]}
    if "seeds" in point:
        over["seed"] = point["seeds"]
    if "fault" in point:
        over["faults"] = {**_NO_FAULTS, **presets[point["fault"]]}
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
        "fault": "none" if not sc.faults.start_times() else "custom",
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
    if spec.parts:
        tasks_all: list[FlightTask] = []
        keys: set[str] = set()
        for i, part in enumerate(spec.parts):
            for task in build_tasks(part):
                if task.key in keys:
                    raise ConfigError(f"sweep.parts[{i}]: flies a flight of an earlier part again")
                keys.add(task.key)
                tasks_all.append(task)
        return tasks_all
    try:
        base = load_inputs(spec.base_ref, root=spec.root, **spec.overrides).scenario
    except ConfigError as err:
        raise ConfigError(f"sweep.base/overrides: {err}") from None
    _check_axis_applies(spec, base)
    tasks: list[FlightTask] = []
    seen: dict[str, dict[str, Any]] = {}
    for point in _points(spec):
        overrides = _merge(spec.overrides, _axis_overrides(point, base, spec.fault_presets), base)
        try:
            inputs = load_inputs(spec.base_ref, root=spec.root, **overrides)
        except ConfigError as err:
            raise ConfigError(f"sweep.axes: flight ({_describe(point)}): {err}") from None
        key = flight_key(inputs)
        if key in seen:
            raise ConfigError(
                f"sweep.axes: flights ({_describe(seen[key])}) and ({_describe(point)}) "
                "have the same configuration"
            )
        seen[key] = point
        labels = _labels(spec, point, inputs.scenario)
        tasks.append(FlightTask(key, spec.base_ref, overrides, labels, inputs))
    return tasks
