"""Sweep storage: the flights' rows (:data:`SCHEMA`), their Parquet files, the manifest.

Storage (``OUT`` the output folder):

- ``OUT/sweep.json``: the manifest (spec, swept axes and their values, every task's key
  and axis values), rewritten at the start of every run.
- ``OUT/flights/part-<key>.parquet``: one file of one row per flight, written when the
  flight finishes, atomically (a hidden temporary file in the same folder, then
  ``os.replace``). Hidden files (``.``-prefixed) are skipped by ``pyarrow.dataset`` and
  pandas, so the folder always reads as one table (:data:`SCHEMA`, the same for every
  file). ``<key>`` is :func:`~tubefly.experiments.sweeps.keys.flight_key`: the SHA-256
  of everything the flight depends on (configuration, file contents, version, sources).
  A rerun skips every flight whose file exists and reads back as one row of its key
  (``retry_failed`` also reruns those recorded with an error), so a sweep killed at any
  point loses at most the flights that were running.
- ``OUT/corrupt/``: part files that do not read back (truncated, empty, another key, not
  Parquet) are moved here by the next run, and their flights flown again; reports skip
  them and say so.
- ``OUT/.lock``: held (``flock``) by the sweep writing into ``OUT``; a second sweep into
  the same folder is refused while the first runs (the lock dies with its process).
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from tubefly import __version__
from tubefly.errors import ConfigError
from tubefly.experiments.sweeps.spec import AXES, FlightTask, SweepSpec, _axis_column, _is_number
from tubefly.numerics import numerical_platform
from tubefly.sim.metrics import ESTIMATION_KEYS, TRACKING_KEYS

__all__ = [
    "MANIFEST_NAME",
    "SCHEMA",
    "Parts",
    "error_row",
    "flights_dir",
    "lock_out",
    "read_flights",
    "read_manifest",
    "scan_parts",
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
            "failure_cause",
            "failure_obstacle",
            "faults",
            "alarm_cause",
            "reaction",
        ),
        pa.string(),
    ),
    "perfect_state": pa.bool_(),
    **dict.fromkeys(
        (
            "world_seed",
            "replans",
            "emergency_stops",
            "backup_stops",
            "phi_holds",
            "observer_poses_rejected",
            "observer_resets",
            "alarms",
        ),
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
            "reference_clearance_min_m",
            "reference_clearance_min_time_s",
            "collision_time_s",
            "goal_distance_final_m",
            "plan_ms_median",
            "plan_ms_p99",
            "failure_time_s",
            "fault_time_s",
            "alarm_time_s",
            "alarm_latency_s",
            "alarm_total_s",
            "mission_delay_s",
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
        pa.field("numerics", pa.string()),
    ],
    metadata={b"tubefly.sweep.schema": b"3"},
)
"""Schema of every part file: the same columns and types in every row.

