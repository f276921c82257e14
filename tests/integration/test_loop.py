"""The multi-rate loop: hover closed loop, determinism, numerical failure."""

import numpy as np
import pytest

from tubefly.errors import ConfigError
from tubefly.sim.loop import ExitStatus, Flight, fly
from tubefly.sim.scenario import Bounds, load_scenario


@pytest.fixture(scope="module")
def hover_result():
    return fly(load_scenario("hover"))


# CASC learns the 20 % thrust-gain error during the climb; PID with the lab's gains
# closes the altitude gap only through its small integral, slowly.
# Checked over the last second of the hold.
@pytest.mark.parametrize("kind,tolerance_m", [("casc", 0.01), ("pid", 0.10)])
def test_hover_takes_off_and_holds_two_metres(kind: str, tolerance_m: float) -> None:
    r = fly(load_scenario("hover", controller={"kind": kind}))
    assert r.status is ExitStatus.COMPLETED
    t, pos = r.log["t"], r.log["truth_position"]
    assert pos[t < 0.9, 2].max() == 0.0  # landed while waiting
    hold = t > 13.0
    assert np.abs(pos[hold, 2] - 2.0).max() < tolerance_m
    assert np.abs(pos[hold, :2]).max() < 0.02  # sensor noise only, no wind
    assert r.summary["sim_time_s"] == pytest.approx(14.0)


def test_log_has_every_channel_at_the_log_rate(hover_result) -> None:
    log = hover_result.log
    np.testing.assert_allclose(np.diff(log["t"]), 0.01, atol=1e-12)
    for name in (
        "truth_quat",
        "est_position",
        "ref_position",
        "throttle",
        "disturbance",
        "moment_cmd",
        "rotor_speed",
    ):
        assert np.isfinite(log[name]).all(), name


def test_same_scenario_and_seed_give_identical_logs() -> None:
    sc = load_scenario("hover", disturbance={"kind": "gusts"}, seed=3)
    a, b = fly(sc), fly(sc)
    for name in a.log.data:
        np.testing.assert_array_equal(a.log.data[name], b.log.data[name])
    c = fly(load_scenario("hover", disturbance={"kind": "gusts"}, seed=4))
    assert not np.array_equal(a.log["disturbance"], c.log["disturbance"])


def test_nan_ends_the_flight_with_numerical_failure_and_keeps_the_log() -> None:
    flight = Flight(load_scenario("hover"))
    loop = flight.controller.position_loop
    original = loop.step

    def failing_step(t_s, est, ref, dt_s):
        a, a_dot, a_ddot, k = original(t_s, est, ref, dt_s)
        return (a * np.nan if t_s >= 2.0 else a), a_dot, a_ddot, k

    loop.step = failing_step
    r = flight.run()
    assert r.status is ExitStatus.NUMERICAL_FAILURE
    t = r.log["t"]
    assert 2.0 <= t[-1] < 2.02  # the log runs up to the failure
    assert np.isfinite(r.log["truth_position"][t < 2.0]).all()
    assert r.summary["sim_time_s"] == pytest.approx(t[-1], abs=1e-3)


def test_leaving_the_world_box_ends_the_flight() -> None:
    # a reference outside the bounds is refused at load time (issue 14) ...
    with pytest.raises(ConfigError, match=r"scenario\.bounds: the hover reference"):
        load_scenario("hover", bounds={"z_max_m": 1.0})
    # ... but a scenario built in code still ends OUT_OF_BOUNDS in the loop
    sc = load_scenario("hover").model_copy(update={"bounds": Bounds(z_max_m=1.0)})
    r = fly(sc)
    assert r.status is ExitStatus.OUT_OF_BOUNDS
    assert r.log["truth_position"][:, 2].max() <= 1.05
