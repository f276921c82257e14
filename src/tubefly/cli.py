"""The ``tubefly`` command.

Imports stay lazy: each command imports what it runs when it runs (``tubefly --help``
and ``import tubefly.cli`` load click and nothing of the simulator), and the commands
defined in other modules are imported only when invoked (:class:`_LazyGroup`).
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from tubefly.errors import refuse_bad_input

if TYPE_CHECKING:
    from rich.console import Console

_LAZY_COMMANDS: dict[str, tuple[str, str, str]] = {
    "world": (
        "tubefly.commands.world",
        "world",
        "Describe SCENARIO (world1, world2 or a world file): poles and bounds per section.",
    ),
    "sweep": (
        "tubefly.experiments.sweeps.commands",
        "sweep",
        "Fly every flight of the sweep SPEC (TOML) into --out, skipping those already done.",
    ),
    "sweep-report": (
        "tubefly.experiments.sweeps.commands",
        "sweep_report",
        "Success and collision rates per cell of the sweep in OUT (report.md and plots).",
    ),
}
"""Commands defined elsewhere: name -> (module, attribute, the first line of its help)."""


class _LazyGroup(click.Group):
    """A group whose commands from other modules are imported only when one is invoked.

    The listing of ``--help`` shows their help from :data:`_LAZY_COMMANDS` (a test keeps
    it equal to the commands' own).
    """

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted([*super().list_commands(ctx), *_LAZY_COMMANDS])

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in _LAZY_COMMANDS and cmd_name not in self.commands:
            module, attr, _ = _LAZY_COMMANDS[cmd_name]
            self.add_command(getattr(importlib.import_module(module), attr), cmd_name)
        return super().get_command(ctx, cmd_name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = []
        names = self.list_commands(ctx)
        limit = formatter.width - 6 - max(len(n) for n in names)
        for name in names:
            if name in _LAZY_COMMANDS and name not in self.commands:
                rows.append((name, click.Command(name, help=_LAZY_COMMANDS[name][2])))
            else:
                cmd = self.get_command(ctx, name)
                if cmd is not None and not cmd.hidden:
                    rows.append((name, cmd))
        with formatter.section("Commands"):
            formatter.write_dl([(n, c.get_short_help_str(limit)) for n, c in rows])


def _err() -> Console:
    """A rich console on stderr (rich imported on first use)."""
    from rich.console import Console

    return Console(stderr=True)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="tubefly")
def main() -> None:
    """Robust quadrotor navigation in simulation (CASC + tube-aware planning)."""


def print_summary(summary: dict[str, Any], title: str) -> None:
    """The summary as a two-column rich table."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, show_header=False)
    for key, value in summary.items():
        table.add_row(key, json.dumps(value) if not isinstance(value, str) else value)
    Console().print(table)


@main.command()
@click.argument("scenario")
@click.option("--controller", help="position loop (e.g. pid)")
@click.option("--wind", help="disturbance profile: none, constant, sine, steps, gusts")
@click.option("--seed", type=int, help="random seed of sensors and wind")
@click.option(
    "--mismatch",
    help="nominal-vs-true model preset: paper (default), harsh, exact",
)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    help="write log.parquet and summary.json here",
)
@click.option("--json", "as_json", is_flag=True, help="print only the summary JSON on stdout")
@click.option("--no-recording", is_flag=True, help="with --out: do not write flight.rrd")
@refuse_bad_input
def fly(
    scenario: str,
    controller: str | None,
    wind: str | None,
    seed: int | None,
    mismatch: str | None,
    out: Path | None,
    as_json: bool,
    no_recording: bool,
) -> None:
    """Fly SCENARIO (a shipped name such as ``hover``, or a TOML path)."""
    from tubefly.bench.warm import CompileHelper
    from tubefly.config import check_out_dir
    from tubefly.sim.loop import fly as fly_scenario
    from tubefly.sim.scenario import load_scenario

    overrides: dict[str, Any] = {}
    if controller:
        overrides["controller"] = {"kind": controller}
    if wind:
        overrides["disturbance"] = {"kind": wind}
    if seed is not None:
        overrides["seed"] = seed
    if mismatch:
        overrides["mismatch"] = mismatch
    sc = load_scenario(scenario, **overrides)
    if out is not None:
        check_out_dir(out)  # before the flight, not after it
    record = out is not None and not no_recording and _have("rerun")
    # an empty compile cache: the perception and planning kernels compile in a second
    # process while this one compiles the flight loop (tubefly.bench.warm)
    helper = CompileHelper.start_if_cold(sc)
    try:
        result = fly_scenario(
            sc,
            record_every=RECORD_EVERY if record else 0,
            before_first_frame=None if helper is None else helper.wait,
        )
    finally:
        if helper is not None:
            helper.wait()
    wrote = "log.parquet, summary.json and figures"
    if out is not None:
        from tubefly.viz.figures import flight_figures

        out.mkdir(parents=True, exist_ok=True)
        result.log.save(out / "log.parquet")
        (out / "summary.json").write_text(json.dumps(result.summary, indent=2) + "\n")
        flight_figures(result.log, out, float(sc.truth_vehicle().drag[0]))
        if record:
            from tubefly.viz.recording import record_flight

            record_flight(result.log, sc, out, events=result.events)
            wrote = "log.parquet, summary.json, flight.rrd and figures"
        elif not no_recording:
            _err().print("flight.rrd not written: pip install 'tubefly[viz]'")
    if as_json:
        click.echo(json.dumps(result.summary))
    else:
        print_summary(result.summary, f"tubefly fly {scenario}")
    if out is not None and not as_json:
        click.echo(f"wrote {wrote} to {out}")


