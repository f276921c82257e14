"""Monte Carlo sweeps: a spec, its flights, their execution and their storage.

- :mod:`~tubefly.experiments.sweeps.keys`: a flight's key (:func:`flight_key`).
- :mod:`~tubefly.experiments.sweeps.spec`: the spec (TOML -> :class:`SweepSpec`), its
  axes and its flights (:func:`build_tasks` -> :class:`FlightTask`).
- :mod:`~tubefly.experiments.sweeps.store`: the rows (:data:`SCHEMA`), their Parquet part
  files and the manifest.
- :mod:`~tubefly.experiments.sweeps.runner`: flying the tasks on a local process pool or
  a Dask cluster (:func:`run_sweep`).
- :mod:`~tubefly.experiments.sweeps.report`: statistics, tables and plots of the flights
  (:func:`write_report`).
- :mod:`~tubefly.experiments.sweeps.commands`: the ``tubefly sweep`` and
  ``tubefly sweep-report`` click commands (not re-exported).

Each module imports only from those above it (no cycles). The names of ``__all__`` are
re-exported lazily (imported on first use), so importing the commands, as the CLI does
at start-up, pulls in neither pyarrow nor the simulator.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tubefly.experiments.sweeps.keys import flight_key
    from tubefly.experiments.sweeps.report import (
        CellStats,
        Report,
        cell_stats,
        is_success,
        markdown_table,
        plot_success,
        wilson_interval,
        write_report,
    )
    from tubefly.experiments.sweeps.runner import SweepError, SweepOutcome, run_sweep, run_task
    from tubefly.experiments.sweeps.spec import (
        AXES,
        WORLD1_FOREST_AREA_M2,
        AxisInfo,
        FlightTask,
        SweepSpec,
        build_tasks,
        load_spec,
        parse_spec,
        wind_amplitude_of,
    )
    from tubefly.experiments.sweeps.store import (
        MANIFEST_NAME,
        SCHEMA,
        error_row,
        flights_dir,
        read_flights,
        read_manifest,
        summary_columns,
        write_part,
    )

__all__ = [
    "AXES",
    "MANIFEST_NAME",
    "SCHEMA",
    "WORLD1_FOREST_AREA_M2",
    "AxisInfo",
    "CellStats",
    "FlightTask",
    "Report",
    "SweepError",
    "SweepOutcome",
    "SweepSpec",
    "build_tasks",
    "cell_stats",
    "error_row",
    "flight_key",
    "flights_dir",
    "is_success",
    "load_spec",
    "markdown_table",
    "parse_spec",
    "plot_success",
    "read_flights",
    "read_manifest",
    "run_sweep",
    "run_task",
    "summary_columns",
    "wilson_interval",
    "wind_amplitude_of",
    "write_part",
    "write_report",
]

_SOURCES: dict[str, str] = {
    "flight_key": "keys",
    **dict.fromkeys(
        (
            "AXES",
            "WORLD1_FOREST_AREA_M2",
            "AxisInfo",
            "FlightTask",
            "SweepSpec",
            "build_tasks",
            "load_spec",
            "parse_spec",
            "wind_amplitude_of",
        ),
        "spec",
    ),
    **dict.fromkeys(
        (
            "MANIFEST_NAME",
            "SCHEMA",
            "error_row",
            "flights_dir",
            "read_flights",
            "read_manifest",
            "summary_columns",
            "write_part",
        ),
        "store",
    ),
    **dict.fromkeys(("SweepError", "SweepOutcome", "run_sweep", "run_task"), "runner"),
    **dict.fromkeys(
        (
            "CellStats",
            "Report",
            "cell_stats",
            "is_success",
            "markdown_table",
            "plot_success",
            "wilson_interval",
            "write_report",
        ),
        "report",
    ),
}
"""Re-exported name -> the submodule that defines it."""


def __getattr__(name: str) -> Any:
    """A re-exported name, imported from its submodule on first use."""
    module = _SOURCES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The module's names, the lazily re-exported ones included."""
    return sorted({*globals(), *__all__})
