"""Statistics shared by the reports: success of a flight, and binomial intervals.

Used by :mod:`tubefly.experiments.sweeps.report` and :mod:`tubefly.viz.report` alike, so
the Markdown and the HTML report give the same numbers.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping
from typing import Any


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n.

    With p = k/n and z the standard normal quantile of (1 + confidence)/2::

        centre = (p + z^2 / (2n)) / (1 + z^2 / n)
        half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / (4 n^2))

    (E. B. Wilson, JASA 22, 1927). Returns ``(nan, nan)`` for n = 0.
    """
    if n < 0 or not 0 <= k <= max(n, 0):
        raise ValueError(f"wilson_interval: need 0 <= k <= n (got k={k}, n={n})")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"wilson_interval: confidence must be in (0, 1) (got {confidence})")
    if n == 0:
        return math.nan, math.nan
    z = statistics.NormalDist().inv_cdf(0.5 + confidence / 2.0)
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def is_success(row: Mapping[str, Any]) -> bool:
    """Whether a flight succeeded: GOAL_REACHED, or COMPLETED for a flight without world."""
    status = row.get("status")
    if status == "GOAL_REACHED":
        return True
    return status == "COMPLETED" and row.get("mission") != "world"
