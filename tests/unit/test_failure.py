"""Facts about failure causes: each one from a constructed flight whose cause is known."""

from __future__ import annotations

import numpy as np
import pytest

from tubefly.sim.failure import failure_cause
from tubefly.sim.log import Channel, FlightLog
from tubefly.sim.metrics import reference_clearance
from tubefly.world.forest import World

POLE = np.array([[10.0, 0.0, 0.15, 5.0]])
WORLD = World(
    poles=POLE,
    bounds_min=np.array([-5.0, -12.0, 0.0]),
    bounds_max=np.array([30.0, 12.0, 5.0]),
    start=np.zeros(3),
    goal=np.array([20.0, 0.0, 1.5]),
)
RADIUS = 0.3
BUFFER = 0.536


def flight(ref_y: float, err_y: float, t_end: float = 2.0) -> FlightLog:
    """A straight flight along x at 5 m/s toward the pole, the reference at y = ref_y,
    the truth offset by err_y from it."""
    t = np.arange(0.0, t_end, 0.01)
    ref = np.column_stack([10.0 - 5.0 * (t_end - t), np.full(len(t), ref_y), np.full(len(t), 1.5)])
    truth = ref + np.array([0.0, err_y, 0.0])
    data = {
        "t": t[:, None],
        "truth_position": truth,
        "ref_position": ref,
        "buffer_m": np.full((len(t), 1), BUFFER),
    }
    chans = {
        "t": Channel("t", "s"),
        "truth_position": Channel("truth_position", "m", 3),
        "ref_position": Channel("ref_position", "m", 3),
        "buffer_m": Channel("buffer_m", "m"),
    }
    return FlightLog(chans, data)


def cause(log: FlightLog, status: str = "COLLISION", seen=None, map_distance=None, **kw):
    return failure_cause(
        status,
        log,
        world=WORLD,
        vehicle_radius_m=RADIUS,
        seen_first_s={0: 0.0} if seen is None else seen,
        collision=(float(log["t"][-1]), "pole 0", 0),
        goal=WORLD.goal,
        goal_radius_m=1.0,
        map_distance=map_distance,
        **kw,
    )


def test_success_has_no_cause() -> None:
    assert cause(flight(0.9, 0.0), status="GOAL_REACHED")["failure_cause"] is None


def test_an_unseen_pole_is_obstacle_unseen() -> None:
    out = cause(flight(0.9, 0.0), seen={})
    assert out["failure_cause"] == "obstacle_unseen" and out["failure_obstacle"] == 0


def test_error_beyond_the_tube_is_a_tube_violation() -> None:
    # the reference keeps the buffer (0.15 + 0.536 = 0.686 m from the centre) but the
    # truth is 0.3 m off it, beyond the 0.236 m tube the buffer assumed
    assert cause(flight(0.9, -0.3))["failure_cause"] == "tube_violation"


def test_a_reference_inside_the_buffer_is_the_planners_fault() -> None:
    assert cause(flight(0.5, -0.1))["failure_cause"] == "reference_in_buffer"


def test_a_pole_missing_from_the_map_was_forgotten() -> None:
    def empty_map(q: np.ndarray) -> np.ndarray:
        return np.full(len(q), 5.0)

    def full_map(q: np.ndarray) -> np.ndarray:
        return np.zeros(len(q))

    assert cause(flight(0.9, 0.0), map_distance=empty_map)["failure_cause"] == "obstacle_forgotten"
    assert cause(flight(0.9, 0.0), map_distance=full_map)["failure_cause"] == "unexplained"


def test_timeouts_near_the_goal_stuck_or_wandering() -> None:
    near = flight(0.9, 0.0)
    near.data["truth_position"] = near.data["truth_position"] + np.array([11.0, 0.0, 0.0])
    assert cause(near, status="TIMEOUT")["failure_cause"] == "goal_overshoot"
    still = flight(0.9, 0.0)
    still.data["truth_position"] = np.tile([1.0, 5.0, 1.5], (len(still), 1))
    assert cause(still, status="TIMEOUT")["failure_cause"] == "stuck"
    assert cause(flight(0.9, 0.0), status="TIMEOUT")["failure_cause"] == "timeout"
    assert cause(flight(0.9, 0.0), status="OUT_OF_BOUNDS")["failure_cause"] == "out_of_bounds"


def test_reference_clearance_is_the_distance_to_the_pole_surface_beyond_the_buffer() -> None:
    """reference_clearance: the reference passing the pole at y = 1.0 keeps
    1.0 - 0.15 - buffer beyond the buffer, closest at the end (x = 10); at y = 0.5 it is
    inside the buffer by 0.5 - 0.15 - buffer < 0, whatever the truth did."""
    for ref_y in (1.0, -1.0, 0.5):
        log = flight(ref_y, err_y=0.0)
        got = reference_clearance(log, WORLD)
        last = np.hypot(10.0 - log["ref_position"][-1, 0], ref_y) - 0.15 - BUFFER
        assert got["reference_clearance_min_m"] == pytest.approx(last, abs=1e-4)
        assert got["reference_clearance_min_time_s"] == pytest.approx(float(log["t"][-1]))
    assert reference_clearance(flight(0.5, 0.0), WORLD)["reference_clearance_min_m"] < 0.0
    empty = World(
        poles=np.zeros((0, 4)),
        bounds_min=WORLD.bounds_min,
        bounds_max=WORLD.bounds_max,
        start=WORLD.start,
        goal=WORLD.goal,
    )
    assert reference_clearance(flight(0.5, 0.0), empty)["reference_clearance_min_m"] is None
