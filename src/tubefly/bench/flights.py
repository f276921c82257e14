"""Whole-flight benchmarks: simulated seconds per wall second."""

from __future__ import annotations

import numpy as np


def bench_flights(repeats: int = 3) -> dict[str, float]:
    """Whole flights, compiled code cached: simulated seconds per wall second (median).

    The world-1 flight has everything in the loop: 1 kHz physics, IMU and observer, the
    depth camera, obstacle counting, the planner and CASC (sine crosswind, seed 0).
    """
    from tubefly.sim.loop import fly
    from tubefly.sim.scenario import load_scenario

    out = {}
    for name in ("hover", "world1"):
        scenario = load_scenario(name)
        fly(scenario)  # warm-up: loads (or compiles) the cached machine code
        runs = [fly(scenario).summary["realtime_factor"] for _ in range(repeats)]
        out[f"{name}_flight_realtime_factor"] = float(np.median(runs))
    return out
