"""The paper's experiments (Sec. VIII-A), re-run: worlds 1 and 2, figures and a table.

Runs, all with the paper's mismatch (thrust gain 20 % low, drag unknown), the observer
and the depth camera in the loop, and the same world seed for every controller:

- world 1, PID and CASC, sinusoid and step crosswind (Figs. 9-12);
- world 2, CASC with the obstacle-count Phi law, sinusoid (Fig. 13);
- world 2, CASC with a fixed tight Phi (Phi_min = 0.5 m/s), to test the claim that
  widening the boundary layer in the open saves energy (control effort compared);
- world 1, the bandwidth-matched PID (CASC's closed-loop poles), sinusoid and steps:
  the fair baseline, against which ``ratio_to_matched_pid`` is taken (the default PID's
  ``ratio_to_pid`` is the paper's comparison, kept beside it);
- extra rows (not with ``quick``): SE(3) on world 1.

Every PID flies CASC's default buffer (the vehicle radius plus the corner of CASC's
tube at Phi = 0.5 m/s, ``TubeConfig.fixed_buffer_m`` None), so a comparison isolates the
controller.

Control effort is the integral over the flight of sum_i (throttle_i - hover)^2 (s), the
squared throttle deviation from the true hover throttle (not motor power).
"""

from __future__ import annotations

import importlib.util
import json
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from tubefly.sim.log import FlightLog


@dataclass(frozen=True)
class Run:
    """One flight of the reproduction: a shipped scenario and its overrides."""

    name: str
    scenario: str
    overrides: dict[str, Any] = field(default_factory=dict)
    core: bool = True  # part of --quick

    @property
    def controller(self) -> str:
        """Controller kind of the run."""
        return self.overrides["controller"]["kind"]


def paper_runs(seed: int, quick: bool) -> list[Run]:
    """The runs of the reproduction, in table order."""
    runs = []
    for wind in ("sine", "steps"):
        for kind, core in (("pid", True), ("casc", True), ("se3", False), ("pid-matched", True)):
            runs.append(
                Run(
                    f"world1-{kind}-{wind}",
                    "world1",
                    {"controller": {"kind": kind}, "disturbance": {"kind": wind}, "seed": seed},
                    core,
                )
            )
    runs.append(
        Run(
            "world2-casc-count",
            "world2",
            {
                "controller": {"kind": "casc"},
                "disturbance": {"kind": "sine"},
                "phi_law": {"kind": "count"},
                "seed": seed,
            },
        )
    )
    runs.append(
        Run(
            "world2-casc-fixed-tight",
            "world2",
            {
                "controller": {"kind": "casc"},
                "disturbance": {"kind": "sine"},
                "phi_law": {"kind": "fixed", "phi_fixed": 0.5},
                "seed": seed,
            },
        )
    )
    return [r for r in runs if r.core or not quick]


def fly_run(run: Run) -> tuple[str, dict[str, Any], FlightLog]:
    """Fly one run (top level, so a process pool can call it)."""
    from tubefly.sim.loop import fly
    from tubefly.sim.scenario import load_scenario

    result = fly(load_scenario(run.scenario, **run.overrides))
    return run.name, result.summary, result.log


# What the paper reports, per kind of row (Sec. VIII-A, Figs. 9-13).
PAPER = {
    "pid": "peak error ~0.3-0.4 m; crashed (both winds)",
    "casc": "2.5x smaller error than PID; inside the bound except isolated samples; "
    "reached the goal; estimates within 10 %",
    "se3": "not in the paper",
    "pid-matched": "not in the paper",
    "world2-casc-count": "Phi small (dense) / large (open) / moderate (sparse); less energy",
    "world2-casc-fixed-tight": "not in the paper (the energy comparison's reference)",
}

COLUMNS = [
    "run",
    "world",
    "controller",
    "wind",
    "phi_law",
    "status",
    "peak_xy_error_m",
    "rms_xy_error_m",
    "ratio_to_pid",
    "ratio_to_matched_pid",
    "tube_ratio_max",
    "frac_within_bound",
    "thrust_gain_max_rel_error",
    "thrust_gain_mean_rel_error",
    "drag_x_rel_error_mean",
    "min_clearance_m",
    "control_effort_throttle2_s",
    "phi_sections_mps",
    "effort_per_s_sections",
    "paper",
]


