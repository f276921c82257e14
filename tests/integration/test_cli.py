"""The tubefly command: fly, bench, and refusals of bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tubefly.sim.log import FlightLog

SHIPPED_VEHICLE = Path(__file__).parents[2] / "vehicles" / "paper_quad.toml"


def tubefly(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tubefly.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_fly_hover_json_prints_only_the_summary(tmp_path) -> None:
    res = tubefly("fly", "hover", "--json", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["status"] == "COMPLETED"
    assert summary["sim_time_s"] == pytest.approx(14.0)
    assert summary["wall_time_s"] > 0
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    log = FlightLog.load(tmp_path / "log.parquet")
    assert log.summary == summary and len(log) == 1401


def write_scenario(tmp_path: Path, text: str, vehicle_text: str | None = None) -> Path:
    if vehicle_text is not None:
        (tmp_path / "veh.toml").write_text(vehicle_text)
        text = f'vehicle = "{tmp_path / "veh.toml"}"\n' + text
    path = tmp_path / "sc.toml"
    path.write_text(text)
    return path


BAD_INPUTS = {
    "unknown key": ("[mission]\nkind = 'hover'\naltitude = 2\n", None, "scenario.mission.altitude"),
    "non-divisor rate": ("[rates]\npose_hz = 30\n", None, "scenario.rates"),
    "negative mass": (
        "",
        SHIPPED_VEHICLE.read_text().replace("mass_kg = 0.9", "mass_kg = -0.9"),
        "vehicle.body.mass_kg",
    ),
    "cannot hover": (
        "",
        SHIPPED_VEHICLE.read_text().replace(
            "rotor_speed_max_radps = 2000.0", "rotor_speed_max_radps = 900.0"
        ),
        "cannot hover",
    ),
    "unknown wind": ("[disturbance]\nkind = 'hurricane'\n", None, "scenario.disturbance.kind"),
}


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_input_is_refused_with_one_line_and_exit_2(tmp_path, case: str) -> None:
    text, vehicle_text, expected = BAD_INPUTS[case]
    res = tubefly("fly", str(write_scenario(tmp_path, text, vehicle_text)), "--json")
    assert res.returncode == 2
    assert res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], res.stderr
    assert "Traceback" not in res.stderr


def test_unknown_controller_on_the_command_line_is_refused() -> None:
    res = tubefly("fly", "hover", "--controller", "lqr")
    assert res.returncode == 2 and "scenario.controller.kind" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_bench_json_reports_the_plant_step() -> None:
    res = tubefly("bench", "--json", "--repeats", "20", "--no-cold")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["plant_step_us"] > 0 and out["controller_step_casc_us"] > 0
    assert out["flight_world1_rtf"] > 0 and out["import_s"] > 0 and "cold_start_s" not in out
