"""Whole-flight benchmarks: simulated seconds per wall second."""

from __future__ import annotations

from typing import Any

import numpy as np

FLIGHTS: dict[str, tuple[str, dict[str, Any]]] = {
    "hover": ("hover", {}),
    "track": ("track", {"disturbance": {"kind": "sine"}}),
    "world1": ("world1", {}),
}
"""Key -> (scenario, overrides): hover; the figure eight in a sine crosswind (the speed
issue's tracking figure); world 1, seed 0, CASC, sine crosswind (the forest figure)."""


def bench_flights(repeats: int = 3) -> dict[str, float]:
    """Whole flights, compiled code cached: simulated seconds per wall second (medians).

    ``flight_<key>_rtf`` for each of :data:`FLIGHTS`. The world-1 flight has everything
    in the loop: 1 kHz physics, IMU and observer, the depth camera, obstacle counting,
    the planner and CASC. One flight first, untimed, loads (or compiles) the kernels.
    """
    from tubefly.sim.loop import fly
    from tubefly.sim.scenario import load_scenario

    out = {}
    for key, (name, overrides) in FLIGHTS.items():
        scenario = load_scenario(name, **overrides)
        fly(scenario)  # warm-up: loads (or compiles) the cached machine code
        runs = [fly(scenario).summary["realtime_factor"] for _ in range(repeats)]
        out[f"flight_{key}_rtf"] = float(np.median(runs))
    return out
