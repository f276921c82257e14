"""Step 8 of the cycle: the cost of checked candidates, and the stops.

RTIP.md ("Selection", "No feasible candidate: emergency stop").
"""

from __future__ import annotations

import numpy as np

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
    late = config.late_collision_weight * (config.sensor_range_m - check.clear_m) ** 2
    cost = np.where(check.free, dir_cost, dir_cost + late)
    return np.where(np.isfinite(check.backup_t_rel), cost, np.inf)


def stop_primitive(t_s: float, state: np.ndarray, config: PlannerConfig) -> Primitive:
    """Emergency-stop primitive from the reference state ``(p, v, a)`` at ``t_s`` (s)."""
    return Primitive.stop(
        t_s, state[0], state[1], state[2], a_stop=config.a_stop_mps2, j_max=config.j_stop_mps3
    )


def stopping_distance(stop: Primitive) -> float:
    """Straight-line distance from a stop primitive's start to where it rests, m."""
    p_end = stop.state(stop.end_s)[0]
    return float(np.linalg.norm(p_end - stop.state(stop.t0_s)[0]))
