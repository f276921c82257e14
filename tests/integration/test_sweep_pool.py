"""Facts about the sweep's process pool: its workers fly many flights each, so process
start, imports and the loading (or compiling) of the kernels are paid once per worker,
not once per flight."""

from __future__ import annotations

import os
import threading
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


def _key_row(task: _Task) -> dict[str, Any]:
    return {"key": task.key}


def test_a_round_of_thousands_of_flights_does_not_stall_on_its_start_reports() -> None:
    """Each worker reports each flight's start through a pipe; undrained until the end,
    its buffer filled after about 780 flight keys and the workers blocked for ever (a
    1,300-flight sweep stopped at 1,284 with idle workers). 2,000 stand-in flights with
    keys as long as real ones all finish."""
    rows = _Rows()
    tasks = [_Task(f"{i:064x}") for i in range(2000)]
    done: list[object] = []
    worker = threading.Thread(
        target=lambda: done.append(runner._pool_round(tasks, 2, rows, _key_row)), daemon=True
    )
    worker.start()
    worker.join(timeout=90.0)
    assert not worker.is_alive(), f"stalled after {len(rows.recorded)} of 2000 flights"
    assert done == [None] and len(rows.recorded) == 2000
