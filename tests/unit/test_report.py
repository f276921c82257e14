"""The self-contained HTML report (tubefly.viz.report): one file, embedded figures, no network."""

from __future__ import annotations

import base64
import math
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("plotly")

from tubefly.sim.log import Channel, FlightLog
from tubefly.viz.report import (
    flight_report,
    format_cell,
    sweep_report_html,
    wilson_interval,
    write_html_report,
)


class _Page(HTMLParser):
    """Collects the tags' src/href attributes, the tables (as rows of cell texts) and ids."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.links: list[tuple[str, str, str]] = []
        self.tables: list[dict[str, object]] = []
        self.ids: list[str] = []
        self._cell: list[str] | None = None
        self._row: list[str] | None = None
        self._caption: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        for key in ("src", "href", "data", "action", "poster"):
            if a.get(key):
                self.links.append((tag, key, str(a[key])))
        if a.get("id"):
            self.ids.append(str(a["id"]))
        if tag == "table":
            self.tables.append({"caption": "", "rows": []})
        elif tag == "caption":
            self._caption = []
        elif tag == "tr":
            self._row = []
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag == "caption" and self._caption is not None:
            self.tables[-1]["caption"] = "".join(self._caption)
            self._caption = None
        elif tag in ("td", "th") and self._cell is not None and self._row is not None:
            self._row.append("".join(self._cell))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.tables[-1]["rows"].append(self._row)  # type: ignore[union-attr]
            self._row = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)
        if self._caption is not None:
            self._caption.append(data)


def parse(path: Path) -> tuple[str, _Page]:
    text = path.read_text(encoding="utf-8")
    page = _Page()
    page.feed(text)
    return text, page


def table(page: _Page, caption_start: str) -> list[dict[str, str]]:
    """The table whose caption starts with caption_start, as dicts header -> cell text."""
    (found,) = [t for t in page.tables if str(t["caption"]).startswith(caption_start)]
    rows = found["rows"]
    header, *body = rows  # type: ignore[misc]
    return [dict(zip(header, r, strict=True)) for r in body]


def png(path: Path, colour: str) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 1.5))
    FigureCanvasAgg(fig)
    fig.add_subplot(1, 1, 1).plot([0, 1, 2], [0, 1, 0], color=colour)
    fig.savefig(path, dpi=50)
    return path


def external_links(page: _Page) -> list[tuple[str, str, str]]:
    """Every src/href that would make the browser fetch from a host (http, https, //)."""
    return [
        link
        for link in page.links
        if re.match(r"^\s*(https?:)?//", link[2], re.IGNORECASE)
        or link[2].lower().startswith(("ftp:", "ws:", "wss:"))
    ]


def test_write_html_report_is_one_self_contained_file(tmp_path: Path) -> None:
    import plotly.graph_objects as go
    from plotly.offline import get_plotlyjs

    figs = [png(tmp_path / "a.png", "red"), png(tmp_path / "b.png", "blue")]
    out_dir = tmp_path / "out"
    fig = go.Figure(go.Scatter(x=[0, 1, 2], y=[1, 3, 2], name="line"))
    fig_dict = {"data": [{"type": "bar", "x": ["p", "q"], "y": [1, 2]}], "layout": {}}
    path = write_html_report(
        out_dir / "report.html",
        title="A <report> & more",
        tables=[
            ("First table: numbers", [{"run": "r1", "value": 0.123456, "none": None}]),
            ("Second <table>", [{"k": "GOAL_REACHED", "list": [1.5, 2.25]}, {"k": "COLLISION"}]),
        ],
        figures=[("Figure one", figs[0]), ("Figure two", figs[1])],
        plots=[("A line", fig), fig_dict],
        notes=["A note."],
    )
    assert path == out_dir / "report.html"
    assert sorted(p.name for p in out_dir.iterdir()) == ["report.html"]  # no side files
    text, page = parse(path)
    assert text.startswith("<!DOCTYPE html>")
    # every caption, escaped, and the title
    assert [t["caption"] for t in page.tables] == ["First table: numbers", "Second <table>"]
    assert "Second &lt;table&gt;" in text
    assert "<title>A &lt;report&gt; &amp; more</title>" in text
    assert "Figure one" in text and "Figure two" in text and "A line" in text
    # one data: URI per figure, holding the PNG bytes themselves
    uris = [v for tag, key, v in page.links if tag == "img" and key == "src"]
    assert len(uris) == 2
    for uri, fig_path in zip(uris, figs, strict=True):
        assert uri.startswith("data:image/png;base64,")
        assert base64.b64decode(uri.split(",", 1)[1]) == fig_path.read_bytes()
    # nothing fetched from a host; plotly.js inlined exactly once, a div per plot
    assert external_links(page) == []
    assert text.count(get_plotlyjs()[:2000]) == 1
    assert "cdn.plot.ly/plotly" not in text.split(get_plotlyjs()[:2000])[0]
    assert {"plot-0", "plot-1"} <= set(page.ids)
    assert text.count("Plotly.newPlot(") == 2
    assert "default-src 'none'" in text  # the CSP forbids any fetch
    # cell formatting and status classes
    first = table(page, "First table")
    assert first == [{"run": "r1", "value": "0.1235", "none": "-"}]
    second = table(page, "Second")
    assert second[0]["list"] == "1.5 / 2.25" and second[1]["list"] == "-"
    assert '<td class="ok">GOAL_REACHED</td>' in text
    assert '<td class="bad">COLLISION</td>' in text


def test_report_without_plots_has_no_script(tmp_path: Path) -> None:
    path = write_html_report(tmp_path / "r.html", title="t", tables=[("T", [{"a": 1}])])
    text, page = parse(path)
    assert "<script" not in text
    assert external_links(page) == []


def test_report_refuses_a_figure_that_is_not_a_png(tmp_path: Path) -> None:
    bad = tmp_path / "x.png"
    bad.write_text("not a png")
    with pytest.raises(ValueError, match="not a PNG"):
        write_html_report(tmp_path / "r.html", title="t", figures=[("x", bad)])
    with pytest.raises(FileNotFoundError):
        write_html_report(tmp_path / "r.html", title="t", figures=[("y", tmp_path / "no.png")])


def test_format_cell() -> None:
    assert format_cell(None) == "-"
    assert format_cell(math.nan) == "-"
    assert format_cell(0.000123456) == "0.0001235"
    assert format_cell(True) == "yes"
    assert format_cell(3) == "3"
    assert format_cell([0.5, None]) == "0.5 / -"


def test_wilson_interval_matches_the_readme_figures() -> None:
    lo, hi = wilson_interval(47, 50)  # README: 47/50 = 94 % [84, 98]
    assert lo == pytest.approx(0.8378, abs=1e-3) and hi == pytest.approx(0.9794, abs=1e-3)
    lo, hi = wilson_interval(0, 50)  # [0, 7.1]
    assert lo == 0.0 and hi == pytest.approx(0.0713, abs=1e-3)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def _flights() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for controller, successes in (("casc", 4), ("pid", 1)):
        for amp in (1.0, 2.5):
            for seed in range(5):
                ok = seed < successes
                failed = "COLLISION" if seed % 2 else "TIMEOUT"
                rows.append(
                    {
                        "controller": controller,
                        "wind_amplitude_mps2": amp,
                        "seed": seed,
                        "mission": "world",
                        "status": "GOAL_REACHED" if ok else failed,
                        "failure_cause": None if ok else ("tracking" if seed % 2 else "planning"),
                        "peak_xy_error_m": 0.1 + 0.01 * seed,
                        "plan_ms_median": 0.8,
                        "error": None,
                    }
                )
    rows.append({"controller": "pid", "wind_amplitude_mps2": 1.0, "seed": 9, "error": "boom"})
    return rows


def test_sweep_report_rates_outcomes_and_failure_causes(tmp_path: Path) -> None:
    flights = _flights()
    fig = png(tmp_path / "success_vs_wind_amplitude_mps2.png", "green")
    path = sweep_report_html(
        tmp_path / "report.html",
        flights,
        ["controller", "wind_amplitude_mps2"],
        title="Sweep demo",
        order={"controller": ["pid", "casc"]},
        figures=[fig],
    )
    text, page = parse(path)
    rates = table(page, "Success and collision rates per cell")
    assert [(r["controller"], r["wind_amplitude_mps2"]) for r in rates] == [
        ("pid", "1"),
        ("pid", "2.5"),
        ("casc", "1"),
        ("casc", "2.5"),
    ]
    lo, hi = wilson_interval(4, 5)
    casc = rates[2]
    assert casc["n"] == "5" and casc["errors"] == "0"
    assert casc["success [95 % Wilson CI]"] == f"4/5 = 80.0 % [{100 * lo:.1f}, {100 * hi:.1f}]"
    assert rates[0]["errors"] == "1"  # the flight that raised is not in n
    assert rates[0]["n"] == "5"
    assert rates[0]["collision [95 % Wilson CI]"].startswith("2/5 = 40.0 %")
    outcomes = table(page, "Outcomes per cell")
    assert outcomes[0]["GOAL_REACHED"] == "1" and outcomes[0]["TIMEOUT"] == "2"
    causes = table(page, "Failure causes per cell")
    assert causes[0]["failures"] == "4"
    assert causes[0]["tracking"] == "2" and causes[0]["planning"] == "2"
    assert causes[2]["failures"] == "1"
    # plots: rates, success against the numeric axis, peak error, failure causes
    assert text.count("Plotly.newPlot(") == 4
    assert "Success rate against wind_amplitude_mps2" in text
    assert len([v for t, k, v in page.links if t == "img" and v.startswith("data:image/png")]) == 1
    assert external_links(page) == []


def test_sweep_report_without_failure_cause_column(tmp_path: Path) -> None:
    flights = [{k: v for k, v in r.items() if k != "failure_cause"} for r in _flights()]
    _, page = parse(sweep_report_html(tmp_path / "r.html", flights, ["controller"]))
    captions = [str(t["caption"]) for t in page.tables]
    assert not any(c.startswith("Failure causes") for c in captions)
    assert table(page, "Success and collision rates")[0]["n"] == "10"


def _log(n: int = 50) -> FlightLog:
    t = np.linspace(0.0, 1.0, n)
    chans = {
        "t": Channel("t", "s"),
        "truth_position": Channel("truth_position", "m", 3, "W"),
        "ref_position": Channel("ref_position", "m", 3, "W"),
        "casc_bound_m": Channel("casc_bound_m", "m", 3),
    }
    data = {
        "t": t[:, None],
        "truth_position": np.column_stack([5 * t, 0.1 * np.sin(t), np.ones(n)]),
        "ref_position": np.column_stack([5 * t, np.zeros(n), np.ones(n)]),
        "casc_bound_m": np.full((n, 3), 0.167),
    }
    return FlightLog(chans, data, {"world": "world1", "world_seed": 0})


def test_flight_report_from_a_results_dict(tmp_path: Path) -> None:
    png(tmp_path / "fig04_world1_paths.png", "black")
    png(tmp_path / "fig10_casc_error_sine.png", "black")
    results = {
        "seed": 3,
        "quick": True,
        "runs": {
            "w-pid": {"status": "COLLISION", "peak_xy_error_m": 0.5, "reason": "hit pole 1"},
            "w-casc": {"status": "GOAL_REACHED", "peak_xy_error_m": 0.12, "reason": "goal"},
        },
        "rows": [
            {"run": "w-pid", "status": "COLLISION", "peak_xy_error_m": 0.5, "paper": "crashed"},
            {"run": "w-casc", "status": "GOAL_REACHED", "peak_xy_error_m": 0.12, "paper": "ok"},
        ],
    }
    path = flight_report(results, tmp_path, logs={"w-casc": _log()})
    assert path == tmp_path / "report.html"
    text, page = parse(path)
    assert "<title>tubefly reproduce: seed 3 (quick)</title>" in text
    rows = table(page, "Results")
    assert [r["run"] for r in rows] == ["w-pid", "w-casc"]
    assert rows[1]["peak_xy_error_m"] == "0.12"
    summaries = table(page, "Flight summaries")
    assert summaries[0] == {"key": "status", "w-pid": "COLLISION", "w-casc": "GOAL_REACHED"}
    assert "Fig. 4: world1 paths" in text and "Fig. 10: casc error sine" in text
    assert len([v for t, k, v in page.links if t == "img"]) == 2
    # the column chooser, the error time series and the path over world 1's poles
    assert text.count("Plotly.newPlot(") == 3
    assert "Flown paths in world1" in text
    assert external_links(page) == []


def test_flight_report_reads_results_json(tmp_path: Path) -> None:
    import json

    (tmp_path / "results.json").write_text(
        json.dumps({"seed": 0, "quick": False, "runs": {"a": {"status": "TIMEOUT"}}})
    )
    path = flight_report(tmp_path / "results.json", tmp_path, figures=[])
    _, page = parse(path)
    assert table(page, "Results") == [{"run": "a", "status": "TIMEOUT"}]
