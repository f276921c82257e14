"""The ``tubefly sweep`` and ``tubefly sweep-report`` commands.

``tubefly sweep SPEC.toml --out DIR [--workers N | --scheduler tcp://HOST:PORT]
[--retry-failed] [--dry-run] [--quiet]`` runs (or resumes) the sweep of a spec
(:mod:`tubefly.experiments.sweeps`) into ``DIR``; ``tubefly sweep-report DIR [--no-plots]``
writes ``DIR/report.md`` (also printed) and ``DIR/success_vs_<axis>.png``
(:mod:`tubefly.experiments.sweeps.report`).

Register them on the CLI group with ``main.add_command(sweep)`` and
``main.add_command(sweep_report)``. Without the CLI:
``python -m tubefly.experiments.sweeps.commands sweep SPEC --out DIR``.

Exit codes: 0 done, every flight of the sweep recorded without an error; 1 the sweep
could not go on (:class:`~tubefly.experiments.sweeps.runner.SweepError`: ``--out`` in use
by another sweep, a scheduler lost...; finished flights are kept, rerun to resume); 2
refused input (one line on stderr, nothing written); 3 done, but some flights are
recorded with an error (their count on stderr; ``--retry-failed`` flies them again); 130
interrupted.
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from tubefly.config import check_out_dir
from tubefly.errors import ConfigError, refuse_bad_input

__all__ = ["standalone", "sweep", "sweep_report"]


def _one_line_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """ConfigError -> one line on stderr and exit 2; SweepError -> one line and exit 1."""

    @refuse_bad_input
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from tubefly.experiments.sweeps.runner import SweepError

        try:
            return fn(*args, **kwargs)
        except SweepError as err:
            click.echo(f"error: {err}", err=True)
            sys.exit(1)
        except KeyboardInterrupt:
            click.echo("interrupted: finished flights are kept; rerun to resume", err=True)
            sys.exit(130)

    return wrapper


@click.command("sweep")
@click.argument("spec", type=click.Path(path_type=Path))
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="Output folder (flights/part-<key>.parquet, sweep.json); reused to resume.",
)
@click.option(
    "--workers",
    type=int,
    default=None,
    help="Local worker processes (default: the core count).",
)
@click.option(
    "--scheduler",
    metavar="tcp://HOST:PORT",
    default=None,
    help="Run the flights on this Dask scheduler instead of a local pool.",
)
@click.option("--retry-failed", is_flag=True, help="Also rerun flights recorded with an error.")
@click.option("--dry-run", is_flag=True, help="Validate every flight and say what would run.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@_one_line_errors
def sweep(
    spec: Path,
    out: Path,
    workers: int | None,
    scheduler: str | None,
    retry_failed: bool,
    dry_run: bool,
    quiet: bool,
) -> None:
    """Fly every flight of the sweep SPEC (TOML) into --out, skipping those already done."""
    from tubefly.experiments.sweeps.runner import check_scheduler_address, run_sweep
    from tubefly.experiments.sweeps.spec import build_tasks, load_spec

    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: must be >= 1 (got {workers})")
    if scheduler is not None:
        check_scheduler_address(scheduler)
    if not dry_run:
        check_out_dir(out)
    parsed = load_spec(spec)
    if parsed.n_flights >= 1000 and sys.stderr.isatty():  # building takes a while
        click.echo(f"{parsed.name}: validating {parsed.n_flights} flights ...", err=True)
    tasks = build_tasks(parsed)
    axes = ", ".join(f"{a} x{len(v)}" for a, v in parsed.axes.items()) or "no axes"
    if dry_run:
        click.echo(f"{parsed.name}: {len(tasks)} flights of base {parsed.base!r} ({axes}); valid")
        return
    t0 = time.perf_counter()
    outcome = run_sweep(
        parsed,
        out,
        workers=workers,
        scheduler=scheduler,
        retry_failed=retry_failed,
        progress=not quiet,
        tasks=tasks,
    )
    wall = time.perf_counter() - t0
    per = f" (one every {wall / outcome.flown:.2f} s)" if outcome.flown else ""
    corrupt = (
        f"; {outcome.corrupt} corrupt part files moved to {out / 'corrupt'} and flown again"
        if outcome.corrupt
        else ""
    )
    click.echo(
        f"{parsed.name}: {outcome.total} flights ({axes}): {outcome.skipped} already done, "
        f"{outcome.flown} flown in {wall:.1f} s{per}; {outcome.errors} with an error, "
        f"{outcome.collisions} collisions{corrupt} -> {out / 'flights'}"
    )
    if outcome.errors_total:
        click.echo(
            f"error: {outcome.errors_total} of {outcome.total} flights are recorded with an "
            "error (column 'error'); rerun with --retry-failed to fly them again",
            err=True,
        )
        sys.exit(3)


@click.command("sweep-report")
@click.argument("out", type=click.Path(path_type=Path))
@click.option("--no-plots", is_flag=True, help="Write only report.md.")
@_one_line_errors
def sweep_report(out: Path, no_plots: bool) -> None:
    """Success and collision rates per cell of the sweep in OUT (report.md and plots)."""
    from tubefly.experiments.sweeps.report import write_report

    report = write_report(out, plots=not no_plots)
    click.echo(report.markdown, nl=False)
    click.echo(f"wrote {report.path}" + "".join(f", {p.name}" for p in report.plots))


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def standalone() -> None:
    """Sweep commands without the tubefly CLI.

    Run as ``python -m tubefly.experiments.sweeps.commands``.
    """


standalone.add_command(sweep)
standalone.add_command(sweep_report)

if __name__ == "__main__":
    standalone()