RECORD_EVERY = 4
"""Recordings keep every 4th depth frame's cloud and planning cycle (about 15 Hz)."""


def _have(module: str) -> bool:
    """Whether an optional dependency is installed."""
    import importlib.util

    return importlib.util.find_spec(module) is not None


@main.command()
@click.argument("directory", type=click.Path(path_type=Path))
@click.option("--web", is_flag=True, help="serve rerun's web viewer (on localhost) instead")
@click.option(
    "--port",
    "web_port",
    type=click.IntRange(1, 65535),
    default=9090,
    show_default=True,
    help="HTTP port of the web viewer (with --web)",
)
def replay(directory: Path, web: bool, web_port: int) -> None:
    """Open DIRECTORY/flight.rrd (written by ``fly --out``) in rerun's viewer."""
    import sys

    from tubefly.viz.replay import replay as run_replay

    sys.exit(run_replay(directory, web, web_port=web_port, echo=lambda m: click.echo(m, err=True)))


@main.command()
@click.option("--json", "as_json", is_flag=True, help="print only a JSON object on stdout")
@click.option("--repeats", type=click.IntRange(min=10), default=200, show_default=True)
@click.option(
    "--no-cold",
    is_flag=True,
    help="skip the first flight with an empty compile cache (30-60 s)",
)
def bench(as_json: bool, repeats: int, no_cold: bool) -> None:
    """Per-component timings (medians, microseconds) and whole-flight speed."""
    from rich.console import Console
    from rich.table import Table

    from tubefly.bench import run_all

    results = run_all(repeats=repeats, cold=not no_cold)
    if as_json:
        click.echo(json.dumps(results))
        return
    table = Table(title="tubefly bench (medians)")
    table.add_column("component")
    table.add_column("value", justify="right")
    for key, value in results.items():
        table.add_row(key, f"{value:.3f}" if isinstance(value, float) else str(value))
    Console().print(table)


@main.command()
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=Path("out/reproduce"),
    show_default=True,
)
@click.option("--quick", is_flag=True, help="only the paper's runs (no SE(3), matched PID)")
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="world and noise seed, the same for every controller",
)
@click.option("--workers", type=click.IntRange(min=1), default=2, show_default=True)
@refuse_bad_input
def reproduce(out: Path, quick: bool, seed: int, workers: int) -> None:
    """Re-run the paper's experiments (Section VIII-A): figures, tables, report.html."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from tubefly.config import check_out_dir
    from tubefly.experiments.reproduce import markdown_table, paper_runs
    from tubefly.experiments.reproduce import reproduce as run_reproduction

    check_out_dir(out)
    err = _err()
    err.print(f"tubefly reproduce: seed {seed}{', quick' if quick else ''} -> {out}")
    total = len(paper_runs(seed, quick))
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=False,
    ) as bar:
        task = bar.add_task("flights", total=total)

        def progress(name: str, summary: dict[str, Any]) -> None:
            bar.console.print(f"  {name}: {summary['status']} ({summary['wall_time_s']:.1f} s)")
            bar.advance(task)

        rows = run_reproduction(out, quick=quick, seed=seed, workers=workers, progress=progress)
    click.echo(markdown_table(rows))
    click.echo(f"wrote results.json, results.md, figures and report.html to {out}")


if __name__ == "__main__":
    main()
