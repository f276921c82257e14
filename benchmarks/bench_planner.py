"""Planning latency of R-TIP with a full cloud memory (4 stored 64 x 48 clouds + newest).

Runs :func:`tubefly.bench.planner.bench_planner` (synthetic world-1-like pole forests,
5 m/s, perfect tracking) and prints the medians and 99th percentiles in ms. Targets
(the speed issue): median <= 0.3 ms, p99 <= 5 ms.

    .venv/bin/python benchmarks/bench_planner.py [--repeats 400] [--json]
"""

from __future__ import annotations

import argparse
import json

from tubefly.bench.planner import bench_planner

TARGETS_MS = {"replan_ms_median": 0.3, "replan_ms_p99": 5.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=400, help="timed planning cycles")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    bench_planner(repeats=20)  # warm-up: numba compilation, caches
    results = bench_planner(repeats=args.repeats)
    if args.json:
        print(json.dumps(results))
        return
    for key, value in results.items():
        target = TARGETS_MS.get(key)
        verdict = "" if target is None else ("  ok" if value <= target else f"  > {target}")
        print(f"{key:28s} {value:8.3f}{verdict}")


if __name__ == "__main__":
    main()
