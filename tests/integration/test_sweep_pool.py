"""Facts about the sweep's process pool: its workers fly many flights each, so process
start, imports and the loading (or compiling) of the kernels are paid once per worker,
not once per flight."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from tubefly.experiments.sweeps import runner


@dataclass(frozen=True)
class _Task:
    key: str


def _pid_of_flight(task: _Task) -> dict[str, Any]:
    """A stand-in flight: the imports of a real one, and the worker's process id."""
    import tubefly.sim.loop  # noqa: F401

    return {"key": task.key, "pid": os.getpid()}


class _Rows:
    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []
        self.recorded: set[str] = set()

    def record(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        self.recorded.add(row["key"])


def test_two_workers_fly_twelve_flights_in_at_most_two_processes() -> None:
    rows = _Rows()
    assert runner._pool_round([_Task(f"k{i}") for i in range(12)], 2, rows, _pid_of_flight) is None
    assert rows.recorded == {f"k{i}" for i in range(12)}
    # no process per flight: the pool's (at most) two workers flew all twelve; which
    # worker takes how many depends on scheduling (an idle machine's first worker may
    # take them all before the second has started)
    assert 1 <= len({r["pid"] for r in rows.rows}) <= 2
