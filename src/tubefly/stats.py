"""Statistics shared by the reports: success of a flight, and binomial intervals.

Used by :mod:`tubefly.experiments.sweeps.report` and :mod:`tubefly.viz.report` alike, so
the Markdown and the HTML report give the same numbers.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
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


def _order_key(value: Any, order: Sequence[Any] | None) -> tuple[int, Any]:
    """Sort key of a cell value: its place in ``order`` if listed, else after, by text."""
    if order is not None and value in order:
        return (0, order.index(value))
    return (1, str(value))


def group_cells(
    rows: Iterable[Mapping[str, Any]],
    axes: Sequence[str],
    order: Mapping[str, Sequence[Any]] | None = None,
) -> list[tuple[tuple[Any, ...], list[Mapping[str, Any]]]]:
    """Rows grouped by their values on ``axes``: ``[(cell values, rows)]``, sorted.

    Cells are sorted by ``order`` (per axis, the order of its values), then by text.
    """
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row.get(a) for a in axes), []).append(row)
    order = order or {}
    keys = sorted(
        groups, key=lambda k: [_order_key(v, order.get(a)) for a, v in zip(axes, k, strict=True)]
    )
    return [(k, groups[k]) for k in keys]
