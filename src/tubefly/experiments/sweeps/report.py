"""Statistics, tables and plots of a sweep's flights (``tubefly sweep-report``).

A *cell* is one combination of the swept axes other than the seed; its flights are the
seeds. Per cell: the success rate and the collision rate with Wilson score intervals
(95 %), the median peak horizontal tracking error and the median of the flights' median
planning latencies.

Success: status ``GOAL_REACHED``; for flights without a world (``hover`` and ``track``
missions, which end at ``COMPLETED``) ``COMPLETED`` counts as success as well. Hover and
track flights can fail: ``TRACKING_LOST`` (the truth left the reference by more than the
scenario's limit), ``COLLISION`` (the ground), ``STOPPED`` (the fault monitor held the
vehicle stopped at the end), ``OUT_OF_BOUNDS``, ``NUMERICAL_FAILURE``. A flight recorded
with an error (it raised) did not fly: it is left out of ``n`` and counted in the
``errors`` column instead.

Besides the per-cell table: the failure causes (``failure_cause``: from
:mod:`tubefly.sim.failure` for world flights, the status for the others) with their
counts and Wilson intervals per cell (:func:`failure_table`), and, per cell, the
statuses, the causes and what the fault monitor noticed (:func:`outcome_table`).
Corrupt part files are skipped and counted in a note.

Only the flights of the sweep's manifest (``OUT/sweep.json``, the spec of the last run)
are counted; rows of other configurations in the same folder (an older spec or tubefly
version) are left out and said so.
"""

from __future__ import annotations

import importlib.util
import math
import statistics
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tubefly.errors import ConfigError
from tubefly.experiments.sweeps.store import read_flights, read_manifest
from tubefly.stats import group_cells, is_success, wilson_interval

__all__ = [
    "CellStats",
    "Report",
    "cell_stats",
    "failure_table",
    "is_success",
    "markdown_table",
    "outcome_table",
    "plot_success",
    "wilson_interval",
    "write_report",
]

PLOT_AXES = ("wind_amplitude_mps2", "speed_mps", "density_per_100m2", "n_poles")
"""Numeric axes that success is plotted against, when swept over more than one value."""

_AXIS_LABELS = {
    "wind_amplitude_mps2": "wind amplitude (m/s$^2$)",
    "speed_mps": "planner speed v_max (m/s)",
    "density_per_100m2": "pole density (poles per 100 m$^2$)",
    "n_poles": "poles in world 1's forest (1200 m$^2$)",
}


def _median(values: Iterable[Any]) -> float | None:
    finite = [float(v) for v in values if v is not None and math.isfinite(v)]
    return statistics.median(finite) if finite else None


@dataclass(frozen=True)
class CellStats:
    """Statistics of one cell (a combination of the non-seed axes)."""

    cell: dict[str, Any]
    """Axis column -> value."""
    n: int
    """Flights flown (without an error)."""
    errors: int
    """Flights recorded with an error (not in ``n``)."""
    successes: int
    """Flights that succeeded (:func:`is_success`)."""
    collisions: int
    """Flights that ended in a collision."""
    median_peak_xy_error_m: float | None
    """Median over the cell's flights of their peak horizontal tracking error, m."""
    median_plan_ms: float | None
    """Median over the cell's flights of their median planning latency, ms."""

    @property
    def success_rate(self) -> float:
        """The share of successes, successes / n (nan if n = 0)."""
        return self.successes / self.n if self.n else math.nan

    @property
    def collision_rate(self) -> float:
        """The share of collisions, collisions / n (nan if n = 0)."""
        return self.collisions / self.n if self.n else math.nan

    @property
    def success_ci(self) -> tuple[float, float]:
        """Wilson 95 % interval of the success rate."""
        return wilson_interval(self.successes, self.n)

    @property
    def collision_ci(self) -> tuple[float, float]:
        """Wilson 95 % interval of the collision rate."""
        return wilson_interval(self.collisions, self.n)


