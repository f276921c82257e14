"""Perception timings: one depth frame in world 1, the obstacle count, a collision check.

Run: ``python benchmarks/bench_perception.py [repeats]``. Prints medians in microseconds
(after warm-up, i.e. numba compilation). The logic lives in
:func:`tubefly.bench.perception.bench_perception` so ``tubefly bench`` can call it.
"""

from __future__ import annotations

import sys

from tubefly.bench.perception import bench_perception


def run(repeats: int = 200) -> dict[str, float]:
    """Medians in microseconds: depth_frame_world1_us, obstacle_count_us, collision_check_us."""
    return bench_perception(repeats)


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    for key, value in run(n).items():
        print(f"{key:24s} {value:10.2f}")
