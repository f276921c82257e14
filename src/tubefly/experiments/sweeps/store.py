"""Sweep storage: the flights' rows (:data:`SCHEMA`), their Parquet files, the manifest.

Storage (``OUT`` the output folder):

- ``OUT/sweep.json``: the manifest (spec, swept axes and their values, every task's key
  and axis values), rewritten at the start of every run.
- ``OUT/flights/part-<key>.parquet``: one file of one row per flight, written when the
  flight finishes, atomically (a hidden temporary file in the same folder, then
  ``os.replace``). Hidden files (``.``-prefixed) are skipped by ``pyarrow.dataset`` and
  pandas, so the folder always reads as one table (:data:`SCHEMA`, the same for every
  file). ``<key>`` is :func:`~tubefly.experiments.sweeps.keys.flight_key`: the SHA-256
  of the flight's full scenario configuration and the tubefly version. A rerun skips
  every flight whose file exists (``retry_failed`` also reruns those recorded with an
  error), so a sweep killed at any point loses at most the flights that were running.
"""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from tubefly import __version__
from tubefly.errors import ConfigError
from tubefly.experiments.sweeps.spec import AXES, FlightTask, SweepSpec, _axis_column, _is_number
from tubefly.sim.metrics import ESTIMATION_KEYS, TRACKING_KEYS

__all__ = [
    "MANIFEST_NAME",
    "SCHEMA",
    "error_row",
    "flights_dir",
    "read_flights",
    "read_manifest",
    "summary_columns",
    "write_part",
]

MANIFEST_NAME = "sweep.json"
"""The manifest's file name in the output folder."""

_PART_PREFIX = "part-"
_PART_SUFFIX = ".parquet"


# --------------------------------------------------------------------------------------
# Rows and their schema
# --------------------------------------------------------------------------------------

_SUMMARY_TYPES: dict[str, pa.DataType] = {
    **dict.fromkeys(
        (
            "status",
            "reason",
            "scenario",
            "disturbance",
            "state_source",
            "world",
            "buffer",
            "collision_with",
            "observer_health",
        ),
        pa.string(),
    ),
    "perfect_state": pa.bool_(),
    **dict.fromkeys(
        ("world_seed", "replans", "emergency_stops", "observer_poses_rejected", "observer_resets"),
        pa.int64(),
    ),
    **dict.fromkeys(
        (
            "sim_time_s",
            "wall_time_s",
            "realtime_factor",
            *TRACKING_KEYS,
            *ESTIMATION_KEYS,
            "control_effort_throttle2_s",
            "control_effort_per_s",
            "phi_mean_forest_mps",
            "min_clearance_m",
            "collision_time_s",
            "goal_distance_final_m",
            "plan_ms_median",
            "plan_ms_p99",
        ),
        pa.float64(),
    ),
}
"""Summary keys stored as columns, with their types. Other keys go to ``extra_json``."""

# Summary keys the row already carries (as axis columns or the worker's version).
_SUMMARY_IN_LABELS = ("controller", "seed", "phi_law", "tubefly_version")

SCHEMA = pa.schema(
    [
        pa.field("key", pa.string(), nullable=False),
        pa.field("sweep", pa.string()),
        pa.field("base", pa.string()),
        pa.field("mission", pa.string()),
        *(pa.field(_axis_column(a), info.column_type) for a, info in AXES.items()),
        *(pa.field(k, t) for k, t in _SUMMARY_TYPES.items()),
        pa.field("error", pa.string()),
        pa.field("traceback", pa.string()),
        pa.field("extra_json", pa.string()),
        pa.field("overrides_json", pa.string()),
        pa.field("tubefly_version", pa.string()),
        pa.field("flown_by", pa.string()),
    ],
    metadata={b"tubefly.sweep.schema": b"1"},
)
"""Schema of every part file: the same columns and types in every row.

``key``; ``sweep``, ``base``, ``mission``; the axis columns (:data:`AXES`, ``seed`` for
``seeds``); the summary keys of :data:`_SUMMARY_TYPES` (null when a flight does not
report one, e.g. planner figures of a hover, or when it raised); ``error`` (``"Type:
message"``, null on success) and ``traceback``; ``extra_json`` (summary keys without a
column, as a JSON object, or null); ``overrides_json`` (the flight's scenario overrides);
``tubefly_version`` and ``flown_by`` (``host:pid``) of the process that flew it.
"""


def _coerce(value: Any, typ: pa.DataType) -> tuple[bool, Any]:
    """``value`` as a value of column type ``typ``: ``(fits, value)``."""
    if value is None:
        return True, None
    if pa.types.is_string(typ):
        return isinstance(value, str), value
    if pa.types.is_boolean(typ):
        return isinstance(value, bool), value
    if isinstance(value, bool) or not _is_number(value):
        return False, None
    if pa.types.is_int64(typ):
        if isinstance(value, int) or float(value).is_integer():
            return True, int(value)
        return False, None
    return True, float(value)


