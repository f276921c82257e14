"""Timing helper of every benchmark: medians over repeated timed batches.

Each component is timed in batches (to keep the timer's own cost out) after a warm-up
that pays numba's compilation; the median of the per-call batch means is reported.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def median_us(fn: Callable[[], object], repeats: int, batch: int = 50) -> float:
    """Median over ``repeats`` batches of the mean time of one call, in microseconds."""
    for _ in range(5):
        fn()
    times = np.empty(repeats)
    for r in range(repeats):
        t0 = time.perf_counter_ns()
        for _ in range(batch):
            fn()
        times[r] = (time.perf_counter_ns() - t0) / batch
    return float(np.median(times) / 1000.0)
