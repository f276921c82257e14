"""The truth checks of a tick (compiled): finite state, bounds, collision, goal, tracking.

Used by the Python tick loop (:mod:`tubefly.sim.loop`) and by the compiled one
(:mod:`tubefly.sim.kernel`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tubefly.world.collision import Hit, check_collision_nb

STATE_OK, STATE_NOT_FINITE, STATE_OUT_OF_BOUNDS = 0, 1, 2


@njit(cache=True)
def check_state(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> int:
    """STATE_NOT_FINITE, STATE_OUT_OF_BOUNDS (position outside [lo, hi]) or STATE_OK."""
    for v in x:
        if not np.isfinite(v):
            return STATE_NOT_FINITE
    for i in range(3):
        if x[i] < lo[i] or x[i] > hi[i]:
            return STATE_OUT_OF_BOUNDS
    return STATE_OK


STATE_COLLISION, STATE_AT_GOAL = 3, 4


@njit(cache=True)
def check_world_state(
    x: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    radius: float,
    airborne: bool,
    goal: np.ndarray,
    goal_radius: float,
    poles: np.ndarray,
    grid_f: np.ndarray,
    grid_i: np.ndarray,
    cell_start: np.ndarray,
    cell_items: np.ndarray,
    bounds_min: np.ndarray,
    bounds_max: np.ndarray,
) -> tuple[int, float, int, int]:
    """All truth checks of a tick in a world, in order: (code, clearance m, pole, hit).

    code: check_state's, then STATE_COLLISION (poles or, once airborne, the ground), then
    STATE_AT_GOAL (within ``goal_radius`` of ``goal``; pass a NaN goal to never stop).
    """
    code = check_state(x, lo, hi)
    if code != STATE_OK:
        return code, np.inf, -1, 0
    clearance, pole, collided, hit, _ = check_collision_nb(
        x[0:3],
        radius,
        airborne,
        poles,
        grid_f,
        grid_i,
        cell_start,
        cell_items,
        bounds_min,
        bounds_max,
    )
    if collided and hit != Hit.BOUNDS:
        return STATE_COLLISION, clearance, pole, hit
    d2 = (x[0] - goal[0]) ** 2 + (x[1] - goal[1]) ** 2 + (x[2] - goal[2]) ** 2
    if d2 <= goal_radius * goal_radius:
        return STATE_AT_GOAL, clearance, pole, hit
    return STATE_OK, clearance, pole, hit


STATE_TRACKING_LOST = 5


@njit(cache=True)
def check_mission_state(
    x: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    ref: np.ndarray,
    limit_m: float,
    radius: float,
    airborne: np.ndarray,
) -> int:
    """The truth checks of a hover or track tick without a world, in order.

    check_state's codes, then STATE_COLLISION (once airborne, i.e. once the sphere's
    bottom has been above the ground, the sphere touches the ground; ``airborne[0]``
    holds that flag), then STATE_TRACKING_LOST (the position farther than ``limit_m``
    from the reference position ``ref``).
    """
    code = check_state(x, lo, hi)
    if code != STATE_OK:
        return code
    if x[2] > radius:
        airborne[0] = 1.0
    elif airborne[0] > 0.0 and x[2] - radius <= 0.0:
        return STATE_COLLISION
    d2 = (x[0] - ref[0]) ** 2 + (x[1] - ref[1]) ** 2 + (x[2] - ref[2]) ** 2
    if d2 > limit_m * limit_m:
        return STATE_TRACKING_LOST
    return STATE_OK
