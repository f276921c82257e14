"""Step 8 of the cycle: the cost of checked candidates, and the stops.

RTIP.md ("Selection", "No feasible candidate: emergency stop").
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tubefly.planning.check import CheckResult
from tubefly.planning.config import PlannerConfig
from tubefly.planning.primitives import (
    Primitive,
)


def candidate_costs(
    dir_cost: np.ndarray, check: CheckResult, *, config: PlannerConfig
) -> np.ndarray:
    """Total cost of checked candidates, (n,): inf when infeasible.

    RTIP.md: a free candidate costs its direction cost; one that collides later costs
    ``0.05 (sensor_distance - travelled)^2`` more. Feasible means that its backup fits
    (``check.backup_t_rel`` finite): a stop along it ends inside what was certified
    (replacing RTIP.md's "collision closer than the safe distance is infeasible").
    """
    return _total_costs(
        np.ascontiguousarray(dir_cost, dtype=np.float64),
        check.free,
        check.clear_m,
        check.backup_t_rel,
        float(config.late_collision_weight),
        float(config.sensor_range_m),
    )


@njit(cache=True)
def _total_costs(
    dir_cost: np.ndarray,
    free: np.ndarray,
    clear_m: np.ndarray,
    backup_t_rel: np.ndarray,
    late_weight: float,
    range_m: float,
) -> np.ndarray:
    """:func:`candidate_costs` of the arrays of a :class:`CheckResult`, (n,).

    ``dir_cost`` when free, plus ``late_weight (range_m - clear_m)^2`` when not; inf
    when the backup does not fit (``backup_t_rel`` not finite).
    """
    out = np.empty(dir_cost.shape[0])
    for i in range(dir_cost.shape[0]):
        if not math.isfinite(backup_t_rel[i]):
            out[i] = math.inf
        elif free[i]:
            out[i] = dir_cost[i]
        else:
            short = range_m - clear_m[i]
            out[i] = dir_cost[i] + late_weight * (short * short)
    return out


def stop_primitive(t_s: float, state: np.ndarray, config: PlannerConfig) -> Primitive:
    """Emergency-stop primitive from the reference state ``(p, v, a)`` at ``t_s`` (s)."""
    return Primitive.stop(
        t_s, state[0], state[1], state[2], a_stop=config.a_stop_mps2, j_max=config.j_stop_mps3
    )


def stopping_distance(stop: Primitive) -> float:
    """Straight-line distance from a stop primitive's start to where it rests, m."""
    p_end = stop.state(stop.end_s)[0]
    return float(np.linalg.norm(p_end - stop.state(stop.t0_s)[0]))
