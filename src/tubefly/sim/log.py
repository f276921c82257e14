"""The flight log: every channel at the log rate, saved to and loaded from Parquet.

A channel has a name, a unit, a frame (or ``-``) and a width (1 for scalars, 3 for
vectors, 4 for quaternions and motors). In Parquet each component is one float64
column, ``name`` for scalars or ``name[i]`` otherwise, whose field metadata holds
``unit``, ``frame``, ``channel`` and ``component``; the file metadata holds the
summary (JSON). :meth:`FlightLog.load` gives back an equal object.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from tubefly.errors import ConfigError


@dataclass(frozen=True)
class Channel:
    """Description of one logged quantity."""

    name: str
    unit: str
    width: int = 1
    frame: str = "-"


@dataclass
class FlightLog:
    """Logged channels, each an (n, width) float64 array (n samples at the log rate)."""

    channels: dict[str, Channel] = field(default_factory=dict)
    data: dict[str, np.ndarray] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        """(n,) for scalars, (n, width) otherwise."""
        arr = self.data[name]
        return arr[:, 0] if self.channels[name].width == 1 else arr

    def __len__(self) -> int:
        return 0 if not self.data else len(next(iter(self.data.values())))

    def to_table(self) -> pa.Table:
        """An Arrow table with units and frames in the column metadata."""
        fields, arrays = [], []
        for name, ch in self.channels.items():
            arr = self.data[name]
            for k in range(ch.width):
                col = name if ch.width == 1 else f"{name}[{k}]"
                meta = {"unit": ch.unit, "frame": ch.frame, "channel": name, "component": str(k)}
                fields.append(pa.field(col, pa.float64(), metadata=meta))
                arrays.append(pa.array(np.ascontiguousarray(arr[:, k])))
        schema = pa.schema(fields, metadata={"tubefly.summary": json.dumps(self.summary)})
        return pa.Table.from_arrays(arrays, schema=schema)

    def save(self, path: str | Path) -> None:
        """Write Parquet atomically (temporary file in the same folder, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".parquet.tmp")
        os.close(fd)
        try:
            pq.write_table(self.to_table(), tmp)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    @classmethod
    def load(cls, path: str | Path) -> FlightLog:
        """Read a log written by :meth:`save`.

        Vectors are rebuilt from each column's ``channel`` and ``component`` metadata, not
        from the column order, so a file whose columns were reordered loads the same.

        Raises:
            ConfigError: the file is not a tubefly log (a column without the metadata,
                a missing or repeated component), in one line naming the column.
        """
        table = pq.read_table(path)
        log = cls()
        meta = table.schema.metadata or {}
        try:
            log.summary = json.loads(meta.get(b"tubefly.summary", b"{}"))
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise ConfigError(f"log: {Path(path).name}: the summary metadata is not JSON") from None
        parts: dict[str, dict[int, np.ndarray]] = {}
        for fld, col in zip(table.schema, table.columns, strict=True):
            m = {k.decode(): v.decode() for k, v in (fld.metadata or {}).items()}
            missing = [k for k in ("channel", "unit", "frame", "component") if k not in m]
            if missing:
                raise ConfigError(f"log.{fld.name}: no {missing[0]!r} metadata (not a tubefly log)")
            name = m["channel"]
            try:
                k = int(m["component"])
            except ValueError:
                raise ConfigError(
                    f"log.{fld.name}: component {m['component']!r} is not an integer"
                ) from None
            if name not in log.channels:
                log.channels[name] = Channel(name, m["unit"], 0, m["frame"])
                parts[name] = {}
            if k in parts[name]:
                raise ConfigError(f"log.{fld.name}: component {k} of {name!r} appears twice")
            parts[name][k] = col.to_numpy()
        for name, comps in parts.items():
            if sorted(comps) != list(range(len(comps))):
                raise ConfigError(
                    f"log.{name}: components {sorted(comps)} (expected 0..{len(comps) - 1})"
                )
            ch = log.channels[name]
            log.channels[name] = Channel(ch.name, ch.unit, len(comps), ch.frame)
            log.data[name] = np.column_stack([comps[i] for i in range(len(comps))])
        return log


class LogRecorder:
    """A preallocated buffer that the loop fills at the log rate.

    One (capacity, columns) array, the channels' columns side by side in their order
    (``columns``), so the compiled loop writes whole rows (:mod:`tubefly.sim.kernel`).
    """

    def __init__(self, channels: list[Channel], capacity: int) -> None:
        self.channels = {ch.name: ch for ch in channels}
        self.columns: dict[str, slice] = {}
        j = 0
        for ch in channels:
            self.columns[ch.name] = slice(j, j + ch.width)
            j += ch.width
        self.buffer = np.full((capacity, j), np.nan)
        self.n = 0

    def reserve(self, rows: int) -> None:
        """Make room for ``rows`` more samples (new rows NaN)."""
        need = self.n + rows - self.buffer.shape[0]
        if need > 0:
            more = np.full((max(need, self.buffer.shape[0]), self.buffer.shape[1]), np.nan)
            self.buffer = np.vstack([self.buffer, more])

    def record(self, values: dict[str, Any]) -> None:
        """Append one sample; channels missing from ``values`` stay NaN."""
        i = self.n
        self.reserve(1)
        row = self.buffer[i]
        for name, value in values.items():
            row[self.columns[name]] = value
        self.n = i + 1

    def finish(self, summary: dict[str, Any]) -> FlightLog:
        """The samples recorded so far, as a :class:`FlightLog`."""
        n = self.n
        data = {name: self.buffer[:n, sl].copy() for name, sl in self.columns.items()}
        return FlightLog(channels=dict(self.channels), data=data, summary=summary)
