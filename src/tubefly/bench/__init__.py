"""Benchmarks behind ``tubefly bench``: consumers of the core, never imported by it.

- :mod:`~tubefly.bench.timing`: the median-of-batches timer;
- :mod:`~tubefly.bench.core`: the plant step and one step of each controller;
- :mod:`~tubefly.bench.observer`, :mod:`~tubefly.bench.perception`,
  :mod:`~tubefly.bench.planner`: the observer, the perception chain and the planner;
- :mod:`~tubefly.bench.flights`: whole flights (real-time factors);
- :mod:`~tubefly.bench.rotorpy_circle`: RotorPy's SE(3) circle beside tubefly's track
  (``rotorpy`` extra);
- :mod:`~tubefly.bench.startup`: ``import tubefly``, ``tubefly --help`` and the first
  flight with and without a compile cache; :mod:`~tubefly.bench.warm` fills the cache;
- :mod:`~tubefly.bench.envs`: the Gymnasium environments' steps per second (``gym`` extra);
- :mod:`~tubefly.bench.synthetic`: synthetic planner flights (tests and benchmarks).
"""

from __future__ import annotations

import importlib.util


def run_all(repeats: int = 200, *, cold: bool = True) -> dict[str, float]:
    """Every benchmark, as one flat dict (``cold``: the first flight with an empty cache)."""
    from tubefly.bench.core import bench_controller, bench_plant
    from tubefly.bench.flights import bench_flights
    from tubefly.bench.observer import bench_observer
    from tubefly.bench.perception import bench_perception
    from tubefly.bench.planner import bench_planner
    from tubefly.bench.startup import bench_startup

    results: dict[str, float] = {}
    results.update(bench_plant(repeats))
    results.update(bench_controller(repeats))
    results.update(bench_observer(repeats))
    results.update(bench_perception(repeats))
    results.update(bench_planner(repeats))
    results.update(bench_flights())
    if importlib.util.find_spec("rotorpy") is not None:  # the rotorpy extra
        from tubefly.bench.rotorpy_circle import bench_rotorpy

        side = bench_rotorpy()
        results["rotorpy_se3_circle_rtf"] = side["rotorpy_se3_circle_rtf"]
        results["track_over_rotorpy"] = side["track_over_rotorpy"]
    if importlib.util.find_spec("gymnasium") is not None:  # the gym extra
        from tubefly.bench.envs import bench_envs

        results.update(bench_envs())
    results.update(bench_startup(cold=cold))
    return results
