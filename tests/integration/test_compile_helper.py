"""The compile helper: a world flight's perception and planning half, in its own process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from tubefly.bench.warm import CompileHelper, _planning_cached, perceive_along_plan
from tubefly.planning.config import PlannerStatus
from tubefly.sim.scenario import load_scenario

_SPLIT = """
from tubefly.bench.warm import perceive_along_plan
from tubefly.planning.rtip import _search_grid
from tubefly.sim.kernel import fly_ticks
from tubefly.sim.scenario import load_scenario
perceive_along_plan(load_scenario("world1"), duration_s=4.0)
print(len(fly_ticks.signatures), len(_search_grid.signatures))
"""


def test_perceiving_along_the_plan_reaches_the_cruise_and_replans() -> None:
    scenario = load_scenario("world1")
    flight = perceive_along_plan(scenario, duration_s=6.0)
    assert flight is not None and flight.perception is not None
    assert flight.perception._frames == round(6.0 * scenario.rates.camera_hz) + 1  # both ends
    planner = flight.planner
    assert planner.status is PlannerStatus.CRUISE  # past the take-off
    assert planner.counters.replans > 10  # the candidate search ran, again and again
    assert perceive_along_plan(load_scenario("hover")) is None  # no world, nothing seen


def test_the_helper_compiles_the_planning_half_and_not_the_flight_loop() -> None:
    out = subprocess.run(
        [sys.executable, "-c", _SPLIT], check=True, capture_output=True, text=True
    ).stdout.split()
    loop_signatures, search_signatures = int(out[-2]), int(out[-1])
    assert loop_signatures == 0  # the flight loop is the flight's own half
    assert search_signatures >= 1  # the candidate search ran (the cruise was reached)


def test_an_empty_cache_is_cold_and_the_warmed_one_is_not(tmp_path: Path) -> None:
    probe = "from tubefly.bench.warm import _planning_cached; print(_planning_cached())"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    cold = subprocess.run(
        [sys.executable, "-c", probe], check=True, capture_output=True, text=True, env=env
    ).stdout.strip()
    assert cold == "False"
    perceive_along_plan(load_scenario("world1"), duration_s=4.0)  # compiled, or cached
    assert _planning_cached()
    assert CompileHelper.start_if_cold(load_scenario("world1")) is None


def test_the_helper_process_runs_to_its_end_and_cleans_up() -> None:
    helper = CompileHelper(load_scenario("world1"))
    scenario_file = helper._scenario_file
    assert scenario_file.exists()
    helper.wait()
    assert helper.returncode == 0
    assert not scenario_file.exists()
    helper.wait()  # a second wait is a no-op
    assert helper.returncode == 0