``key``; ``sweep``, ``base``, ``mission``; the axis columns (:data:`AXES`, ``seed`` for
``seeds``); the summary keys of :data:`_SUMMARY_TYPES` (null when a flight does not
report one, e.g. planner figures of a hover, or when it raised); ``error`` (``"Type:
message"``, null on success) and ``traceback``; ``extra_json`` (summary keys without a
column, as a JSON object, or null); ``overrides_json`` (the flight's scenario overrides);
``tubefly_version`` and ``flown_by`` (``host:pid``) of the process that flew it, and
``numerics``, its numerical platform (:func:`tubefly.numerics.numerical_platform`: the
CPU's BLAS kernel and SIMD routines, which can change a forest flight's path; null in
rows of schema 2).
"""


_STRINGIFIED = frozenset({"failure_obstacle"})
"""String columns that also take integers (written as text): a pole index or ``ground``."""


def _coerce(value: Any, typ: pa.DataType, key: str = "") -> tuple[bool, Any]:
    """``value`` as a value of column type ``typ``: ``(fits, value)``."""
    if value is None:
        return True, None
    if pa.types.is_string(typ):
        if key in _STRINGIFIED and isinstance(value, int) and not isinstance(value, bool):
            return True, str(value)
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
        fits, coerced = (False, None) if typ is None else _coerce(value, typ, key)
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
    row["numerics"] = numerical_platform()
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


@dataclass
class Parts:
    """The part files of a dataset folder, checked (:func:`scan_parts`).

    good: key -> path of each file that reads back as one row of its key (schema
    columns present and of their types). corrupt: the other part files.
    """

    good: dict[str, Path] = field(default_factory=dict)
    corrupt: list[Path] = field(default_factory=list)


def _read_part(path: Path) -> pa.Table | None:
    """The one row of a part file, aligned to :data:`SCHEMA`, or None if it is corrupt.

    Columns the file lacks (an older schema) are null; a column of another type, a
    row count other than one, or a key other than the file name's is corruption.
    """
    key = path.name[len(_PART_PREFIX) : -len(_PART_SUFFIX)]
    try:
        table = pq.read_table(path)
        if table.num_rows != 1 or "key" not in table.column_names:
            return None
        if table["key"][0].as_py() != key:
            return None
        columns = []
        for fld in SCHEMA:
            if fld.name in table.column_names:
                columns.append(table[fld.name].cast(fld.type))
            else:
                columns.append(pa.nulls(1, fld.type))
        return pa.Table.from_arrays(columns, schema=SCHEMA)
    except (OSError, ValueError, pa.ArrowException):
        return None


def scan_parts(folder: Path) -> Parts:
    """Check every ``part-*.parquet`` of ``folder`` (each read whole; see :func:`_read_part`)."""
    parts = Parts()
    if not folder.is_dir():
        return parts
    for path in sorted(folder.glob(f"{_PART_PREFIX}*{_PART_SUFFIX}")):
        if _read_part(path) is None:
            parts.corrupt.append(path)
        else:
            parts.good[path.name[len(_PART_PREFIX) : -len(_PART_SUFFIX)]] = path
    return parts


def move_aside(out: Path, paths: Sequence[Path]) -> Path:
    """Move corrupt part files into ``OUT/corrupt/`` (never overwriting); returns it."""
    aside = out / "corrupt"
    aside.mkdir(exist_ok=True)
    stamp = time.strftime("%Y%m%dT%H%M%S")
    for path in paths:
        target = aside / f"{path.name}.{stamp}"
        n = 1
        while target.exists():
            target = aside / f"{path.name}.{stamp}.{n}"
            n += 1
        os.replace(path, target)
    return aside


def _done_keys(parts: Parts, *, retry_failed: bool) -> set[str]:
    """Keys with a good part file (without those recorded with an error if ``retry_failed``)."""
    keys = set(parts.good)
    if retry_failed:
        keys -= error_keys(parts)
    return keys


def error_keys(parts: Parts, among: set[str] | None = None) -> set[str]:
    """Keys (of ``among``, default all) whose good part file records an error."""
    out = set()
    for key, path in parts.good.items():
        if among is not None and key not in among:
            continue
        row = _read_part(path)
        if row is not None and row["error"][0].as_py() is not None:
            out.add(key)
    return out


def read_flights(out: str | Path) -> pa.Table:
    """Every readable row of ``OUT/flights`` as one table (:data:`SCHEMA`).

    Corrupt part files are skipped; ``table.schema.metadata[b"tubefly.corrupt"]`` holds
    how many.
    """
    folder = flights_dir(out)
    if not folder.is_dir():
        raise ConfigError(f"sweep: {folder} does not exist (no sweep was run into {out})")
    tables, corrupt = [], 0
    for path in sorted(folder.glob(f"{_PART_PREFIX}*{_PART_SUFFIX}")):
        row = _read_part(path)
        if row is None:
            corrupt += 1
        else:
            tables.append(row)
    table = pa.concat_tables(tables) if tables else SCHEMA.empty_table()
    meta = dict(SCHEMA.metadata or {})
    meta[b"tubefly.corrupt"] = str(corrupt).encode()
    return table.replace_schema_metadata(meta)


@contextmanager
def lock_out(out: Path) -> Iterator[None]:
    """Hold ``OUT/.lock`` (exclusive ``flock``) for the block, or refuse at once.

    Raises:
        OutInUseError: another live process holds it (its ``host:pid`` in the message).
    """
    import fcntl

    path = out / ".lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            raise OutInUseError(
                f"--out: {out} is in use by another sweep ({holder}); wait for it to end "
                "or choose another folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{socket.gethostname()}:{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


class OutInUseError(RuntimeError):
    """The output folder is locked by another sweep."""


def read_manifest(out: str | Path) -> dict[str, Any] | None:
    """The manifest ``OUT/sweep.json``, or None if there is none."""
    path = Path(out) / MANIFEST_NAME
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"sweep: cannot read {path} ({err})") from None
    except (json.JSONDecodeError, RecursionError) as err:
        raise ConfigError(f"sweep: {path} is not valid JSON ({err})") from None
    _check_manifest(data, path)
    return data


def _check_manifest(data: Any, path: Path) -> None:
    """Refuse a ``sweep.json`` that is not a manifest :func:`_write_manifest` wrote."""

    def bad(what: str) -> ConfigError:
        return ConfigError(f"sweep: {path} is not a sweep manifest ({what})")

    if not isinstance(data, dict):
        raise bad(f"a {type(data).__name__}, not a table")
    for key, typ in (("name", str), ("base", str), ("axes", list), ("tasks", list)):
        if not isinstance(data.get(key), typ):
            raise bad(f"{key!r} missing or not a {typ.__name__}")
    if not isinstance(data.get("n_flights"), int) or isinstance(data.get("n_flights"), bool):
        raise bad("'n_flights' missing or not an integer")
    if not all(isinstance(a, str) for a in data["axes"]):
        raise bad("'axes' must be names")
    if not all(isinstance(t, dict) and isinstance(t.get("key"), str) for t in data["tasks"]):
        raise bad("every task needs a 'key'")
    if not isinstance(data.get("axis_values", {}), dict):
        raise bad("'axis_values' must be a table")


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
