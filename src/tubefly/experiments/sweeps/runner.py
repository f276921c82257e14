"""Running a sweep: its flights on a local process pool or a Dask cluster, rows stored.

A flight that raises is recorded with its error (``error``: ``"Type: message"``,
``traceback``) and the sweep goes on. Flights run on a local process pool ('spawn'
context, safe with numba) or, given a scheduler address, on a Dask distributed cluster
(one task per flight; results gathered as they complete; the rows are written by the
submitting process, so workers need no access to ``OUT``, nor to any input file: each
task carries its flight's :class:`~tubefly.sim.scenario.FlightInputs`, and the worker
checks that it derives the same key, i.e. runs the same tubefly sources).

Faults of the machinery, and what happens:

- The sweep process dies (kill -9): the pool's workers notice that their parent is gone
  (a watchdog thread in each) and exit within a fraction of a second; a Dask flight
  whose client is gone is cancelled by the scheduler, and the flight, asked once per
  simulated second, stops (:class:`~tubefly.sim.loop.FlightAbortedError`).
- A pool worker dies (killed, out of memory, a crash in compiled code): the pool is
  rebuilt and the unfinished flights go on; a flight that was running each time a pool
  broke twice is flown alone, and recorded with a ``WorkerDiedError`` if it takes that
  worker down too.
- Two sweeps into one ``OUT``: the second is refused (:func:`~.store.lock_out`).
- Corrupt part files: moved aside and flown again (:mod:`~tubefly.experiments.sweeps.store`).
"""

from __future__ import annotations

import multiprocessing
import os
import re
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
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
    OutInUseError,
    _base_row,
    _done_keys,
    _remove_stale_temporaries,
    _write_manifest,
    error_keys,
    error_row,
    flights_dir,
    lock_out,
    move_aside,
    scan_parts,
    summary_columns,
    write_part,
)
from tubefly.sim.scenario import load_inputs

__all__ = ["SweepError", "SweepOutcome", "WorkerDiedError", "run_sweep", "run_task"]


class SweepError(RuntimeError):
    """The sweep cannot go on (a scheduler is unreachable, OUT is in use...).

    The message is one line; the CLI prints it and exits with code 1.
    """


class WorkerDiedError(RuntimeError):
    """The worker process flying this flight died, also when it flew alone."""


def run_task(task: FlightTask, should_stop: Callable[[], bool] | None = None) -> dict[str, Any]:
    """Fly one task and return its row (:data:`SCHEMA`); never raises for a flight error.

    Flies the task's shipped inputs (or, for a task built without them, loads
    ``(task.base, task.overrides)``), after checking that they give the key the task was
    built with (the same configuration, file contents, version and sources as the
    submitting process). An exception is recorded in ``error`` and ``traceback``.
    ``should_stop``: see :meth:`tubefly.sim.loop.Flight.run`.
    """
    from tubefly.sim import loop

    try:
        inputs = task.inputs
        if inputs is None:
            inputs = load_inputs(task.base, **task.overrides)
        key = flight_key(inputs)
        if key != task.key:
            raise SweepError(
                f"this process (tubefly {__version__}) builds a different configuration "
                f"(key {key[:12]}) than the sweep's (key {task.key[:12]}): other sources?"
            )
        result = loop.fly(
            inputs.scenario,
            truth=inputs.truth_vehicle(),
            world=inputs.world(),
            should_stop=should_stop,
        )
    except Exception as err:  # recorded in the row, with the traceback: nothing is lost
        return error_row(task, err, traceback.format_exc())
    row = _base_row(task)
    row.update(summary_columns(result.summary, row))
    return row


# --------------------------------------------------------------------------------------
# Worker side: orphan watchdog, start reports, Dask cancellation
# --------------------------------------------------------------------------------------

_STARTED: Any = None
"""The pool worker's queue of started flights (set by :func:`_init_pool_worker`)."""


def _watch_parent(parent_pid: int, period_s: float = 0.2) -> None:
    """Exit this process as soon as its parent is gone (orphans fly for nobody)."""
    while True:
        time.sleep(period_s)
        if os.getppid() != parent_pid:
            os._exit(70)


def _init_pool_worker(parent_pid: int, started: Any) -> None:
    """Initializer of a pool worker: the orphan watchdog and the start queue."""
    global _STARTED
    _STARTED = started
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()


def _pool_run_task(task: FlightTask) -> dict[str, Any]:
    """:func:`run_task` in a pool worker."""
    return run_task(task)


def _report_and_run(
    task_fn: Callable[[FlightTask], dict[str, Any]], task: FlightTask
) -> dict[str, Any]:
    """Report the start of ``task`` to the sweep process, then run ``task_fn`` on it."""
    if _STARTED is not None:
        _STARTED.put(task.key)
    return task_fn(task)


