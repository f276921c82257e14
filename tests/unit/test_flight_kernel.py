"""The compiled flight loop against the Python one: the same flights, to the bit.

Each flight is flown twice, ``compiled=False`` (the Python tick loop throughout) and by
default (the compiled loop once the observer has initialised); every logged channel and
every summary key must be equal (the planner's wall-clock latency aside).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tubefly.sensing.obstacles import count_obstacles
from tubefly.sim.loop import Flight, FlightAbortedError, FlightResult
from tubefly.sim.mission import make_reference_source, mission_parameters, mission_table
from tubefly.sim.scenario import load_scenario

SHORT_TRACK = {"kind": "track", "wait_s": 0.5, "climb_s": 1.5, "settle_s": 0.2, "eight_s": 2.5}
TIMED = ("wall_time_s", "realtime_factor", "plan_ms_median", "plan_ms_p99")


def _fly(name: str, compiled: bool, **overrides) -> tuple[Flight, FlightResult]:
    flight = Flight(load_scenario(name, **overrides), compiled=compiled)
    return flight, flight.run()


def assert_same(a: FlightResult, b: FlightResult) -> None:
    """Every channel bit for bit (NaN equal to NaN), every summary key equal."""
    assert a.log.data.keys() == b.log.data.keys()
    for name, x in a.log.data.items():
        if name == "plan_latency_ms":  # wall clock
            continue
        assert np.array_equal(x, b.log.data[name], equal_nan=True), name
    sa = {k: v for k, v in a.summary.items() if k not in TIMED}
    sb = {k: v for k, v in b.summary.items() if k not in TIMED}
    assert sa == sb


@pytest.mark.parametrize(
    ("controller", "disturbance"),
    [("casc", "sine"), ("pid-matched", "steps"), ("pid", "none")],
)
def test_track_flights_match(controller: str, disturbance: str) -> None:
    over = {
        "mission": SHORT_TRACK,
        "controller": {"kind": controller},
        "disturbance": {"kind": disturbance},
    }
    py, a = _fly("track", False, **over)
    fast, b = _fly("track", True, **over)
    assert py.compiled_reason == "compiled=False"
    assert fast.compiled_reason is None
    assert_same(a, b)


def test_world_flight_matches() -> None:
    over = {"timeout_s": 4.0, "disturbance": {"kind": "sine"}}
    _, a = _fly("world1", False, **over)
    fast, b = _fly("world1", True, **over)
    assert fast.compiled_reason is None
    assert b.summary["replans"] > 0
    assert_same(a, b)


def test_monitor_reaction_hands_the_flight_back() -> None:
    """A crosswind beyond the budget trips the monitor: the Python loop takes over, same bits."""
    over = {
        "mission": {**SHORT_TRACK, "tracking_limit_m": None},
        "disturbance": {"kind": "constant", "vector_mps2": [0.0, 9.0, 0.0], "start_s": 2.5},
    }
    _, a = _fly("track", False, **over)
    _, b = _fly("track", True, **over)
    assert a.summary["alarms"] >= 1
    assert_same(a, b)


def test_paused_flight_matches() -> None:
    """The stepping API (pauses at control ticks) flies the same flight."""
    sc = load_scenario("track", mission=SHORT_TRACK)
    ref = Flight(sc, compiled=False).run()
    flight = Flight(sc)
    flight.start()
    k = 0
    while flight.advance(k := k + 250):
        assert flight.tick == k
    assert_same(ref, flight.finish())


def test_should_stop_is_asked() -> None:
    asked: list[int] = []

    def stop() -> bool:
        asked.append(1)
        return len(asked) >= 2

    flight = Flight(load_scenario("track", mission=SHORT_TRACK))
    with pytest.raises(FlightAbortedError):
        flight.run(stop)
    assert len(asked) == 2


@pytest.mark.parametrize(
    ("overrides", "reason"),
    [
        ({"controller": {"kind": "se3"}}, "controller"),
        ({"perfect_state": True}, "estimator"),
        ({"faults": {"pose_dropouts_s": [[1.0, 1.5]]}}, "faults"),
        ({"faults": {"rotor_losses": [{"rotor": 0, "fraction": 0.2, "t_s": 1.0}]}}, "faults"),
    ],
)
def test_uncovered_flights_fly_in_python(overrides: dict, reason: str) -> None:
    flight = Flight(load_scenario("hover", **overrides))
    assert flight.compiled_reason is not None
    assert flight.compiled_reason.startswith(reason)


@pytest.mark.parametrize("name", ["hover", "track"])
def test_mission_table_is_the_reference(name: str) -> None:
    """The compiled hover and figure-eight references: Python's, to the bit, at every tick."""
    sc = load_scenario(name)
    source = make_reference_source(sc.mission, np.array([0.3, -0.2, 0.0]))
    mission = mission_parameters(source)
    assert mission is not None
    times = np.arange(0, round(sc.duration_s * 1000) + 1, 2) * 1e-3
    table = np.empty((times.size, 17))
    mission_table(*mission, times, table)
    for t, row in zip(times, table, strict=True):
        r = source.reference(float(t))
        want = np.concatenate(
            [r.position, r.velocity, r.acceleration, r.jerk, r.snap, [r.yaw, r.yaw_rate]]
        )
        assert np.array_equal(row, want), t


