"""Forest flights: the planner issue's targets (world 1 and world 2)."""

import json
import subprocess
import sys

from tubefly.sim.loop import fly
from tubefly.sim.scenario import load_scenario


def test_cli_world1_casc_sine_seed0_reaches_the_goal() -> None:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "tubefly.cli",
            "fly",
            "world1",
            "--controller",
            "casc",
            "--wind",
            "sine",
            "--seed",
            "0",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["status"] == "GOAL_REACHED"
    assert s["collision_time_s"] is None and s["min_clearance_m"] > 0
    for key in ("plan_ms_median", "plan_ms_p99", "replans", "emergency_stops"):
        assert s[key] is not None


def test_casc_in_the_first_forests_never_collides_and_mostly_reaches_the_goal() -> None:
    """The first five forests, both winds: CASC with its tube hits nothing and leaves
    no box; it reaches the goal in at least 9 of the 10 (the safety sweep's rate is
    97 % or more, so one timeout among ten flights is what chance allows; world 1,
    seed 3, sine times out at a row of poles with stops at 14 m/s^3), and a flight
    that does not is a timeout."""
    summaries = [
        fly(load_scenario("world1", disturbance={"kind": wind}, seed=seed)).summary
        for seed in range(5)
        for wind in ("sine", "steps")
    ]
    assert all(s["buffer"] == "tube" for s in summaries)
    assert all(s["status"] in ("GOAL_REACHED", "TIMEOUT") for s in summaries)
    assert all(s["min_clearance_m"] > 0 for s in summaries)
    failed = [s for s in summaries if s["status"] != "GOAL_REACHED"]
    assert len(failed) <= 1, [(s["world_seed"], s["reason"]) for s in failed]
    assert all(s["failure_cause"] == "timeout" for s in failed)


def test_pid_flies_the_same_forest_with_the_fixed_buffer() -> None:
    s = fly(load_scenario("world1", controller={"kind": "pid"})).summary
    assert s["buffer"] == "fixed" and s["world_seed"] == 0
    assert s["status"] in ("GOAL_REACHED", "COLLISION", "TIMEOUT", "OUT_OF_BOUNDS")


def test_world2_count_law_is_tight_in_the_dense_section_and_loose_in_the_open() -> None:
    s = fly(load_scenario("world2")).summary
    dense, open_, sparse = (s[f"phi_mean_{n}_mps"] for n in ("dense", "open", "sparse"))
    assert dense < sparse < open_, (dense, open_, sparse)


def test_the_safety_sweeps_former_collision_holds_its_tube_with_softer_stops() -> None:
    """Thicket, seed 2, steps wind: with stops at 20 m/s^3 the turn of the reference
    acceleration after a low-speed backup saturated the mixer, CASC left its tube and
    hit a pole at 11.3 s (the safety sweep's only CASC collision, at ``dc1f453``); with
    the default stop jerk (14 m/s^3) the same flight stays inside its tube."""
    base = {"disturbance": {"kind": "steps"}, "seed": 2}
    soft = fly(load_scenario("thicket", **base)).summary
    assert soft["status"] != "COLLISION" and soft["min_clearance_m"] > 0.2
    assert soft["tube_ratio_max"] <= 1.0
    # the control: the stop jerk is what made the difference (should another change make
    # this flight hold too, the control no longer shows the cause: drop it then)
    hard = fly(load_scenario("thicket", **base, planner={"j_stop_mps3": 20.0})).summary
    assert hard["status"] == "COLLISION" and hard["failure_cause"] == "tube_violation"
    assert hard["tube_ratio_max"] > 1.0