def _dask_run_task(task: FlightTask) -> dict[str, Any]:
    """:func:`run_task` on a Dask worker: the flight stops if its task is cancelled.

    The scheduler cancels the tasks of a client that is gone (the sweep was killed);
    the worker then marks the running task cancelled, which the flight sees within a
    simulated second.
    """
    should_stop = None
    try:
        from distributed import get_worker

        worker = get_worker()
        key = worker.get_current_task()

        def should_stop() -> bool:
            ts = worker.state.tasks.get(key)
            return ts is None or ts.state in ("cancelled", "released", "forgotten")

    except Exception:  # not on a Dask worker (e.g. a test): fly without the check
        should_stop = None
    return run_task(task, should_stop)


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
    corrupt: int = 0
    """Corrupt part files moved aside (their flights flown again)."""
    errors_total: int = 0
    """Flights of the sweep recorded with an error, this run's and earlier ones'."""
    pool_restarts: int = 0
    """Times the local pool was rebuilt after a worker died."""
    out: Path = Path()
    """The output folder."""


class _Recorder:
    """Writes each finished row and keeps the progress display up to date."""

    def __init__(self, folder: Path, outcome: SweepOutcome, show: bool) -> None:
        self.folder = folder
        self.outcome = outcome
        self.progress: Any = None
        self.bar: Any = None
        self.recorded: set[str] = set()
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
        self.recorded.add(str(row["key"]))
        o = self.outcome
        o.flown += 1
        o.errors += row.get("error") is not None
        o.collisions += row.get("status") == "COLLISION"
        if self.progress is not None:
            self.progress.update(self.bar, advance=1, errors=o.errors, collisions=o.collisions)


def _run_local(todo: Sequence[FlightTask], executor: Executor, recorder: _Recorder) -> None:
    """The tasks on a given executor (no recovery: a broken executor ends the sweep)."""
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


def _pool_round(
    tasks: Sequence[FlightTask],
    workers: int,
    recorder: _Recorder,
    task_fn: Callable[[FlightTask], dict[str, Any]],
) -> set[str] | None:
    """Fly ``tasks`` on a fresh pool; None if all finished, else the keys that had started.

    Started: reported by a worker, not recorded when the pool broke.
    """
    context = multiprocessing.get_context("spawn")
    started_q = context.SimpleQueue()
    pool = ProcessPoolExecutor(
        max_workers=max(1, min(workers, len(tasks))),
        mp_context=context,
        initializer=_init_pool_worker,
        initargs=(os.getpid(), started_q),
    )
    started: set[str] = set()
    broke = False
    try:
        futures = {pool.submit(_report_and_run, task_fn, task): task for task in tasks}
        for fut in as_completed(futures):
            # drained as the flights finish: the queue is a pipe, and with its buffer
            # full (about 780 keys) the workers block on their next report for ever
            while not started_q.empty():
                started.add(started_q.get())
            try:
                row = fut.result()
            except BrokenProcessPool:
                broke = True
                break
            except Exception as err:  # e.g. a task that cannot be pickled: keep its error
                row = error_row(futures[fut], err, "".join(traceback.format_exception(err)))
            recorder.record(row)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        while not started_q.empty():
            started.add(started_q.get())
        started_q.close()
    if not broke:
        return None
    return started - recorder.recorded


def _run_pool(
    todo: Sequence[FlightTask],
    workers: int,
    recorder: _Recorder,
    outcome: SweepOutcome,
    task_fn: Callable[[FlightTask], dict[str, Any]] = _pool_run_task,
) -> None:
    """The tasks on a local process pool, rebuilt when a worker dies (module docstring)."""
    suspicion: Counter[str] = Counter()
    remaining = list(todo)
    blind = 0  # rounds broken before any flight had started
    while remaining:
        alone = [t for t in remaining if suspicion[t.key] >= 2]
        for task in alone:  # each suspect alone: a pool it breaks again is its own doing
            if _pool_round([task], 1, recorder, task_fn) is not None:
                outcome.pool_restarts += 1
                err = WorkerDiedError(
                    "the worker process died while flying this flight, also when it "
                    "flew alone (a crash in compiled code, or out of memory?)"
                )
                recorder.record(error_row(task, err, None))
        remaining = [t for t in remaining if t.key not in recorder.recorded]
        if not remaining:
            return
        started = _pool_round(remaining, workers, recorder, task_fn)
        if started is None:
            return
        outcome.pool_restarts += 1
        blind = 0 if started else blind + 1
        if blind >= 3:
            raise SweepError(
                "sweep: worker processes die before they fly (out of memory?); finished "
                "flights are kept, rerun the same command to resume"
            )
        for key in started:
            suspicion[key] += 1
        remaining = [t for t in remaining if t.key not in recorder.recorded]