def test_one_kernel_for_every_covered_flight() -> None:
    """Worlds, missions and every shipped wind share one compiled loop (no recompiles), and
    the controller and plant steps compile at most once: counted in a fresh process, where
    nothing else has called them (a covered flight calls them only inside the loop)."""
    code = """
from tubefly.control.kernel import stack_step
from tubefly.dynamics.plant import rk4_step
from tubefly.sim import kernel
from tubefly.sim.loop import Flight
from tubefly.sim.scenario import load_scenario
for kind in ("none", "constant", "sine", "steps", "gusts"):
    Flight(load_scenario("hover", mission={"hold_s": 0.5}, disturbance={"kind": kind})).run()
Flight(load_scenario("world1", timeout_s=1.5)).run()
print(len(kernel.fly_ticks.signatures), len(stack_step.signatures), len(rk4_step.signatures))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loops, controller_steps, plant_steps = (int(n) for n in out.stdout.split())
    assert loops == 1
    assert controller_steps <= 1
    assert plant_steps <= 1


@pytest.mark.parametrize("law", ["count", "fixed"])
def test_the_planner_hears_whether_the_layer_can_still_thin(law: str) -> None:
    """Each cycle tells the planner whether the Phi law is above its thinnest layer (the
    guide then blocks nothing where a backup took over): under the count law true in
    the open and false once squeezed to phi_min; under a fixed Phi never."""
    flight = Flight(load_scenario("world2", timeout_s=4.0, phi_law={"kind": law}))
    perception, planner = flight.perception, flight.planner
    assert perception is not None
    heard: list[tuple[bool, float]] = []
    on_cloud = planner.on_cloud

    def spy(*args, **kwargs):
        heard.append((kwargs["layer_can_thin"], perception.phi_applied))
        return on_cloud(*args, **kwargs)

    planner.on_cloud = spy
    flight.run()
    thinnest = perception.phi_law.thinnest
    assert len(heard) > 100
    assert all(can == (phi > thinnest + 1e-9) for can, phi in heard)
    assert any(can for can, _ in heard) == (law == "count")


@pytest.mark.parametrize(("source", "law"), [("map", "count"), ("view", "count"), ("map", "fixed")])
def test_the_map_count_remembers_the_poles_beside_and_behind(source: str, law: str) -> None:
    """The count law's N (obstacle_count.source): from the view alone it is the clusters
    of the new cloud; from the map it adds the kept points within 6 m, so in world 2's
    dense section it is at least the view's count on almost every frame and above it on
    many (the poles the 60 degree view has turned from are still there). A law that
    does not read N is given (and logs) the view's."""
    scenario = load_scenario(
        "world2", timeout_s=8.0, phi_law={"kind": law}, obstacle_count={"source": source}
    )
    flight = Flight(scenario)
    perception, planner = flight.perception, flight.planner
    assert perception is not None
    heard: list[tuple[int, int]] = []
    on_cloud = planner.on_cloud

    def spy(t, points, *args, **kwargs):
        if t >= 3.5:  # after the take-off, among the poles
            view = count_obstacles(points, scenario.obstacle_count)
            heard.append((perception.n_obstacles, view))
        return on_cloud(t, points, *args, **kwargs)

    planner.on_cloud = spy
    flight.run()
    n = np.array(heard)
    assert len(n) > 200
    if source == "view" or law != "count":
        np.testing.assert_array_equal(n[:, 0], n[:, 1])
    else:
        assert np.mean(n[:, 0] >= n[:, 1]) >= 0.99
        assert np.mean(n[:, 0] > n[:, 1]) >= 0.3
        assert np.median(n[:, 0]) > np.median(n[:, 1])
