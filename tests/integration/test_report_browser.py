"""report.html as a person sees it: rendered by a real headless Chromium (via Playwright).

Asserts: no script error and no console error, no network request at all (the page is
opened with the network cut; any request other than the file itself is recorded), every
table, plot and figure rendered (an element screenshot of each that is not a single
colour), plotly's traces drawn, and the plot's dropdown working.

Needs Debian's ``chromium`` (``apt-get install chromium``) and ``playwright`` (pip; its
own browser download is not used). Skipped with a one-line reason when either is missing.
"""

from __future__ import annotations

import io
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("plotly")

from tubefly.sim.log import Channel, FlightLog
from tubefly.viz.report import flight_report, sweep_report_html

pytestmark = pytest.mark.integration

CHROMIUM = os.environ.get("TUBEFLY_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


def _png(path: Path, title: str) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 2.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    x = np.linspace(0, 10, 200)
    ax.plot(x, np.sin(x))
    ax.set_title(title)
    fig.savefig(path, dpi=80)
    return path


def _log(n: int = 400) -> FlightLog:
    t = np.arange(n) * 0.01
    data = {
        "t": t[:, None],
        "truth_position": np.column_stack([5 * t, 0.1 * np.sin(3 * t), np.ones(n)]),
        "ref_position": np.column_stack([5 * t, np.zeros(n), np.ones(n)]),
        "casc_bound_m": np.full((n, 3), 0.167),
        "casc_phi_mps": np.full((n, 3), 0.5),
    }
    widths = {"t": 1, "truth_position": 3, "ref_position": 3, "casc_bound_m": 3, "casc_phi_mps": 3}
    chans = {k: Channel(k, "-", w) for k, w in widths.items()}
    return FlightLog(chans, data, {"world": "world1", "world_seed": 0})


def _reproduce_report(folder: Path) -> Path:
    _png(folder / "fig04_world1_paths.png", "paths")
    _png(folder / "fig09_pid_error_sine.png", "PID error")
    runs = {
        "world1-pid-sine": {
            "status": "COLLISION",
            "peak_xy_error_m": 0.498,
            "min_clearance_m": -0.0025,
        },
        "world1-casc-sine": {
            "status": "GOAL_REACHED",
            "peak_xy_error_m": 0.124,
            "min_clearance_m": 0.21,
        },
    }
    results = {
        "seed": 0,
        "quick": True,
        "runs": runs,
        "rows": [{"run": k, **v, "paper": "see the paper"} for k, v in runs.items()],
    }
    (folder / "results.json").write_text(json.dumps(results))
    return flight_report(folder / "results.json", folder, logs={"world1-casc-sine": _log()})


def _sweep_report(folder: Path) -> Path:
    flights = []
    for controller, k in (("casc", 9), ("pid", 2)):
        for amp in (1.0, 2.0, 3.0):
            for seed in range(10):
                ok = seed < k
                flights.append(
                    {
                        "controller": controller,
                        "wind_amplitude_mps2": amp,
                        "seed": seed,
                        "status": "GOAL_REACHED" if ok else "COLLISION",
                        "failure_cause": None if ok else ("pole" if seed % 2 else "ground"),
                        "peak_xy_error_m": (0.12 if controller == "casc" else 0.45) + 0.01 * seed,
                        "plan_ms_median": 0.9,
                        "error": None,
                    }
                )
    fig = _png(folder / "success_vs_wind_amplitude_mps2.png", "success")
    return sweep_report_html(
        folder / "report.html",
        flights,
        ["controller", "wind_amplitude_mps2"],
        title="Sweep in the browser",
        figures=[fig],
    )


def _not_blank(png: bytes, min_fraction: float = 0.005) -> tuple[bool, int, float]:
    """(ok, number of colours, fraction of pixels not of the most common colour)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(png), format="png")
    rgb = (np.asarray(img)[..., :3] * 255).round().astype(np.uint32).reshape(-1, 3)
    packed = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    colours, counts = np.unique(packed, return_counts=True)
    other = 1.0 - counts.max() / counts.sum()
    return len(colours) > 1 and other >= min_fraction, len(colours), other


def _open(browser: Any, path: Path) -> tuple[Any, Any, list[str], list[str]]:
    """A page showing path, offline; (context, page, errors, requests to anything else)."""
    context = browser.new_context(viewport={"width": 1400, "height": 1000}, offline=True)
    page = context.new_page()
    errors: list[str] = []
    requests: list[str] = []
    page.on(
        "console",
        lambda m: errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None,
    )
    page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
    url = path.resolve().as_uri()

    def route(r: Any) -> None:
        if r.request.url == url or r.request.url.startswith("data:"):
            r.continue_()
        else:
            requests.append(r.request.url)
            r.abort()

    page.route("**/*", route)
    page.goto(url, wait_until="load")
    return context, page, errors, requests


def _check_page(page: Any, n_tables: int, n_plots: int, n_figures: int) -> None:
    # plotly draws asynchronously: wait until every plot has its SVG and its traces
    page.wait_for_function(
        """n => {
            const plots = document.querySelectorAll('.report-plot-wrap .js-plotly-plot');
            return plots.length === n && [...plots].every(
                p => p.querySelector('svg.main-svg') && p.querySelectorAll('g.trace').length > 0);
        }""",
        arg=n_plots,
        timeout=20000,
    )
    tables = page.locator("table.report-table")
    assert tables.count() == n_tables
    for i in range(n_tables):
        el = tables.nth(i)
        assert el.locator("tbody tr").count() >= 1
        ok, colours, other = _not_blank(el.screenshot())
        assert ok, f"table {i} looks blank ({colours} colours, {other:.3%} not background)"
    plots = page.locator(".report-plot-wrap .js-plotly-plot")
    assert plots.count() == n_plots
    for i in range(n_plots):
        el = plots.nth(i)
        box = el.bounding_box()
        assert box is not None and box["width"] > 300 and box["height"] > 200
        ok, colours, other = _not_blank(el.screenshot(), min_fraction=0.02)
        assert ok, f"plot {i} looks blank ({colours} colours, {other:.3%} not background)"
    figures = page.locator("img.report-figure")
    assert figures.count() == n_figures
    for i in range(n_figures):
        el = figures.nth(i)
        el.scroll_into_view_if_needed()
        assert el.evaluate("img => img.complete && img.naturalWidth > 0")
        ok, colours, other = _not_blank(el.screenshot())
        assert ok, f"figure {i} looks blank ({colours} colours, {other:.3%} not background)"


def test_reproduce_report_renders_in_chromium(browser: Any, tmp_path: Path) -> None:
    path = _reproduce_report(tmp_path)
    context, page, errors, requests = _open(browser, path)
    try:
        # results + summaries; the column chooser, error, Phi, paths; two PNGs
        _check_page(page, n_tables=2, n_plots=4, n_figures=2)
        # the dropdown switches the bar chart to another column, as a click would
        chooser = page.locator(".report-plot-wrap .js-plotly-plot").first
        title = chooser.locator(".ytitle")
        assert title.text_content() == "peak_xy_error_m"
        chooser.locator(".updatemenu-header").click()
        chooser.locator(".updatemenu-dropdown-button", has_text="min_clearance_m").click()
        page.wait_for_function(
            "el => el.textContent === 'min_clearance_m'", arg=title.element_handle()
        )
        page.screenshot(path=str(tmp_path / "report.png"), full_page=True)
    finally:
        context.close()
    assert errors == []
    assert requests == []


def test_sweep_report_renders_in_chromium(browser: Any, tmp_path: Path) -> None:
    path = _sweep_report(tmp_path)
    context, page, errors, requests = _open(browser, path)
    try:
        # rates, outcomes, failure causes; rates, success vs amplitude, peak error, causes
        _check_page(page, n_tables=3, n_plots=4, n_figures=1)
        rates = page.locator("table.report-table").first
        assert "9/10 = 90.0 %" in rates.inner_text()
    finally:
        context.close()
    assert errors == []
    assert requests == []
