"""The planner benchmark: planning latency over synthetic world-1-like forests."""

from __future__ import annotations

import time

import numpy as np

from tubefly.bench.synthetic import fly_synthetic, random_forest
from tubefly.planning.config import PlannerConfig, PlannerStatus, PlanReport
from tubefly.planning.rtip import RtipPlanner


def bench_planner(repeats: int = 200) -> dict[str, float]:
    """Planning latency with a full memory (4 stored 64 x 48 clouds + the newest), ms.

    Flies the planner through synthetic world-1-like forests (150 poles of 0.15 m in
    60 x 20 m, buffer 0.47 m = 0.3 + 0.5 / 3) at 5 m/s with perfect tracking, and times
    ``repeats`` planning cycles once the memory holds 4 stored clouds (the cloud's k-d
    tree build included):

    - ``replan_ms_median``, ``replan_ms_p99``: every cycle (the current primitive is
      re-checked, and a new one searched when it is beaten or blocked);
    - ``full_replan_ms_median``, ``full_replan_ms_p99``: the same frames with the
      current primitive dropped, so the whole candidate search runs each time;
    - ``candidates_checked_mean``: candidates checked per cycle (full search);
    - ``replan_cpu_ms_median``, ``full_replan_cpu_ms_median``: the same cycles' median
      thread CPU time (``time.thread_time``), which time a shared machine gives other
      jobs does not inflate: for comparing code in runs of a noisy hour (the cloud's
      map insert included, like the latency).
    """
    cfg = PlannerConfig(takeoff_wait_s=0.0)
    buffer = 0.3 + 0.5 / 3.0
    lat: dict[bool, list[float]] = {False: [], True: []}
    cpu: dict[bool, list[float]] = {False: [], True: []}
    checked: list[float] = []
    seed = 0
    while min(len(lat[False]), len(lat[True])) < repeats and seed < 50:
        rng = np.random.default_rng(seed)
        poles = random_forest(rng)
        for force in (False, True):
            planner = RtipPlanner(
                cfg, start_position=np.array([0.0, 0.0, 1.5]), goal=np.array([80.0, 0.0, 1.5])
            )
            cycle_cpu_ms = _timed_cpu(planner)
            warm_s = cfg.memory_period_s * cfg.memory_clouds
            reports = fly_synthetic(
                planner,
                poles,
                duration_s=min(warm_s + repeats / 60.0 + 1.0, 14.0),
                buffer_m=buffer,
                force_replan=force,
            ).reports
            for r, cpu_ms in zip(reports, cycle_cpu_ms, strict=True):
                if r.t_s >= warm_s and r.status in (
                    PlannerStatus.CRUISE,
                    PlannerStatus.EMERGENCY_STOP,
                ):
                    lat[force].append(r.latency_ms)
                    cpu[force].append(cpu_ms)
                    if force:
                        checked.append(r.n_candidates_checked)
        seed += 1
    a, b = np.array(lat[False][:repeats]), np.array(lat[True][:repeats])
    return {
        "replan_ms_median": float(np.median(a)),
        "replan_ms_p99": float(np.percentile(a, 99)),
        "full_replan_ms_median": float(np.median(b)),
        "full_replan_ms_p99": float(np.percentile(b, 99)),
        "candidates_checked_mean": float(np.mean(checked)) if checked else 0.0,
        "replan_cpu_ms_median": float(np.median(cpu[False][:repeats])),
        "full_replan_cpu_ms_median": float(np.median(cpu[True][:repeats])),
    }


def _timed_cpu(planner: RtipPlanner) -> list[float]:
    """Wrap ``planner.on_cloud`` so that each cycle's thread CPU time (ms) is recorded."""
    times: list[float] = []
    on_cloud = planner.on_cloud

    def timed(*args: object, **kwargs: object) -> PlanReport:
        t0 = time.thread_time()
        report = on_cloud(*args, **kwargs)
        times.append((time.thread_time() - t0) * 1e3)
        return report

    planner.on_cloud = timed  # type: ignore[method-assign]
    return times
