"""The controller issue's targets on `track`, with the paper's mismatch and crosswind.

CASC's peak horizontal error at most 0.4 x the default PID's (the paper reports 2.5x
smaller), inside its bound at every sample from the first commanded motion, thrust gain
within 10 % over the whole airborne flight, x drag within 15 % on average over the cruise
(measured 12-13 % over seeds 0-19: the paper's 10 % is not met over the whole cruise).
Same scenario and seed for every controller.
"""

import pytest

from tubefly.sim.loop import fly
from tubefly.sim.scenario import load_scenario


@pytest.fixture(scope="module", params=["sine", "steps"])
def flights(request) -> dict[str, dict]:
    return {
        kind: fly(
            load_scenario("track", controller={"kind": kind}, disturbance={"kind": request.param})
        ).summary
        for kind in ("casc", "pid")
    }


def test_casc_peak_error_is_at_most_0p4_of_pid(flights) -> None:
    casc, pid = flights["casc"], flights["pid"]
    assert casc["status"] == pid["status"] == "COMPLETED"
    assert casc["peak_xy_error_m"] <= 0.4 * pid["peak_xy_error_m"], (casc, pid)


def test_casc_stays_inside_its_bound(flights) -> None:
    assert flights["casc"]["tube_ratio_max"] <= 1.0
    assert flights["casc"]["frac_within_bound"] == 1.0
    assert flights["casc"]["frac_in_layer"] == 1.0


def test_casc_learns_thrust_gain_and_drag(flights) -> None:
    assert flights["casc"]["thrust_gain_max_rel_error"] <= 0.10
    assert flights["casc"]["drag_x_rel_error_mean"] <= 0.15
