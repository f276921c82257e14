"""The budget's worst corners, flown: the layer holds after the reaching time, the tube holds.

CASC's K comes from declared bounds (``CascGains``: thrust gain 0.5-1.25 of nominal,
unknown drag 0-0.12 1/m, |d| <= 3 m/s^2 horizontally). Here the true vehicle sits at
those bounds (its thrust gain at a corner within the spread its convex throttle map
gives it, its drag at the upper bound on every axis) and the crosswind at D, and the
`track` figure-eight is flown with the shipped gains and the observer in the loop.
"""

import re

import pytest

from tubefly.params import SHIPPED_DIR
from tubefly.sim.loop import fly
from tubefly.sim.scenario import load_scenario

D = 3.0  # CascGains().D_mps2 horizontally
DRAG_MAX = 0.12  # CascGains().drag_bounds_per_m[1]
STEPS_AT_D = [0.0, D / 2, D, D / 2, 0.0, -D / 2, -D, -D / 2]

CORNERS = {
    # the secant thrust gain over the flight's throttles spreads ~ +-8 % about its hover
    # value, so the hover ratio sits that far inside the declared [0.5, 1.25]
    "weak-thrust-max-drag": ({"thrust_gain_ratio": 0.56}, DRAG_MAX, (0.0, 1.0, 0.0)),
    "strong-thrust-no-drag": ({"thrust_gain_ratio": 1.14}, 0.0, (1.0, 0.0, 0.0)),
}


@pytest.fixture(scope="module", params=sorted(CORNERS))
def corner(request, tmp_path_factory) -> dict:
    mismatch, drag, axis = CORNERS[request.param]
    text = (SHIPPED_DIR / "vehicles" / "paper_quad.toml").read_text()
    text, n = re.subn(
        r"drag_coefficient_per_m = \[[^\]]*\]",
        f"drag_coefficient_per_m = [{drag}, {drag}, {drag}]",
        text,
    )
    assert n == 1
    path = tmp_path_factory.mktemp("corner") / "corner_quad.toml"
    path.write_text(text)
    sc = load_scenario(
        "track",
        vehicle=str(path),
        mismatch=mismatch,
        mission={"eight_s": 20.0},
        disturbance={"kind": "steps", "axis": list(axis), "levels_mps2": STEPS_AT_D},
    )
    return fly(sc).summary


def test_the_layer_is_invariant_after_the_reaching_time(corner: dict) -> None:
    assert corner["status"] == "COMPLETED", corner["reason"]
    assert corner["reaching_time_s"] is not None
    assert corner["frac_in_layer"] == 1.0, corner  # |s| <= Phi on every axis, every sample


def test_the_tube_holds_on_the_estimate_and_on_the_truth(corner: dict) -> None:
    assert corner["tube_ratio_max_estimate"] <= 1.0, corner
    assert corner["tube_ratio_max"] <= 1.0, corner


def test_harsh_mismatch_keeps_the_tube_on_track() -> None:
    """Every nominal parameter off (``MISMATCH_PRESETS["harsh"]``), sine crosswind."""
    s = fly(load_scenario("track", mismatch="harsh", disturbance={"kind": "sine"})).summary
    assert s["status"] == "COMPLETED", s["reason"]
    assert s["frac_in_layer"] == 1.0
    assert s["tube_ratio_max_estimate"] <= 1.0 and s["tube_ratio_max"] <= 1.0, s