def cell_stats(
    rows: Sequence[Mapping[str, Any]],
    axes: Sequence[str],
    order: Mapping[str, Sequence[Any]] | None = None,
) -> list[CellStats]:
    """Group rows by the ``axes`` columns and compute each group's statistics.

    Args:
        rows: flight rows (dicts of the dataset's columns).
        axes: the columns that define a cell (the seed excluded).
        order: per axis, the order of its values (the spec's); cells are sorted by it.
    """
    out = []
    for key, cell_rows in group_cells(rows, axes, order):
        flown = [r for r in cell_rows if r.get("error") is None]
        out.append(
            CellStats(
                cell=dict(zip(axes, key, strict=True)),
                n=len(flown),
                errors=len(cell_rows) - len(flown),
                successes=sum(is_success(r) for r in flown),
                collisions=sum(r.get("status") == "COLLISION" for r in flown),
                median_peak_xy_error_m=_median(r.get("peak_xy_error_m") for r in flown),
                median_plan_ms=_median(r.get("plan_ms_median") for r in flown),
            )
        )
    return out


def _fmt_value(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _fmt_rate(k: int, n: int) -> str:
    if n == 0:
        return "-"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {100.0 * k / n:.1f} % [{100.0 * lo:.1f}, {100.0 * hi:.1f}]"


def _fmt_number(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def markdown_table(stats: Sequence[CellStats], axes: Sequence[str]) -> str:
    """The cells as a Markdown table (rates as k/n = % [Wilson 95 % interval])."""
    header = [
        *axes,
        "n",
        "errors",
        "success [95 % CI]",
        "collision [95 % CI]",
        "median peak xy error (m)",
        "median plan latency (ms)",
    ]
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" if i < len(axes) else "---:" for i in range(len(header))) + "|",
    ]
    for s in stats:
        cells = [
            *(_fmt_value(s.cell[a]) for a in axes),
            str(s.n),
            str(s.errors),
            _fmt_rate(s.successes, s.n),
            _fmt_rate(s.collisions, s.n),
            _fmt_number(s.median_peak_xy_error_m, 3),
            _fmt_number(s.median_plan_ms, 2),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _groups(
    rows: Sequence[Mapping[str, Any]],
    axes: Sequence[str],
    order: Mapping[str, Sequence[Any]] | None,
) -> list[tuple[tuple[Any, ...], list[Mapping[str, Any]]]]:
    """The flown rows (no error) grouped by cell, cells in the spec's order."""
    return group_cells([r for r in rows if r.get("error") is None], axes, order)


def _counts(values: Iterable[Any]) -> str:
    """``a 3, b 1`` (most common first), or ``-``."""
    tally: dict[str, int] = {}
    for v in values:
        if v is not None:
            tally[str(v)] = tally.get(str(v), 0) + 1
    items = sorted(tally.items(), key=lambda kv: (-kv[1], kv[0]))
    return ", ".join(f"{k} {n}" for k, n in items) or "-"


def failure_table(
    rows: Sequence[Mapping[str, Any]],
    axes: Sequence[str],
    order: Mapping[str, Sequence[Any]] | None = None,
) -> str:
    """Failure causes per cell: k/n = % [Wilson 95 % interval] of each cause that occurred.

    ``failure_cause`` of the flown flights (null for a success); a cell without a
    failure has no line.
    """
    header = [*axes, "failure cause", "flights [95 % CI]"]
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" if i <= len(axes) else "---:" for i in range(len(header))) + "|",
    ]
    for key, flown in _groups(rows, axes, order):
        n = len(flown)
        causes: dict[str, int] = {}
        for r in flown:
            cause = r.get("failure_cause")
            if cause is None and not is_success(r):
                cause = str(r.get("status", "unknown")).lower()
            if cause is not None:
                causes[str(cause)] = causes.get(str(cause), 0) + 1
        for cause, k in sorted(causes.items(), key=lambda kv: (-kv[1], kv[0])):
            cells = [*(_fmt_value(v) for v in key), cause, _fmt_rate(k, n)]
            lines.append("| " + " | ".join(cells) + " |")
    if len(lines) == 2:
        return "No flight failed.\n"
    return "\n".join(lines) + "\n"


def outcome_table(
    rows: Sequence[Mapping[str, Any]],
    axes: Sequence[str],
    order: Mapping[str, Sequence[Any]] | None = None,
) -> str:
    """Per cell: the statuses, the failure causes, what the fault monitor noticed.

    Columns: n, success (Wilson interval), statuses and causes (counts), the first
    alarm's cause (counts: ``sliding`` |s| > Phi on the estimate, ``observer`` DEGRADED),
    the median delay from the first fault to the first alarm after it, the median
    mission time lost to the reaction, and the median peak horizontal error.
    """
    header = [
        *axes,
        "n",
        "success [95 % CI]",
        "statuses",
        "failure causes",
        "alarm (first)",
        "median alarm latency (s)",
        "median mission delay (s)",
        "median peak xy error (m)",
    ]
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" if i < len(axes) else "---:" for i in range(len(header))) + "|",
    ]
    for key, flown in _groups(rows, axes, order):
        n = len(flown)
        cells = [
            *(_fmt_value(v) for v in key),
            str(n),
            _fmt_rate(sum(is_success(r) for r in flown), n),
            _counts(r.get("status") for r in flown),
            _counts(r.get("failure_cause") for r in flown),
            _counts(r.get("alarm_cause") for r in flown),
            _fmt_number(_median(r.get("alarm_latency_s") for r in flown), 2),
            _fmt_number(_median(r.get("mission_delay_s") for r in flown), 2),
            _fmt_number(_median(r.get("peak_xy_error_m") for r in flown), 3),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_success(
    rows: Sequence[Mapping[str, Any]],
    x_axis: str,
    path: str | Path,
    *,
    pooled_over: Sequence[str] = (),
    title: str = "",
) -> Path:
    """Success rate against ``x_axis``, one line per controller, Wilson 95 % error bars.

    Flights are pooled over every other axis (named in the title by ``pooled_over``).
    Written as a PNG (Agg backend, no window).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    flown = [r for r in rows if r.get("error") is None and r.get(x_axis) is not None]
    controllers = sorted({str(r.get("controller")) for r in flown})
    xs_all = sorted({float(r[x_axis]) for r in flown})
    span = (xs_all[-1] - xs_all[0]) if len(xs_all) > 1 else 1.0
    fig = Figure(figsize=(6.4, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for i, controller in enumerate(controllers):
        mine = [r for r in flown if str(r.get("controller")) == controller]
        xs, ps, lo_err, hi_err = [], [], [], []
        for x in xs_all:
            at = [r for r in mine if float(r[x_axis]) == x]
            if not at:
                continue
            k = sum(is_success(r) for r in at)
            lo, hi = wilson_interval(k, len(at))
            p = k / len(at)
            xs.append(x + 0.012 * span * (i - (len(controllers) - 1) / 2.0))
            ps.append(p)
            lo_err.append(p - lo)
            hi_err.append(hi - p)
        ax.errorbar(xs, ps, yerr=[lo_err, hi_err], marker="o", capsize=3, label=controller)
    ax.set_xlabel(_AXIS_LABELS.get(x_axis, x_axis))
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(title="controller", fontsize=8)
    pooled = f" (pooled over {', '.join(pooled_over)})" if pooled_over else ""
    ax.set_title(f"{title}{pooled}\nerror bars: Wilson 95 % interval", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote."""

    markdown: str
    """The report's text (also in ``OUT/report.md``)."""
    path: Path
    """``OUT/report.md``."""
    plots: tuple[Path, ...]
    """The PNG figures."""
    stats: tuple[CellStats, ...]
    """Per-cell statistics."""


def platform_note(rows: Sequence[Mapping[str, Any]]) -> tuple[str, str | None]:
    """The rows' numerical platforms: a phrase for the header, and a warning if several.

    A scenario and seed can fly differently on two platforms (another BLAS kernel or SIMD
    routine, :mod:`tubefly.numerics`), so a sweep whose rows come from several is
    compared by its rates, not seed by seed. Rows without the column (schema 2) count as
    unrecorded.
    """
    counts = Counter(r.get("numerics") or "not recorded" for r in rows)
    if len(counts) == 1:
        return f"numerical platform: {next(iter(counts))}.", None
    listed = "; ".join(f"`{p}`: {n}" for p, n in sorted(counts.items()))
    return (
        f"flown on {len(counts)} numerical platforms.",
        f"the rows come from {len(counts)} numerical platforms ({listed} flights): a seed "
        "can fly differently on each (another BLAS kernel or SIMD routine), so compare "
        "their rates, not their seeds.",
    )


def write_report(out: str | Path, *, plots: bool = True) -> Report:
    """Compute the statistics of the sweep in ``out``; write ``report.md`` and the plots.

    Raises:
        ConfigError: ``out`` holds no flights of the sweep.
    """
    out = Path(out)
    manifest = read_manifest(out)
    table = read_flights(out)
    rows = table.to_pylist()
    notes: list[str] = []
    corrupt = int((table.schema.metadata or {}).get(b"tubefly.corrupt", b"0"))
    if corrupt:
        notes.append(
            f"{corrupt} corrupt part files in flights/ are skipped (the next run of the "
            "sweep moves them to corrupt/ and flies them again)."
        )
    if manifest is not None:
        keys = {t["key"] for t in manifest["tasks"]}
        mine = [r for r in rows if r["key"] in keys]
        if len(mine) < len(rows):
            notes.append(
                f"{len(rows) - len(mine)} rows of other configurations in flights/ are left out."
            )
        rows = mine
        axes = [a for a in manifest["axes"] if a != "seed"]
        order = manifest.get("axis_values", {})
        name, base, total = manifest["name"], manifest["base"], manifest["n_flights"]
    else:
        candidates = ("controller", "wind", "phi_law", *PLOT_AXES)
        axes = [a for a in candidates if len({r.get(a) for r in rows}) > 1]
        order, name, total = {}, out.name, len(rows)
        base = ", ".join(sorted({str(r.get("base")) for r in rows}))
    if not rows:
        raise ConfigError(f"sweep-report: {out / 'flights'} holds no flights of this sweep")
    stats = cell_stats(rows, axes, order)
    versions = ", ".join(sorted({str(r.get("tubefly_version")) for r in rows}))
    errors = sum(r.get("error") is not None for r in rows)
    platform_phrase, platform_warning = platform_note(rows)
    if platform_warning is not None:
        notes.append(platform_warning)
    lines = [
        f"# Sweep `{name}`",
        "",
        f"Base `{base}`; {len(rows)} of {total} flights done ({errors} with an error); "
        f"tubefly {versions}; {platform_phrase}",
        "",
        "Success: status GOAL_REACHED (for hover and track missions, COMPLETED counts too). "
        "n: flights flown; flights that raised are counted under errors and left out of n. "
        "Rates: k/n = % [Wilson score 95 % interval, %].",
        "",
    ]
    lines += [f"Note: {n}" for n in notes] + ([""] if notes else [])
    markdown = "\n".join(lines) + "\n" + markdown_table(stats, axes)
    markdown += "\n## Statuses, causes and alarms\n\n" + outcome_table(rows, axes, order)
    markdown += (
        "\n## Failure causes\n\nShare of the cell's flown flights, k/n = % "
        "[Wilson 95 % interval].\n\n" + failure_table(rows, axes, order)
    )
    written: list[Path] = []
    if plots:
        for x_axis in PLOT_AXES:
            if x_axis not in axes or len({r.get(x_axis) for r in rows}) < 2:
                continue
            others = [a for a in axes if a not in (x_axis, "controller")]
            path = out / f"success_vs_{x_axis}.png"
            written.append(plot_success(rows, x_axis, path, pooled_over=others, title=name))
        if written:
            markdown += "\n" + "\n".join(f"![{p.stem}]({p.name})" for p in written) + "\n"
    report_path = out / "report.md"
    report_path.write_text(markdown)
    if importlib.util.find_spec("plotly") is not None:  # the interactive, offline report
        from tubefly.viz.report import sweep_report_html

        sweep_report_html(
            out / "report.html",
            rows,
            axes,
            title=f"Sweep {name} (base {base})",
            order=order,
            figures=written,
            notes=notes,
        )
    return Report(markdown, report_path, tuple(written), tuple(stats))
