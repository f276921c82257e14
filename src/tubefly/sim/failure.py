"""Why a flight did not reach its goal: one cause, computed after the flight.

Metrics may read truth (the flight software may not). With the tube holding (the
controller's guarantee) and a planner that keeps the reference the buffer away from
every obstacle it knows, a collision has exactly two possible causes (``SAFETY.md``):
the tube did not hold, or the map was wrong. :func:`failure_cause` says which, from the
log, the world and what the camera truly saw:

- ``tube_violation``: the horizontal tracking error (truth minus reference) exceeded the
  tube the buffer assumed (buffer minus the vehicle radius: Phi/lambda's corner for
  CASC, the same number for a controller without a tube) in the ``window_s`` before the
  collision;
- ``obstacle_unseen``: the obstacle hit was never in any depth frame;
- ``reference_in_buffer``: the reference came within the pole's radius plus the buffer
  of the obstacle after it had been seen (the planner let it in);
- ``obstacle_forgotten``: seen, but the planner's map at the collision held no point of
  it;
- ``unexplained``: none of these (should not happen: the tube and the buffer together
  keep the truth clear);
- ``out_of_bounds``; ``goal_overshoot`` (came within ``3 x goal_radius`` of the goal
  and timed out); ``stuck`` (timed out having moved less than 2 m in its last 10 s);
  ``timeout``; other statuses in lower case (``numerical_failure``, ...).

A ground collision is a ``tube_violation`` when the vertical error exceeded the vertical
tube, and ``reference_in_buffer`` otherwise.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from tubefly.sim.log import FlightLog
from tubefly.world.forest import World

SUCCESS = ("GOAL_REACHED", "COMPLETED")
"""Statuses that are not failures."""

CAUSES = (
    "tube_violation",
    "reference_in_buffer",
    "obstacle_unseen",
    "obstacle_forgotten",
    "unexplained",
    "out_of_bounds",
    "goal_overshoot",
    "stuck",
    "timeout",
)
"""The causes, in the order of the failure table."""


def failure_cause(
    status: str,
    log: FlightLog,
    *,
    world: World | None,
    vehicle_radius_m: float,
    seen_first_s: Mapping[int, float],
    collision: tuple[float, str, int | None] | None,
    goal: np.ndarray | None,
    goal_radius_m: float,
    map_distance: Callable[[np.ndarray], np.ndarray] | None = None,
    window_s: float = 3.0,
) -> dict[str, Any]:
    """``failure_cause``, ``failure_time_s`` and ``failure_obstacle`` of a flight.

    Args:
        status: the flight's exit status.
        log: its log (truth, reference, ``buffer_m`` and CASC's ``casc_bound_m`` when
            logged).
        world: the world flown (None: no obstacles).
        vehicle_radius_m: the radius the buffer includes (nominal), m.
        seen_first_s: pole index -> first time a depth pixel truly met it, s.
        collision: ``(time s, description, pole index or None for the ground)``.
        goal: (3,) goal, m, W (None: no goal).
        goal_radius_m: goal radius, m.
        map_distance: distance from query points ((m, 3) m, W) to the planner's map at
            the end of the flight (for ``obstacle_forgotten``).
        window_s: how far before the collision a tube violation counts, s.
    """
    out: dict[str, Any] = {"failure_cause": None, "failure_time_s": None, "failure_obstacle": None}
    if status in SUCCESS:
        return out
    t = np.ravel(log["t"]) if len(log) else np.zeros(0)
    if status == "COLLISION" and collision is not None:
        t_hit, _, pole = collision
        out["failure_time_s"] = round(float(t_hit), 4)
        out["failure_obstacle"] = "ground" if pole is None else int(pole)
        out["failure_cause"] = _collision_cause(
            log, t, t_hit, pole, world, vehicle_radius_m, seen_first_s, map_distance, window_s
        )
        return out
    if status == "OUT_OF_BOUNDS":
        out["failure_cause"] = "out_of_bounds"
        out["failure_time_s"] = round(float(t[-1]), 4) if t.size else None
        return out
    if status == "TIMEOUT":
        out["failure_time_s"] = round(float(t[-1]), 4) if t.size else None
        pos = log["truth_position"] if t.size else np.zeros((0, 3))
        if goal is not None and pos.size:
            closest = float(np.min(np.linalg.norm(pos - goal, axis=1)))
            if closest <= 3.0 * goal_radius_m:
                out["failure_cause"] = "goal_overshoot"
                return out
        recent = pos[t >= t[-1] - 10.0] if pos.size else pos
        moved = float(np.max(np.linalg.norm(recent - recent[-1], axis=1))) if len(recent) else 0.0
        out["failure_cause"] = "stuck" if moved < 2.0 else "timeout"
        return out
    out["failure_cause"] = status.lower()
    out["failure_time_s"] = round(float(t[-1]), 4) if t.size else None
    return out


def _allowed_error(log: FlightLog, vehicle_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The tube the buffer assumed, horizontally and vertically, per log sample, m."""
    n = len(log)
    if "buffer_m" in log.data:
        horizontal = np.ravel(log["buffer_m"]) - vehicle_radius_m
    else:
        horizontal = np.full(n, np.inf)
    if "casc_bound_m" in log.data:
        vertical = np.asarray(log["casc_bound_m"])[:, 2]
    else:
        vertical = horizontal / np.sqrt(2.0)
    return horizontal, vertical


def _collision_cause(
    log: FlightLog,
    t: np.ndarray,
    t_hit: float,
    pole: int | None,
    world: World | None,
    vehicle_radius_m: float,
    seen_first_s: Mapping[int, float],
    map_distance: Callable[[np.ndarray], np.ndarray] | None,
    window_s: float,
) -> str:
    truth, ref = log["truth_position"], log["ref_position"]
    err = truth - ref
    allowed_xy, allowed_z = _allowed_error(log, vehicle_radius_m)
    recent = (t >= t_hit - window_s) & (t <= t_hit) & np.isfinite(err).all(axis=1)
    e_xy = np.linalg.norm(err[:, :2], axis=1)
    if pole is None:  # the ground
        if np.any(np.abs(err[recent, 2]) > allowed_z[recent] + 1e-9):
            return "tube_violation"
        return "reference_in_buffer"
    if pole not in seen_first_s:
        return "obstacle_unseen"
    if np.any(e_xy[recent] > allowed_xy[recent] + 1e-9):
        return "tube_violation"
    assert world is not None
    centre, radius = world.pole_xy[pole], float(world.pole_radius[pole])
    after = t >= seen_first_s[pole]
    clearance = np.linalg.norm(ref[:, :2] - centre, axis=1) - radius
    buffer = allowed_xy + vehicle_radius_m
    if np.any(clearance[after] < buffer[after] - 1e-3):
        return "reference_in_buffer"
    if map_distance is not None:
        z = np.linspace(0.3, 2.5, 8)
        ang = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
        ring = np.stack(
            [
                np.repeat(centre[0] + radius * np.cos(ang), len(z)),
                np.repeat(centre[1] + radius * np.sin(ang), len(z)),
                np.tile(z, len(ang)),
            ],
            axis=1,
        )
        if float(np.min(map_distance(ring))) > 0.2:
            return "obstacle_forgotten"
    return "unexplained"
