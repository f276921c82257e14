"""The ``tubefly`` command."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from tubefly.errors import refuse_bad_input

_err = Console(stderr=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="tubefly")
def main() -> None:
    """Robust quadrotor navigation in simulation (CASC + tube-aware planning)."""


def print_summary(summary: dict[str, Any], title: str) -> None:
    """The summary as a two-column rich table."""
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
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    help="write log.parquet and summary.json here",
)
@click.option("--json", "as_json", is_flag=True, help="print only the summary JSON on stdout")
@refuse_bad_input
def fly(
    scenario: str,
    controller: str | None,
    wind: str | None,
    seed: int | None,
    out: Path | None,
    as_json: bool,
) -> None:
    """Fly SCENARIO (a shipped name such as ``hover``, or a TOML path)."""
    from tubefly.sim.loop import fly as fly_scenario
    from tubefly.sim.scenario import load_scenario

    overrides: dict[str, Any] = {}
    if controller:
        overrides["controller"] = {"kind": controller}
    if wind:
        overrides["disturbance"] = {"kind": wind}
    if seed is not None:
        overrides["seed"] = seed
    sc = load_scenario(scenario, **overrides)
    result = fly_scenario(sc)
    if out is not None:
        from tubefly.viz.figures import flight_figures

        out.mkdir(parents=True, exist_ok=True)
        result.log.save(out / "log.parquet")
        (out / "summary.json").write_text(json.dumps(result.summary, indent=2) + "\n")
        flight_figures(result.log, out, float(sc.truth_vehicle().drag[0]))
    if as_json:
        click.echo(json.dumps(result.summary))
    else:
        print_summary(result.summary, f"tubefly fly {scenario}")
    if out is not None and not as_json:
        click.echo(f"wrote log.parquet, summary.json and figures to {out}")


@main.command()
@click.option("--json", "as_json", is_flag=True, help="print only a JSON object on stdout")
@click.option("--repeats", type=click.IntRange(min=10), default=200, show_default=True)
def bench(as_json: bool, repeats: int) -> None:
    """Per-component timings (medians, microseconds) and whole-flight speed."""
    from tubefly.bench import run_all

    results = run_all(repeats=repeats)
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
    type=click.Path(file_okay=False, path_type=Path),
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
    """Re-run the paper's experiments (Section VIII-A): figures and tables."""
    from tubefly.experiments.reproduce import markdown_table
    from tubefly.experiments.reproduce import reproduce as run_reproduction

    def progress(name: str, summary: dict[str, Any]) -> None:
        _err.print(f"  {name}: {summary['status']} ({summary['wall_time_s']:.1f} s)")

    _err.print(f"tubefly reproduce: seed {seed}{', quick' if quick else ''} -> {out}")
    rows = run_reproduction(out, quick=quick, seed=seed, workers=workers, progress=progress)
    click.echo(markdown_table(rows))
    click.echo(f"wrote results.json, results.md and figures to {out}")


def _register_subcommands() -> None:
    from tubefly.commands.world import world
    from tubefly.experiments.sweeps.commands import sweep, sweep_report

    main.add_command(world)
    main.add_command(sweep)
    main.add_command(sweep_report)


_register_subcommands()

if __name__ == "__main__":
    main()