def summary_columns(summary: Mapping[str, Any], labels: Mapping[str, Any]) -> dict[str, Any]:
    """A flight summary as row columns: typed columns, plus ``extra_json`` for the rest.

    A key without a column, or whose value does not fit its column's type, goes to
    ``extra_json``; so does a key the row already carries (``controller``, ``seed``,
    ``phi_law``) if its value differs from the row's, as ``summary.<key>``.
    """
    row: dict[str, Any] = dict.fromkeys(_SUMMARY_TYPES)
    extra: dict[str, Any] = {}
    for key, value in summary.items():
        if key in _SUMMARY_IN_LABELS:
            if key in labels and value != labels[key]:
                extra[f"summary.{key}"] = value
            continue
        typ = _SUMMARY_TYPES.get(key)
        fits, coerced = (False, None) if typ is None else _coerce(value, typ)
        if fits:
            row[key] = coerced
        else:
            extra[key] = value
    row["extra_json"] = json.dumps(extra, sort_keys=True, default=repr) if extra else None
    return row


def _base_row(task: FlightTask) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(SCHEMA.names)
    row.update(task.labels)
    row["key"] = task.key
    row["overrides_json"] = json.dumps(task.overrides, sort_keys=True)
    row["tubefly_version"] = __version__
    row["flown_by"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


def error_row(task: FlightTask, err: BaseException, tb: str | None = None) -> dict[str, Any]:
    """The row of a flight that raised ``err`` (or whose worker failed)."""
    row = _base_row(task)
    row["error"] = f"{type(err).__name__}: {err}"
    row["traceback"] = tb
    return row


# --------------------------------------------------------------------------------------
# Storage
# --------------------------------------------------------------------------------------


def flights_dir(out: str | Path) -> Path:
    """The dataset folder of an output folder: ``OUT/flights``."""
    return Path(out) / "flights"


def _part_path(folder: Path, key: str) -> Path:
    return folder / f"{_PART_PREFIX}{key}{_PART_SUFFIX}"


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Write through a hidden temporary file in the same folder, then ``os.replace``."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_part(folder: str | Path, row: Mapping[str, Any]) -> Path:
    """Write one row as ``folder/part-<key>.parquet``, atomically; returns the path."""
    folder = Path(folder)
    table = pa.Table.from_pylist([dict(row)], schema=SCHEMA)
    path = _part_path(folder, str(row["key"]))
    _atomic_write(path, lambda tmp: pq.write_table(table, tmp))
    return path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale_temporaries(folder: Path) -> int:
    """Delete temporary files left by killed writers (not those of live processes)."""
    removed = 0
    for tmp in folder.glob(".*.tmp"):
        pid_text = tmp.name.rsplit(".", 2)[-2]
        if pid_text.isdigit() and not _pid_alive(int(pid_text)):
            tmp.unlink(missing_ok=True)
            removed += 1
    return removed


def _done_keys(folder: Path, *, retry_failed: bool) -> set[str]:
    """Keys with a part file (without those recorded with an error if ``retry_failed``)."""
    keys = {
        p.name[len(_PART_PREFIX) : -len(_PART_SUFFIX)]
        for p in folder.glob(f"{_PART_PREFIX}*{_PART_SUFFIX}")
    }
    if retry_failed and keys:
        table = pads.dataset(folder, format="parquet", schema=SCHEMA).to_table(
            columns=["key", "error"]
        )
        failed = {
            k for k, e in zip(*(table[c].to_pylist() for c in ("key", "error")), strict=True) if e
        }
        keys -= failed
    return keys


def read_flights(out: str | Path) -> pa.Table:
    """Every row of ``OUT/flights`` as one table (:data:`SCHEMA`)."""
    folder = flights_dir(out)
    if not folder.is_dir():
        raise ConfigError(f"sweep: {folder} does not exist (no sweep was run into {out})")
    return pads.dataset(folder, format="parquet", schema=SCHEMA).to_table()


def read_manifest(out: str | Path) -> dict[str, Any] | None:
    """The manifest ``OUT/sweep.json``, or None if there is none."""
    path = Path(out) / MANIFEST_NAME
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"sweep: {path} is not valid JSON ({err})") from None


def _write_manifest(out: Path, spec: SweepSpec, tasks: Sequence[FlightTask]) -> None:
    manifest = {
        "format": 1,
        "name": spec.name,
        "description": spec.description,
        "base": spec.base,
        "spec": spec.raw,
        "axes": [_axis_column(a) for a in spec.axes],
        "axis_values": {_axis_column(a): list(v) for a, v in spec.axes.items()},
        "tubefly_version": __version__,
        "n_flights": len(tasks),
        "tasks": [{"key": t.key, **t.labels} for t in tasks],
    }
    text = json.dumps(manifest, indent=1, default=str) + "\n"
    _atomic_write(out / MANIFEST_NAME, lambda tmp: tmp.write_text(text))
