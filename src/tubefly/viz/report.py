"""One self-contained HTML report (``report.html``), readable offline.

:func:`write_html_report` writes a single file: tables as HTML tables, PNG figures
embedded as ``data:image/png;base64`` URIs, interactive plots made with plotly whose
JavaScript library (plotly.js) is inlined **once** in the page. The page makes no network
request at all: it holds no external ``src`` or ``href``, and its Content-Security-Policy
(``default-src 'none'``) forbids any fetch, so it reads the same on a laptop offline.

Two builders fill it from the project's outputs, data-driven (nothing about the results
is written in here):

- :func:`flight_report` from the ``results.json`` dict that ``tubefly reproduce`` writes
  (its ``rows`` table, the per-run summaries, the PNG figures of the folder, and, when
  the flight logs are at hand, interactive time series of each run);
- :func:`sweep_report_html` from a sweep's flight rows: per cell (a combination of the
  swept axes other than the seed) the success and collision rates with Wilson score
  intervals, the outcomes, the failure causes when a ``failure_cause`` column exists,
  and plots of the rates.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
import statistics
from collections.abc import Callable, Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tubefly.stats import group_cells, is_success, wilson_interval

if TYPE_CHECKING:
    from tubefly.sim.log import FlightLog
    from tubefly.world.forest import World

__all__ = [
    "CSP",
    "PlotLike",
    "TableRows",
    "flight_report",
    "format_cell",
    "is_success",
    "sweep_cells",
    "sweep_report_html",
    "wilson_interval",
    "write_html_report",
]

TableRows = Sequence[Mapping[str, Any]]
"""A table: one mapping per row, column name -> value (columns in first-seen order)."""

PlotLike = Any
"""A plotly figure (``plotly.graph_objects.Figure``), a figure dict
(``{"data": [...], "layout": {...}}``), or a ``(caption, figure)`` pair."""

CSP = (
    "default-src 'none'; img-src data:; style-src 'unsafe-inline'; "
    "script-src 'unsafe-inline' 'unsafe-eval'; font-src data:"
)
"""The page's Content-Security-Policy: inline script and style, data: images, no fetch."""

_SUCCESS_STATUSES = ("GOAL_REACHED", "COMPLETED")
_FAILURE_STATUSES = ("COLLISION", "TIMEOUT", "OUT_OF_BOUNDS", "NUMERICAL_FAILURE")

_CSS = """
:root { --fg: #1d2330; --muted: #5b6475; --line: #d9dde5; --ok: #1e7b34; --bad: #b42318; }
* { box-sizing: border-box; }
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
       color: var(--fg); margin: 0; background: #f6f7f9; }
header { background: #1d2330; color: #fff; padding: 18px 28px; }
header h1 { margin: 0 0 4px; font-size: 22px; }
header p { margin: 0; color: #c9cfdb; font-size: 12px; }
main { padding: 8px 28px 40px; }
nav { font-size: 13px; margin: 12px 0; }
nav a { margin-right: 14px; color: #2557a7; }
section { background: #fff; border: 1px solid var(--line); border-radius: 6px;
          padding: 14px 18px; margin: 16px 0; }
h2 { font-size: 17px; margin: 0 0 10px; }
.notes p { margin: 4px 0; }
.table-wrap { overflow-x: auto; margin-bottom: 16px; }
table.report-table { border-collapse: collapse; font-size: 12.5px; width: auto; }
table.report-table caption { text-align: left; font-weight: 600; padding: 0 0 6px;
                             caption-side: top; }
table.report-table th, table.report-table td { border: 1px solid var(--line);
                                               padding: 3px 8px; white-space: nowrap; }
table.report-table th { background: #eef1f6; text-align: left; position: sticky; top: 0; }
table.report-table td.num { text-align: right; font-variant-numeric: tabular-nums; }
table.report-table td.wrap { white-space: normal; min-width: 220px; }
table.report-table tr:nth-child(even) td { background: #fafbfc; }
td.ok { color: var(--ok); font-weight: 600; }
td.bad { color: var(--bad); font-weight: 600; }
figure { margin: 0 0 18px; }
figure img.report-figure { max-width: 100%; height: auto; border: 1px solid var(--line); }
figcaption { color: var(--muted); font-size: 12.5px; margin-top: 4px; }
.report-plot { width: 100%; min-height: 420px; }
.figures { display: grid; grid-template-columns: repeat(auto-fill, minmax(560px, 1fr));
           gap: 12px; }
"""