def table_rows(results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per run, with the ratios to both PIDs and the paper's value beside ours.

    ``ratio_to_pid``: peak horizontal error over the default PID's in the same wind (the
    paper's comparison); ``ratio_to_matched_pid``: over the bandwidth-matched PID's (the
    fair one: same closed-loop poles). World 1 only.
    """

    def ratio(s: dict[str, Any], base: dict[str, Any] | None) -> float | None:
        if base and base.get("peak_xy_error_m") and s.get("peak_xy_error_m") is not None:
            return round(s["peak_xy_error_m"] / base["peak_xy_error_m"], 3)
        return None

    rows = []
    for name, s in results.items():
        wind = s.get("disturbance")
        world1 = s.get("world") == "world1"
        pid = results.get(f"world1-pid-{wind}") if world1 else None
        matched = results.get(f"world1-pid-matched-{wind}") if world1 else None
        sections = ("dense", "open", "sparse")
        phis = [s.get(f"phi_mean_{sec}_mps") for sec in sections]
        efforts = [s.get(f"control_effort_per_s_{sec}") for sec in sections]
        paper_key = name if name.startswith("world2") else s.get("controller")
        rows.append(
            {
                "run": name,
                "world": s.get("world"),
                "controller": s.get("controller"),
                "wind": wind,
                "phi_law": s.get("phi_law"),
                "status": s.get("status"),
                "peak_xy_error_m": s.get("peak_xy_error_m"),
                "rms_xy_error_m": s.get("rms_xy_error_m"),
                "ratio_to_pid": ratio(s, pid),
                "ratio_to_matched_pid": ratio(s, matched),
                "tube_ratio_max": s.get("tube_ratio_max"),
                "frac_within_bound": s.get("frac_within_bound"),
                "thrust_gain_max_rel_error": s.get("thrust_gain_max_rel_error"),
                "thrust_gain_mean_rel_error": s.get("thrust_gain_mean_rel_error"),
                "drag_x_rel_error_mean": s.get("drag_x_rel_error_mean"),
                "min_clearance_m": s.get("min_clearance_m"),
                "control_effort_throttle2_s": s.get("control_effort_throttle2_s"),
                "phi_sections_mps": None
                if all(p is None for p in phis)
                else " / ".join("-" if p is None else f"{p:.2f}" for p in phis),
                "effort_per_s_sections": None
                if s.get("world") != "world2"
                else " / ".join("-" if e is None else f"{e:.4f}" for e in efforts),
                "paper": PAPER.get(paper_key, ""),
            }
        )
    return rows


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a GitHub Markdown table."""

    def fmt(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
        return str(v)

    head = "| " + " | ".join(COLUMNS) + " |"
    sep = "|" + "|".join("---" for _ in COLUMNS) + "|"
    body = ["| " + " | ".join(fmt(r[c]) for c in COLUMNS) + " |" for r in rows]
    return "\n".join([head, sep, *body]) + "\n"


def reproduce(
    out_dir: Path, *, quick: bool = False, seed: int = 0, workers: int = 2, progress: Any = None
) -> list[dict[str, Any]]:
    """Fly every run, write the figures, results.json and results.md; return the rows."""
    from tubefly.viz.paper_figures import write_paper_figures

    out_dir.mkdir(parents=True, exist_ok=True)
    runs = paper_runs(seed, quick)
    results: dict[str, dict[str, Any]] = {}
    logs: dict[str, FlightLog] = {}
    ctx = get_context("spawn")
    with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=ctx) as pool:
        for name, summary, log in pool.map(fly_run, runs):
            results[name], logs[name] = summary, log
            if progress is not None:
                progress(name, summary)
    ordered = {r.name: results[r.name] for r in runs}
    rows = table_rows(ordered)
    (out_dir / "results.json").write_text(
        json.dumps({"seed": seed, "quick": quick, "runs": ordered, "rows": rows}, indent=1) + "\n"
    )
    (out_dir / "results.md").write_text(
        f"# tubefly reproduce (seed {seed}{', quick' if quick else ''})\n\n"
        + markdown_table(rows)
        + "\nControl effort: integral of sum_i (throttle_i - hover)^2 over the flight, s; "
        "per section (world 2: dense / open / sparse): its mean there, per second.\n"
    )
    write_paper_figures(out_dir, logs, ordered, seed)
    if importlib.util.find_spec("plotly") is not None:
        from tubefly.viz.report import flight_report

        flight_report(
            {"seed": seed, "quick": quick, "runs": ordered, "rows": rows}, out_dir, logs=logs
        )
    if importlib.util.find_spec("rerun") is not None:  # one recording per run, ~3 MB each
        from tubefly.sim.scenario import load_scenario
        from tubefly.viz.recording import record_flight

        for run in runs:
            sc = load_scenario(run.scenario, **run.overrides)
            record_flight(logs[run.name], sc, out_dir / run.name)
    return rows
