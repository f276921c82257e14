"""The ``tubefly world`` command: describe (and draw) a preset world or a world file.

``tubefly world SCENARIO [--seed N] [--json] [--out DIR] [--save FILE]``, where SCENARIO
is ``world1``, ``world2`` (paper Figs. 4 and 5, generated with ``--seed``) or the path of
a world file (format: :mod:`tubefly.world.forest`). Prints the pole count and bounds of
each section as a table, or with ``--json`` only one JSON object on stdout
(:meth:`World.summary`, plus ``figure`` / ``saved`` paths when written). ``--out DIR``
draws a top-down figure ``DIR/<name>_top.png``; ``--save FILE`` writes the world as a world
file (a starting point for a forest of one's own). A refused input prints one line on
stderr and exits with code 2.
"""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from tubefly.config import check_out_dir
from tubefly.errors import ConfigError, refuse_bad_input
from tubefly.viz.world_figure import plot_world
from tubefly.world.forest import World, resolve_world, save_world


def _print_table(world: World) -> None:
    from rich.console import Console
    from rich.table import Table

    s = world.summary()
    b = s["bounds"]
    seed = "" if world.seed is None else f" (seed {world.seed})"
    table = Table(title=f"{world.name}{seed}: {s['n_poles']} poles")
    for col, justify in (
        ("section", "left"),
        ("x (m)", "right"),
        ("y (m)", "right"),
        ("area (m^2)", "right"),
        ("poles", "right"),
        ("intended", "right"),
        ("density (1/m^2)", "right"),
    ):
        table.add_column(col, justify=justify)
    for sec in s["sections"]:
        intended = sec["n_poles_intended"]
        table.add_row(
            sec["name"],
            f"[{sec['x_min']:g}, {sec['x_max']:g}]",
            f"[{sec['y_min']:g}, {sec['y_max']:g}]",
            f"{sec['area_m2']:g}",
            str(sec["n_poles"]),
            "-" if intended is None else str(intended),
            f"{sec['n_poles'] / sec['area_m2']:.3f}",
        )
    console = Console()
    console.print(table)
    console.print(
        f"start {np.round(world.start, 3).tolist()} m, goal {np.round(world.goal, 3).tolist()}"
        f" m, {s['goal_distance_m']:.2f} m apart (horizontal); bounds x [{b['x_min']:g}, "
        f"{b['x_max']:g}], y [{b['y_min']:g}, {b['y_max']:g}], z [{b['z_min']:g}, "
        f"{b['z_max']:g}] m",
        highlight=False,
    )


@click.command("world")
@click.argument("scenario")
@click.option("--seed", type=int, default=0, show_default=True, help="Generator seed (presets).")
@click.option("--json", "as_json", is_flag=True, help="Print only a JSON object on stdout.")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path),
    default=None,
    help="Directory for a top-down PNG figure of the world.",
)
@click.option(
    "--save",
    "save_path",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the world to this world file (.toml or .json).",
)
@refuse_bad_input
def world(
    scenario: str, seed: int, as_json: bool, out_dir: Path | None, save_path: Path | None
) -> None:
    """Describe SCENARIO (world1, world2 or a world file): poles and bounds per section."""
    if seed < 0:
        raise ConfigError(f"--seed: must be >= 0 (got {seed})")
    if out_dir is not None:
        check_out_dir(out_dir)
    if save_path is not None and save_path.is_dir():
        raise ConfigError(f"--save: {save_path} is a folder, not a file")
    try:
        w = resolve_world(scenario, seed)
        summary = w.summary()
        if save_path is not None:
            summary["saved"] = str(save_world(w, save_path))
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            summary["figure"] = str(plot_world(w, out_dir / f"{w.name}_top.png"))
    except OSError as err:
        raise ConfigError(f"world: cannot write {err.filename}: {err.strerror}") from None
    if as_json:
        click.echo(json.dumps(summary))
        return
    _print_table(w)
    for key in ("saved", "figure"):
        if key in summary:
            click.echo(f"{key}: {summary[key]}")