# --------------------------------------------------------------------------- cells


def format_cell(value: Any) -> str:
    """A table value as text: floats to 4 significant digits, None/NaN as ``-``."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-"
        return f"{value:.4g}"
    if isinstance(value, list | tuple):
        return " / ".join(format_cell(v) for v in value) if value else "-"
    if isinstance(value, Mapping):
        return json.dumps(value, sort_keys=True)
    return str(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _columns(rows: TableRows) -> list[str]:
    cols: dict[str, None] = {}
    for row in rows:
        for key in row:
            cols.setdefault(str(key), None)
    return list(cols)


def _cell_class(value: Any) -> str:
    classes = []
    if _is_number(value):
        classes.append("num")
    if isinstance(value, str):
        if value in _SUCCESS_STATUSES:
            classes.append("ok")
        elif value in _FAILURE_STATUSES:
            classes.append("bad")
        elif len(value) > 40:
            classes.append("wrap")
    return f' class="{" ".join(classes)}"' if classes else ""


def _table_html(index: int, caption: str, rows: TableRows) -> str:
    cols = _columns(rows)
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = []
    for row in rows:
        cells = "".join(
            f"<td{_cell_class(row.get(c))}>{html.escape(format_cell(row.get(c)))}</td>"
            for c in cols
        )
        body.append(f"<tr>{cells}</tr>")
    if not rows:
        body.append('<tr><td class="wrap">(no rows)</td></tr>')
    return (
        f'<div class="table-wrap"><table class="report-table" id="table-{index}">'
        f"<caption>{html.escape(caption)}</caption>"
        f"<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table></div>"
    )


def _png_data_uri(path: str | Path) -> str:
    data = Path(path).read_bytes()
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        raise ValueError(f"write_html_report: {path} is not a PNG file")
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _as_figure(plot: Any) -> Any:
    import plotly.graph_objects as go

    if isinstance(plot, go.Figure):
        return plot
    if isinstance(plot, Mapping):
        return go.Figure(dict(plot))
    raise TypeError(f"write_html_report: not a plotly figure or figure dict: {type(plot).__name__}")


def _plot_html(index: int, plot: PlotLike) -> tuple[str, str]:
    """(caption, html of the plot's div and script); plotly.js is not included."""
    import plotly.io as pio

    caption = ""
    if isinstance(plot, tuple) and len(plot) == 2 and isinstance(plot[0], str):
        caption, plot = plot
    fig = _as_figure(plot)
    if not caption:
        title = fig.layout.title.text
        caption = title if isinstance(title, str) else ""
    div = pio.to_html(
        fig,
        full_html=False,
        include_plotlyjs=False,
        include_mathjax=False,
        div_id=f"plot-{index}",
        default_width="100%",
        default_height="440px",
        config={"displaylogo": False, "responsive": True},
    )
    return caption, f'<div class="report-plot-wrap" data-plot="{index}">{div}</div>'


def _section(anchor: str, heading: str, body: str) -> str:
    return f'<section id="{anchor}"><h2>{html.escape(heading)}</h2>{body}</section>'


def write_html_report(
    path: str | Path,
    *,
    title: str,
    tables: Sequence[tuple[str, TableRows]] = (),
    figures: Sequence[tuple[str, str | Path]] = (),
    plots: Sequence[PlotLike] = (),
    notes: Sequence[str] = (),
    subtitle: str | None = None,
) -> Path:
    """Write one self-contained HTML file: notes, tables, interactive plots, PNG figures.

    Args:
        path: the file to write (``report.html``); its folder is created.
        title: the page title and heading.
        tables: ``(caption, rows)`` pairs; rows are mappings column -> value, columns in
            first-seen order, values formatted by :func:`format_cell`.
        figures: ``(caption, png_path)`` pairs; each PNG is embedded as a data: URI.
        plots: plotly figures or figure dicts, each optionally as ``(caption, figure)``;
            plotly.js is inlined once in the page (no CDN).
        notes: paragraphs of plain text shown first.
        subtitle: a line under the title (default: the generator and the time).

    Returns:
        The path written.

    Raises:
        ValueError: a figure file is not a PNG.
        FileNotFoundError: a figure file does not exist.
    """
    path = Path(path)
    sections: list[str] = []
    toc: list[tuple[str, str]] = []
    if notes:
        body = "".join(f"<p>{html.escape(n)}</p>" for n in notes)
        sections.append(_section("notes", "Notes", f'<div class="notes">{body}</div>'))
        toc.append(("notes", "Notes"))
    if tables:
        body = "".join(_table_html(i, cap, rows) for i, (cap, rows) in enumerate(tables))
        sections.append(_section("tables", "Tables", body))
        toc.append(("tables", "Tables"))
    plotlyjs = ""
    if plots:
        from plotly.offline import get_plotlyjs

        plotlyjs = f'<script type="text/javascript">{get_plotlyjs()}</script>'
        parts = []
        for i, plot in enumerate(plots):
            caption, div = _plot_html(i, plot)
            parts.append(f"<figure>{div}<figcaption>{html.escape(caption)}</figcaption></figure>")
        sections.append(_section("plots", "Interactive plots", "".join(parts)))
        toc.append(("plots", "Interactive plots"))
    if figures:
        parts = [
            f'<figure><img class="report-figure" id="figure-{i}" alt="{html.escape(cap)}" '
            f'src="{_png_data_uri(png)}"><figcaption>{html.escape(cap)}</figcaption></figure>'
            for i, (cap, png) in enumerate(figures)
        ]
        sections.append(
            _section("figures", "Figures", f'<div class="figures">{"".join(parts)}</div>')
        )
        toc.append(("figures", "Figures"))
    if subtitle is None:
        from tubefly import __version__

        stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
        subtitle = f"generated by tubefly {__version__} on {stamp}"
    nav = "".join(f'<a href="#{a}">{html.escape(h)}</a>' for a, h in toc)
    page = (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style>{plotlyjs}</head>"
        f"<body><header><h1>{html.escape(title)}</h1><p>{html.escape(subtitle)}</p></header>"
        f"<main><nav>{nav}</nav>{''.join(sections)}</main></body></html>\n"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(path)
    return path


# --------------------------------------------------------------------------- statistics


def _median(values: Iterable[Any]) -> float | None:
    finite = [float(v) for v in values if _is_number(v) and math.isfinite(v)]
    return statistics.median(finite) if finite else None


def sweep_cells(
    flights: TableRows,
    axes: Sequence[str],
    *,
    order: Mapping[str, Sequence[Any]] | None = None,
) -> list[tuple[dict[str, Any], list[Mapping[str, Any]], list[Mapping[str, Any]]]]:
    """Group flight rows into cells: ``(cell, flown, errored)`` per combination of ``axes``.

    A row with a non-None ``error`` did not fly: it goes to ``errored``. Cells are sorted
    by ``order`` (per axis, the order of its values), then by text.
    """
    out = []
    for key, cell_rows in group_cells(flights, axes, order):
        rows = cell_rows
        flown = [r for r in rows if r.get("error") is None]
        errored = [r for r in rows if r.get("error") is not None]
        out.append((dict(zip(axes, key, strict=True)), flown, errored))
    return out


def _rate_text(k: int, n: int, lo: float, hi: float) -> str:
    if n == 0:
        return "-"
    return f"{k}/{n} = {100.0 * k / n:.1f} % [{100.0 * lo:.1f}, {100.0 * hi:.1f}]"


def _cell_label(cell: Mapping[str, Any]) -> str:
    return ", ".join(f"{format_cell(v)}" for v in cell.values()) or "all"


# --------------------------------------------------------------------------- reproduce


def _figure_caption(png: Path) -> str:
    """``fig04_world1_paths.png`` -> ``Fig. 4: world1 paths``; else the stem, spaced."""
    m = re.fullmatch(r"fig(\d+)[_-]?(.*)", png.stem)
    if m:
        rest = m.group(2).replace("_", " ").strip()
        return f"Fig. {int(m.group(1))}: {rest}" if rest else f"Fig. {int(m.group(1))}"
    return png.stem.replace("_", " ")


def _status_colour(status: Any) -> str:
    if status in _SUCCESS_STATUSES:
        return "#2ca02c"
    if status in _FAILURE_STATUSES:
        return "#d62728"
    return "#7f7f7f"


def _numeric_columns(rows: TableRows, skip: Iterable[str] = ()) -> list[str]:
    skip = set(skip)
    return [
        c
        for c in _columns(rows)
        if c not in skip and any(_is_number(r.get(c)) and math.isfinite(r.get(c)) for r in rows)
    ]


def _column_chooser(rows: TableRows, label_key: str, title: str) -> Any | None:
    """A bar chart of one numeric column per row, a dropdown choosing the column."""
    import plotly.graph_objects as go

    cols = _numeric_columns(rows, skip=(label_key,))
    if not rows or not cols:
        return None
    labels = [format_cell(r.get(label_key)) for r in rows]
    colours = [_status_colour(r.get("status")) for r in rows]
    fig = go.Figure()
    for i, c in enumerate(cols):
        ys = [r.get(c) if _is_number(r.get(c)) else None for r in rows]
        fig.add_bar(
            x=labels,
            y=ys,
            name=c,
            visible=i == 0,
            marker_color=colours,
            text=[format_cell(y) for y in ys],
            textposition="outside",
            hovertemplate="%{x}<br>" + c + " = %{y}<extra>%{customdata}</extra>",
            customdata=[str(r.get("status", "")) for r in rows],
        )
    buttons = [
        {
            "label": c,
            "method": "update",
            "args": [{"visible": [j == i for j in range(len(cols))]}, {"yaxis.title.text": c}],
        }
        for i, c in enumerate(cols)
    ]
    fig.update_layout(
        title=title,
        yaxis_title=cols[0],
        updatemenus=[{"buttons": buttons, "x": 1.0, "xanchor": "right", "y": 1.15}],
        margin={"t": 80, "b": 120},
        showlegend=False,
    )
    return fig


def _downsample(n: int, max_points: int) -> slice:
    return slice(None, None, max(1, math.ceil(n / max_points)))


def _resolve_worlds(logs: Mapping[str, FlightLog]) -> dict[str, World]:
    """The preset worlds the logs' summaries name (``world``, ``world_seed``), by name."""
    from tubefly.world.forest import PRESETS, resolve_world

    worlds: dict[str, World] = {}
    for log in logs.values():
        name, seed = log.summary.get("world"), log.summary.get("world_seed")
        if name in PRESETS and isinstance(seed, int) and name not in worlds:
            worlds[name] = resolve_world(name, seed)
    return worlds


def _pole_shapes(world: World) -> list[dict[str, Any]]:
    """The world's poles as plotly circle shapes (top view, data units)."""
    return [
        {
            "type": "circle",
            "xref": "x",
            "yref": "y",
            "x0": float(x - r),
            "x1": float(x + r),
            "y0": float(y - r),
            "y1": float(y + r),
            "fillcolor": "rgba(139,101,62,0.8)",
            "line": {"width": 0},
            "layer": "below",
        }
        for x, y, r, _h in world.poles
    ]


def _log_plots(
    logs: Mapping[str, FlightLog],
    worlds: Mapping[str, World] | None = None,
    max_points: int = 1500,
) -> list[PlotLike]:
    """Interactive plots from flight logs: horizontal error with bound, Phi, paths per world.

    Args:
        logs: flight logs by run name.
        worlds: worlds by name (a log's ``summary["world"]``): their poles are drawn under
            the paths. Default: the preset worlds the summaries name.
        max_points: at most this many samples per trace (evenly decimated).
    """
    import numpy as np
    import plotly.graph_objects as go

    if worlds is None:
        worlds = _resolve_worlds(logs)
    err_fig, phi_fig = go.Figure(), go.Figure()
    path_figs: dict[str, Any] = {}
    for name, log in logs.items():
        if "t" not in log.data:
            continue
        t = np.asarray(log["t"], dtype=float)
        sl = _downsample(len(t), max_points)
        truth = log.data.get("truth_position")
        ref = log.data.get("ref_position")
        if truth is not None and ref is not None:
            e = np.hypot(truth[:, 0] - ref[:, 0], truth[:, 1] - ref[:, 1])
            err_fig.add_scatter(x=t[sl], y=e[sl], mode="lines", name=f"{name} error")
            if "casc_bound_m" in log.data:
                b = np.asarray(log.data["casc_bound_m"])[:, 0]
                err_fig.add_scatter(
                    x=t[sl], y=b[sl], mode="lines", name=f"{name} bound", line={"dash": "dot"}
                )
        if truth is not None:
            world_name = str(log.summary.get("world", "no world"))
            fig = path_figs.setdefault(world_name, go.Figure())
            fig.add_scatter(x=truth[sl, 0], y=truth[sl, 1], mode="lines", name=name)
        if "casc_phi_mps" in log.data:
            phi = np.asarray(log.data["casc_phi_mps"])[:, 0]
            phi_fig.add_scatter(x=t[sl], y=phi[sl], mode="lines", name=name)
    out: list[PlotLike] = []
    if err_fig.data:
        err_fig.update_layout(
            title="Horizontal tracking error |truth - reference|_xy and CASC's bound",
            xaxis_title="t (s)",
            yaxis_title="m",
        )
        out.append(("Horizontal tracking error of every run (dotted: the tube bound)", err_fig))
    if phi_fig.data:
        phi_fig.update_layout(
            title="Boundary-layer thickness Phi (x axis)", xaxis_title="t (s)", yaxis_title="m/s"
        )
        out.append(("Boundary-layer thickness Phi over time (CASC runs)", phi_fig))
    for world_name, fig in path_figs.items():
        world = worlds.get(world_name)
        if world is not None:
            fig.update_layout(shapes=_pole_shapes(world))
            fig.add_scatter(
                x=[world.start[0], world.goal[0]],
                y=[world.start[1], world.goal[1]],
                mode="markers+text",
                text=["start", "goal"],
                textposition="top center",
                marker={"size": 10, "color": "black"},
                name="start, goal",
            )
        fig.update_layout(
            title=f"Flown paths (truth) in {world_name}, top view",
            xaxis_title="x (m)",
            yaxis={"title": "y (m)", "scaleanchor": "x", "scaleratio": 1},
        )
        poles = "; brown: the poles" if world is not None else ""
        out.append((f"Flown paths in {world_name}, top view{poles}", fig))
    return out


def flight_report(
    results: Mapping[str, Any] | str | Path,
    out_dir: str | Path,
    *,
    logs: Mapping[str, FlightLog] | None = None,
    worlds: Mapping[str, World] | None = None,
    figures: Sequence[str | Path] | None = None,
    path: str | Path | None = None,
    title: str | None = None,
) -> Path:
    """Write ``report.html`` for a reproduction (``tubefly reproduce``) and return its path.

    Args:
        results: the ``results.json`` dict (``seed``, ``quick``, ``runs`` name -> summary,
            ``rows`` the results table), or the path of that file.
        out_dir: the reproduction's folder (its ``*.png`` are the figures by default).
        logs: optional flight logs by run name: adds interactive time series and paths.
        worlds: worlds by name, drawn under the paths (default: the preset worlds that
            the logs' summaries name, regenerated from their seeds).
        figures: the PNG files to embed (default: every ``*.png`` in ``out_dir``, sorted).
        path: the file to write (default ``out_dir / "report.html"``).
        title: the page title (default from the seed and quick flag).
    """
    out_dir = Path(out_dir)
    if not isinstance(results, Mapping):
        results = json.loads(Path(results).read_text())
    runs: Mapping[str, Mapping[str, Any]] = results.get("runs", {}) or {}
    rows: list[Mapping[str, Any]] = list(results.get("rows") or [])
    if not rows:
        rows = [{"run": name, **summary} for name, summary in runs.items()]
    seed, quick = results.get("seed"), results.get("quick")
    if title is None:
        title = "tubefly reproduce"
        if seed is not None:
            title += f": seed {seed}"
        if quick:
            title += " (quick)"
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[str(r.get("status"))] = statuses.get(str(r.get("status")), 0) + 1
    notes = [
        f"{len(rows)} runs: "
        + ", ".join(f"{k} {v}" for k, v in statuses.items())
        + ". Errors are truth minus reference; the table's columns are those of results.json."
    ]
    tables: list[tuple[str, TableRows]] = [("Results (results.json rows)", rows)]
    if runs:
        keys = _columns(list(runs.values()))
        tables.append(
            (
                "Flight summaries (one column per run)",
                [{"key": k, **{name: s.get(k) for name, s in runs.items()}} for k in keys],
            )
        )
    label = "run" if any("run" in r for r in rows) else _columns(rows)[0] if rows else "run"
    plots: list[PlotLike] = []
    chooser = _column_chooser(rows, label, "Results per run (choose the column)")
    if chooser is not None:
        plots.append(("Results per run; colour: green success, red failure", chooser))
    if logs:
        plots += _log_plots(logs, worlds)
    pngs = sorted(out_dir.glob("*.png")) if figures is None else [Path(f) for f in figures]
    return write_html_report(
        path or out_dir / "report.html",
        title=title,
        tables=tables,
        figures=[(_figure_caption(p), p) for p in pngs],
        plots=plots,
        notes=notes,
    )


# --------------------------------------------------------------------------- sweeps


def sweep_report_html(
    path: str | Path,
    flights: TableRows,
    axes: Sequence[str],
    *,
    title: str = "tubefly sweep",
    order: Mapping[str, Sequence[Any]] | None = None,
    figures: Sequence[str | Path] = (),
    notes: Sequence[str] = (),
    confidence: float = 0.95,
    success: Callable[[Mapping[str, Any]], bool] = is_success,
) -> Path:
    """Write a sweep's ``report.html``: rates with Wilson intervals, outcomes, causes, plots.

    Args:
        path: the file to write.
        flights: one row per flight (the sweep's dataset: ``status``, the axis columns,
            ``error`` for flights that raised, optionally ``failure_cause``,
            ``peak_xy_error_m``, ``plan_ms_median``).
        axes: the columns that define a cell (the seed excluded).
        title: the page title.
        order: per axis, the order of its values (the spec's).
        figures: PNG files to embed (e.g. ``success_vs_<axis>.png``).
        notes: paragraphs shown first.
        confidence: the intervals' confidence level.
        success: which flights count as a success (default :func:`is_success`).
    """
    import plotly.graph_objects as go

    pct = round(100 * confidence)
    cells = sweep_cells(flights, axes, order=order)
    rate_rows: list[dict[str, Any]] = []
    outcome_rows: list[dict[str, Any]] = []
    cause_rows: list[dict[str, Any]] = []
    has_cause = any(r.get("failure_cause") is not None for r in flights)
    labels, succ, succ_lo, succ_hi, coll, coll_lo, coll_hi = [], [], [], [], [], [], []
    statuses = sorted({str(r.get("status")) for r in flights if r.get("error") is None})
    causes = sorted(
        {str(r.get("failure_cause")) for r in flights if r.get("failure_cause") is not None}
    )
    for cell, flown, errored in cells:
        n = len(flown)
        k_s = sum(bool(success(r)) for r in flown)
        k_c = sum(r.get("status") == "COLLISION" for r in flown)
        s_lo, s_hi = wilson_interval(k_s, n, confidence)
        c_lo, c_hi = wilson_interval(k_c, n, confidence)
        row: dict[str, Any] = {
            **cell,
            "n": n,
            "errors": len(errored),
            f"success [{pct} % Wilson CI]": _rate_text(k_s, n, s_lo, s_hi),
            f"collision [{pct} % Wilson CI]": _rate_text(k_c, n, c_lo, c_hi),
        }
        if any("peak_xy_error_m" in r for r in flown):
            row["median peak xy error (m)"] = _median(r.get("peak_xy_error_m") for r in flown)
        if any("plan_ms_median" in r for r in flown):
            row["median plan latency (ms)"] = _median(r.get("plan_ms_median") for r in flown)
        rate_rows.append(row)
        outcome_rows.append(
            {**cell, **{s: sum(str(r.get("status")) == s for r in flown) for s in statuses}}
        )
        if has_cause:
            failed = [r for r in flown if not success(r)]
            cause_rows.append(
                {
                    **cell,
                    "failures": len(failed),
                    **{c: sum(str(r.get("failure_cause")) == c for r in failed) for c in causes},
                }
            )
        labels.append(_cell_label(cell))
        for lst, v in ((succ, k_s), (coll, k_c)):
            lst.append(v / n if n else None)
        succ_lo.append(k_s / n - s_lo if n else None)
        succ_hi.append(s_hi - k_s / n if n else None)
        coll_lo.append(k_c / n - c_lo if n else None)
        coll_hi.append(c_hi - k_c / n if n else None)

    tables: list[tuple[str, TableRows]] = [
        (
            f"Success and collision rates per cell (k/n = % [{pct} % Wilson score interval])",
            rate_rows,
        ),
        ("Outcomes per cell (flight status counts)", outcome_rows),
    ]
    if has_cause:
        tables.append(("Failure causes per cell (failed flights)", cause_rows))

    plots: list[PlotLike] = []
    rates = go.Figure()
    for name, ys, lo, hi, colour in (
        ("success", succ, succ_lo, succ_hi, "#2ca02c"),
        ("collision", coll, coll_lo, coll_hi, "#d62728"),
    ):
        rates.add_bar(
            x=labels,
            y=ys,
            name=name,
            marker_color=colour,
            error_y={"type": "data", "symmetric": False, "array": hi, "arrayminus": lo},
        )
    rates.update_layout(
        title=f"Success and collision rate per cell ({', '.join(axes) or 'all flights'})",
        yaxis={"title": "rate", "range": [0.0, 1.05]},
        xaxis_title=", ".join(axes),
        barmode="group",
    )
    plots.append((f"Rates per cell, error bars: Wilson {pct} % interval", rates))

    numeric_axes = [
        a
        for a in axes
        if all(_is_number(r.get(a)) for r in flights) and len({r.get(a) for r in flights}) > 1
    ]
    group_axis = "controller" if "controller" in axes else None
    for x_axis in numeric_axes:
        fig = go.Figure()
        groups = sorted({str(r.get(group_axis)) for r in flights}) if group_axis else ["all"]
        for g in groups:
            mine = [
                r
                for r in flights
                if r.get("error") is None and (group_axis is None or str(r.get(group_axis)) == g)
            ]
            xs = sorted({float(r[x_axis]) for r in mine})
            ys, lo, hi = [], [], []
            for x in xs:
                at = [r for r in mine if float(r[x_axis]) == x]
                k = sum(bool(success(r)) for r in at)
                a, b = wilson_interval(k, len(at), confidence)
                ys.append(k / len(at))
                lo.append(k / len(at) - a)
                hi.append(b - k / len(at))
            fig.add_scatter(
                x=xs,
                y=ys,
                mode="lines+markers",
                name=g,
                error_y={"type": "data", "symmetric": False, "array": hi, "arrayminus": lo},
            )
        others = [a for a in axes if a not in (x_axis, group_axis)]
        pooled = f" (pooled over {', '.join(others)})" if others else ""
        fig.update_layout(
            title=f"Success rate against {x_axis}{pooled}",
            xaxis_title=x_axis,
            yaxis={"title": "success rate", "range": [-0.03, 1.03]},
        )
        plots.append((f"Success rate against {x_axis}, Wilson {pct} % error bars", fig))

    if any(_is_number(r.get("peak_xy_error_m")) for r in flights):
        box = go.Figure()
        for label, (_, flown, _) in zip(labels, cells, strict=True):
            ys = [r["peak_xy_error_m"] for r in flown if _is_number(r.get("peak_xy_error_m"))]
            box.add_box(y=ys, name=label, boxpoints="all", jitter=0.4, pointpos=0)
        box.update_layout(
            title="Peak horizontal tracking error per flight", yaxis_title="m", showlegend=False
        )
        plots.append(("Peak horizontal tracking error, every flight of each cell", box))

    if has_cause and causes:
        bars = go.Figure()
        for c in causes:
            bars.add_bar(x=labels, y=[row[c] for row in cause_rows], name=c)
        bars.update_layout(barmode="stack", title="Failure causes per cell", yaxis_title="flights")
        plots.append(("Failure causes per cell (stacked)", bars))

    n_total = len(flights)
    n_err = sum(r.get("error") is not None for r in flights)
    head = [
        f"{n_total} flights in {len(cells)} cells ({n_err} recorded with an error, left out of n). "
        "Success: status GOAL_REACHED (COMPLETED for flights without a world)."
    ]
    return write_html_report(
        path,
        title=title,
        tables=tables,
        figures=[(_figure_caption(Path(f)), f) for f in figures],
        plots=plots,
        notes=[*head, *notes],
    )
