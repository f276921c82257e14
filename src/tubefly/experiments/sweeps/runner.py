"""Running a sweep: its flights on a local process pool or a Dask cluster, rows stored.

A flight that raises is recorded with its error (``error``: ``"Type: message"``,
``traceback``) and the sweep goes on. Flights run on a local process pool ('spawn'
context, safe with numba) or, given a scheduler address, on a Dask distributed cluster
(one task per flight; results gathered as they complete; the rows are written by the
submitting process, so workers need no access to ``OUT``, only the same tubefly).

What is stored, and how a rerun resumes: :mod:`~tubefly.experiments.sweeps.store`.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tubefly import __version__
from tubefly.errors import ConfigError
from tubefly.experiments.sweeps.keys import flight_key
from tubefly.experiments.sweeps.spec import FlightTask, SweepSpec, build_tasks
from tubefly.experiments.sweeps.store import (
    _base_row,
    _done_keys,
    _remove_stale_temporaries,
    _write_manifest,
    error_row,
    flights_dir,
    summary_columns,
    write_part,
)
from tubefly.sim.scenario import load_scenario

__all__ = ["SweepError", "SweepOutcome", "run_sweep", "run_task"]


class SweepError(RuntimeError):
    """The sweep cannot go on (a worker pool broke, a scheduler is unreachable...).

    The message is one line; the CLI prints it and exits with code 1.
    """


def run_task(task: FlightTask) -> dict[str, Any]:
    """Fly one task and return its row (:data:`SCHEMA`); never raises for a flight error.

    Loads the scenario from ``(task.base, task.overrides)``, checks that it has the key
    the task was built with (the same configuration and tubefly version as the
    submitting process), flies it and returns the row. An exception is recorded in
    ``error`` and ``traceback`` instead.
    """
    from tubefly.sim import loop

    try:
        scenario = load_scenario(task.base, **task.overrides)
        key = flight_key(scenario)
        if key != task.key:
            raise SweepError(
                f"this process (tubefly {__version__}) builds a different configuration "
                f"(key {key[:12]}) than the sweep's (key {task.key[:12]})"
            )
        result = loop.fly(scenario)
    except Exception as err:  # recorded in the row, with the traceback: nothing is lost
        return error_row(task, err, traceback.format_exc())
    row = _base_row(task)
    row.update(summary_columns(result.summary, row))
    return row


# --------------------------------------------------------------------------------------
# Execution
# --------------------------------------------------------------------------------------


@dataclass
class SweepOutcome:
    """What a run of a sweep did."""

    total: int
    """Flights in the sweep."""
    skipped: int
    """Flights already done before this run."""
    flown: int = 0
    """Flights finished (recorded) in this run."""
    errors: int = 0
    """Of those, flights recorded with an error."""
    collisions: int = 0
    """Of those, flights that ended in a collision."""
    out: Path = Path()
    """The output folder."""


class _Recorder:
    """Writes each finished row and keeps the progress display up to date."""

    def __init__(self, folder: Path, outcome: SweepOutcome, show: bool) -> None:
        self.folder = folder
        self.outcome = outcome
        self.progress: Any = None
        self.bar: Any = None
        if show:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("errors {task.fields[errors]}  collisions {task.fields[collisions]}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
            )

    def __enter__(self) -> _Recorder:
        if self.progress is not None:
            self.progress.start()
            self.bar = self.progress.add_task(
                "flights",
                total=self.outcome.total,
                completed=self.outcome.skipped,
                errors=0,
                collisions=0,
            )
        return self

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.stop()

    def record(self, row: Mapping[str, Any]) -> None:
        try:
            write_part(self.folder, row)
        except OSError as err:
            raise SweepError(
                f"sweep: cannot write {err.filename or self.folder}: {err.strerror}"
            ) from None
        o = self.outcome
        o.flown += 1
        o.errors += row.get("error") is not None
        o.collisions += row.get("status") == "COLLISION"
        if self.progress is not None:
            self.progress.update(self.bar, advance=1, errors=o.errors, collisions=o.collisions)


def _run_local(todo: Sequence[FlightTask], executor: Executor, recorder: _Recorder) -> None:
    futures: dict[Future[dict[str, Any]], FlightTask] = {
        executor.submit(run_task, task): task for task in todo
    }
    try:
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except BrokenProcessPool as err:
                raise SweepError(
                    f"sweep: a worker process died ({err}); rerun the same command to resume"
                ) from None
            except Exception as err:  # e.g. a task that cannot be pickled: keep its error
                row = error_row(futures[fut], err, "".join(traceback.format_exception(err)))
            recorder.record(row)
    finally:
        for fut in futures:
            fut.cancel()


def _connect(address: str) -> Any:
    """A Dask distributed client of the scheduler at ``address``."""
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError(
            "--scheduler: needs dask.distributed (pip install 'tubefly[sweep]')"
        ) from None
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError) as err:
        raise SweepError(f"--scheduler: cannot connect to {address} ({err})") from None


def _run_dask(todo: Sequence[FlightTask], client: Any, recorder: _Recorder) -> None:
    from distributed import as_completed as dask_as_completed

    try:
        futures = {
            client.submit(run_task, task, key=f"tubefly-flight-{task.key}"): task for task in todo
        }
        for fut in dask_as_completed(list(futures)):
            task = futures[fut]
            if fut.status == "finished":
                row = fut.result()
            elif fut.status == "error":  # e.g. KilledWorker: the flight took workers down
                err = fut.exception()
                row = error_row(task, err, "".join(traceback.format_exception(err)))
            else:  # cancelled or lost: the flight did not run; leave it to a rerun
                raise SweepError(
                    f"--scheduler: flight {task.key[:12]} was {fut.status} (scheduler or "
                    "connection lost?); rerun the same command to resume"
                )
            recorder.record(row)
            fut.release()
    finally:
        client.close()


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    executor: Executor | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    tasks: Sequence[FlightTask] | None = None,
) -> SweepOutcome:
    """Run (or resume) a sweep into ``out``; see the module docstring.

    Args:
        spec: the sweep.
        out: output folder (created).
        workers: size of the local process pool (default ``os.cpu_count()``).
        scheduler: address of a Dask scheduler (``tcp://host:port``): run there instead.
        executor: run on this ``concurrent.futures`` executor instead (tests, embedding).
        retry_failed: also rerun flights recorded with an error.
        progress: show a progress bar on stderr.
        tasks: the tasks if already built (default :func:`build_tasks` of ``spec``).

    Raises:
        ConfigError: a refused spec value (before any flight runs).
        SweepError: the pool broke or the scheduler cannot be reached (finished flights
            are kept; rerun to resume).
    """
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: must be >= 1 (got {workers})")
    if scheduler is not None and (workers is not None or executor is not None):
        raise ConfigError("--scheduler: cannot be combined with --workers")
    tasks = build_tasks(spec) if tasks is None else tasks
    out = Path(out)
    folder = flights_dir(out)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _remove_stale_temporaries(out)
        _remove_stale_temporaries(folder)
        _write_manifest(out, spec, tasks)
    except OSError as err:
        raise SweepError(f"--out: cannot write {err.filename or out}: {err.strerror}") from None
    done = _done_keys(folder, retry_failed=retry_failed)
    todo = [t for t in tasks if t.key not in done]
    outcome = SweepOutcome(total=len(tasks), skipped=len(tasks) - len(todo), out=out)
    if not todo:
        return outcome
    client = _connect(scheduler) if scheduler is not None else None
    with _Recorder(folder, outcome, progress) as recorder:
        if client is not None:
            _run_dask(todo, client, recorder)
        elif executor is not None:
            _run_local(todo, executor, recorder)
        else:
            n = min(workers or os.cpu_count() or 1, len(todo))
            context = multiprocessing.get_context("spawn")
            pool = ProcessPoolExecutor(max_workers=n, mp_context=context)
            try:
                _run_local(todo, pool, recorder)
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
    return outcome
