"""The ``tubefly world`` command: presets, JSON, figures, world files and refusals."""

import json

import pytest
from click.testing import CliRunner

from tubefly.commands.world import world
from tubefly.world.forest import save_world, world1

pytestmark = pytest.mark.integration


def invoke(*args: str):
    return CliRunner().invoke(world, list(args))


def test_world1_json_reports_150_poles_in_60_by_20_m_and_goal_80_m_away() -> None:
    res = invoke("world1", "--seed", "0", "--json")
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)  # stdout holds only the JSON object
    assert s["n_poles"] == 150
    (sec,) = s["sections"]
    assert (sec["x_max"] - sec["x_min"], sec["y_max"] - sec["y_min"]) == (60.0, 20.0)
    assert sec["n_poles"] == 150
    assert s["goal_distance_m"] == pytest.approx(80.0)
    assert s["start"] == [0.0, 0.0, 0.0]
    assert set(s["bounds"]) == {"x_min", "x_max", "y_min", "y_max", "z_min", "z_max"}


def test_world2_json_reports_150_0_75_and_goal_120_m_away() -> None:
    res = invoke("world2", "--json", "--seed", "3")
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert [sec["n_poles"] for sec in s["sections"]] == [150, 0, 75]
    assert s["n_poles"] == 225 and s["goal_distance_m"] == pytest.approx(120.0)


def test_table_output_and_figure(tmp_path) -> None:
    res = invoke("world2", "--out", str(tmp_path))
    assert res.exit_code == 0, res.output
    assert "dense" in res.stdout and "sparse" in res.stdout and "150" in res.stdout
    png = tmp_path / "world2_top.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_saved_world_file_describes_the_same_world(tmp_path) -> None:
    path = tmp_path / "w1.toml"
    res = invoke("world1", "--seed", "4", "--json", "--save", str(path))
    assert res.exit_code == 0, res.output
    a = json.loads(res.stdout)
    b = json.loads(invoke(str(path), "--json").stdout)
    a.pop("saved")
    assert a == b


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d["poles"][3].update(radius_m=-0.1), "world.poles[3].radius_m: must be > 0"),
        (
            lambda d: d.update(goal=[d["poles"][12]["x_m"], d["poles"][12]["y_m"], 1.0]),
            "world.goal: inside pole 12",
        ),
    ],
)
def test_bad_world_file_is_refused_with_one_line_and_exit_code_2(tmp_path, edit, field) -> None:
    path = tmp_path / "bad.json"
    save_world(world1(0), path)
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    res = invoke(str(path), "--json")
    assert res.exit_code == 2
    assert res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0]
    assert "Traceback" not in res.output


def test_unknown_scenario_is_refused() -> None:
    res = invoke("world9")
    assert res.exit_code == 2 and "unknown scenario" in res.stderr