_ADDRESS = re.compile(r"^(tcp|tls|ucx|inproc|ws|wss)://[^\s/:]+(:\d{1,5})?/?$")


def check_scheduler_address(address: str) -> None:
    """Refuse what is not a Dask scheduler address (``tcp://HOST:PORT``...), in one line."""
    if not _ADDRESS.match(address):
        raise ConfigError(
            f"--scheduler: {address[:80]!r} is not a scheduler address "
            "(expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786)"
        )


def _quiet_distributed() -> None:
    """Silence distributed's own logging (its tracebacks when a scheduler dies).

    The sweep says in one line what went wrong; distributed configures its loggers
    (and their handlers) itself, so each is disabled by name.
    """
    import logging

    names = [*logging.root.manager.loggerDict, "distributed", "tornado", "asyncio"]
    for name in names:
        if name.split(".")[0] in ("distributed", "tornado", "asyncio"):
            logger = logging.getLogger(name)
            logger.setLevel(logging.CRITICAL + 1)
            logger.disabled = True


def _connect(address: str) -> Any:
    """A Dask distributed client of the scheduler at ``address``."""
    check_scheduler_address(address)
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError(
            "--scheduler: needs dask.distributed (pip install 'tubefly[sweep]')"
        ) from None
    _quiet_distributed()
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as err:
        raise SweepError(f"--scheduler: cannot connect to {address} ({err})") from None


def _run_dask(todo: Sequence[FlightTask], client: Any, recorder: _Recorder) -> None:
    from distributed import as_completed as dask_as_completed

    try:
        futures = {
            client.submit(_dask_run_task, task, key=f"tubefly-flight-{task.key}"): task
            for task in todo
        }
        for fut in dask_as_completed(list(futures)):
            task = futures[fut]
            try:
                status = fut.status
                if status == "finished":
                    row = fut.result()
                elif status == "error":  # e.g. KilledWorker: the flight took workers down
                    err = fut.exception()
                    row = error_row(task, err, "".join(traceback.format_exception(err)))
                else:
                    raise SweepError(status)
            except (OSError, TimeoutError, SweepError) as err:
                # cancelled or lost: the flight did not run; leave it to a rerun
                raise SweepError(
                    f"--scheduler: flight {task.key[:12]} was {err} (scheduler or connection "
                    "lost?); rerun the same command to resume"
                ) from None
            recorder.record(row)
            fut.release()
    finally:
        try:
            client.close(timeout=5)
        except Exception:  # the scheduler is gone: nothing to close cleanly
            pass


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
        ConfigError: a refused spec value or option (before any flight runs).
        SweepError: ``out`` is in use or cannot be written, or the scheduler cannot be
            reached (finished flights are kept; rerun to resume).
    """
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: must be >= 1 (got {workers})")
    if scheduler is not None and (workers is not None or executor is not None):
        raise ConfigError("--scheduler: cannot be combined with --workers")
    if scheduler is not None:
        check_scheduler_address(scheduler)
    tasks = build_tasks(spec) if tasks is None else tasks
    out = Path(out)
    folder = flights_dir(out)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with lock_out(out):
            return _run_locked(
                spec, out, folder, tasks, workers, scheduler, executor, retry_failed, progress
            )
    except OutInUseError as err:
        raise SweepError(str(err)) from None
    except OSError as err:
        raise SweepError(f"--out: cannot write {err.filename or out}: {err.strerror}") from None


def _run_locked(
    spec: SweepSpec,
    out: Path,
    folder: Path,
    tasks: Sequence[FlightTask],
    workers: int | None,
    scheduler: str | None,
    executor: Executor | None,
    retry_failed: bool,
    progress: bool,
) -> SweepOutcome:
    """:func:`run_sweep` once ``OUT`` is locked."""
    _remove_stale_temporaries(out)
    _remove_stale_temporaries(folder)
    _write_manifest(out, spec, tasks)
    parts = scan_parts(folder)
    if parts.corrupt:
        move_aside(out, parts.corrupt)
    done = _done_keys(parts, retry_failed=retry_failed)
    todo = [t for t in tasks if t.key not in done]
    outcome = SweepOutcome(
        total=len(tasks), skipped=len(tasks) - len(todo), corrupt=len(parts.corrupt), out=out
    )
    if todo:
        client = _connect(scheduler) if scheduler is not None else None
        with _Recorder(folder, outcome, progress) as recorder:
            if client is not None:
                _run_dask(todo, client, recorder)
            elif executor is not None:
                _run_local(todo, executor, recorder)
            else:
                n = min(workers or os.cpu_count() or 1, len(todo))
                _run_pool(todo, n, recorder, outcome)
    keys = {t.key for t in tasks}
    outcome.errors_total = len(error_keys(scan_parts(folder), keys))
    return outcome
