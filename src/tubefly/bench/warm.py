"""Compile, and cache on disk, every kernel a flight runs: once, after installing.

numba compiles a kernel the first time it is called with a new combination of argument
types and keeps the machine code in ``__pycache__`` next to the sources (or under
``NUMBA_CACHE_DIR``), where every later process finds it. A first flight in a fresh
install would otherwise spend most of its wall time compiling (``tubefly bench``'s
``cold_start_s``); ``make``'s set-up runs this module once instead:

    .venv/bin/python -m tubefly.bench.warm

It flies the shipped scenarios a first flight or sweep meets (world 1 with CASC, the
thicket, the figure-eight track, and hover with each position loop) and prints what it
took.
"""

from __future__ import annotations

import time
from typing import Any

WARM_FLIGHTS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("world1", {}),
    ("thicket", {"timeout_s": 8.0}),
    ("track", {}),
    ("hover", {"controller": {"kind": "pid"}}),
    ("hover", {"controller": {"kind": "pid-matched"}}),
    ("hover", {"controller": {"kind": "se3"}}),
    ("hover", {"disturbance": {"kind": "gusts"}}),
)
"""(scenario, overrides) of the warm-up flights: together they call every kernel."""


def warm(flights: tuple[tuple[str, dict[str, Any]], ...] = WARM_FLIGHTS) -> list[tuple[str, float]]:
    """Fly ``flights``; returns (name, wall s) of each (the first pays the compilation)."""
    from tubefly.sim.loop import fly
    from tubefly.sim.scenario import load_scenario

    out = []
    for name, overrides in flights:
        t0 = time.perf_counter()
        fly(load_scenario(name, **overrides))
        label = name + "".join(f" {k}={v}" for k, v in overrides.items())
        out.append((label, time.perf_counter() - t0))
    return out


def main() -> None:
    """Warm the cache and say how long each flight took."""
    t0 = time.perf_counter()
    for label, wall in warm():
        print(f"tubefly warm-up: {label}: {wall:.1f} s", flush=True)
    print(f"tubefly warm-up: compiled kernels cached in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
