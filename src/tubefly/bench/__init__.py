"""Benchmarks behind ``tubefly bench``: consumers of the core, never imported by it.

- :mod:`~tubefly.bench.timing`: the median-of-batches timer;
- :mod:`~tubefly.bench.core`: the plant step and one step of each controller;
- :mod:`~tubefly.bench.observer`, :mod:`~tubefly.bench.perception`,
  :mod:`~tubefly.bench.planner`: the observer, the perception chain and the planner;
- :mod:`~tubefly.bench.flights`: whole flights (real-time factors);
- :mod:`~tubefly.bench.envs`: the Gymnasium environments' steps per second (``gym`` extra);
- :mod:`~tubefly.bench.synthetic`: synthetic planner flights (tests and benchmarks).
"""

from __future__ import annotations

import importlib.util


def run_all(repeats: int = 200) -> dict[str, float]:
    """Every benchmark, as one flat dict."""
    from tubefly.bench.core import bench_controller, bench_plant
    from tubefly.bench.flights import bench_flights
    from tubefly.bench.observer import bench_observer
    from tubefly.bench.perception import bench_perception
    from tubefly.bench.planner import bench_planner

    results: dict[str, float] = {}
    results.update(bench_plant(repeats))
    results.update(bench_controller(repeats))
    results.update(bench_observer(repeats))
    results.update(bench_perception(repeats))
    results.update(bench_planner(repeats))
    results.update(bench_flights())
    if importlib.util.find_spec("gymnasium") is not None:  # the gym extra
        from tubefly.bench.envs import bench_envs

        results.update(bench_envs())
    return results
