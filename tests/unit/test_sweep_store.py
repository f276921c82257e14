"""Issue 14: sweeps that cannot lie (defects 1, 2, 5, 7, 9, 10), with faked flights.

The flights are faked (``tubefly.sim.loop.fly`` replaced) and run on a thread pool, so
these are fast; tests/integration/test_sweep.py flies real ones on process pools and
Dask.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pyarrow.dataset as pads
import pytest
from click.testing import CliRunner

from tubefly.errors import ConfigError
from tubefly.experiments import sweeps as sw
from tubefly.experiments.sweeps import runner as runner_module
from tubefly.experiments.sweeps.commands import sweep, sweep_report
from tubefly.experiments.sweeps.report import platform_note
from tubefly.experiments.sweeps.store import lock_out
from tubefly.numerics import numerical_platform
from tubefly.sim import loop
from tubefly.sim.loop import ExitStatus

SHIPPED = Path(__file__).parents[2] / "vehicles" / "paper_quad.toml"

SPEC = """
name = "store"
base = "hover"
[overrides]
vehicle = "myquad.toml"
[overrides.mission]
hold_s = 1.0
[axes]
controller = ["casc", "pid"]
seeds = [0, 1]
"""


class FakeResult:
    def __init__(self, summary: dict[str, Any]) -> None:
        self.status = ExitStatus(summary["status"])
        self.summary = summary


def fake_fly(scenario, **_: Any) -> FakeResult:
    summary: dict[str, Any] = {"status": "COMPLETED", "seed": scenario.seed, "sim_time_s": 1.0}
    summary["mass_kg_seen"] = _["truth"].body.mass_kg if _.get("truth") else None
    if scenario.controller.kind.value == "pid" and scenario.seed == 1:
        summary |= {"status": "TRACKING_LOST", "failure_cause": "tracking_lost"}
    return FakeResult(summary)


@pytest.fixture
def spec_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "spec"
    folder.mkdir()
    (folder / "myquad.toml").write_text(SHIPPED.read_text())
    (folder / "s.toml").write_text(SPEC)
    monkeypatch.setattr(loop, "fly", fake_fly)
    monkeypatch.chdir(tmp_path)  # not the spec's folder: its relative paths still resolve
    return folder


def run(folder: Path, out: Path, **kw: Any) -> sw.SweepOutcome:
    with ThreadPoolExecutor(max_workers=2) as pool:
        return sw.run_sweep(
            sw.load_spec(folder / "s.toml"), out, executor=pool, progress=False, **kw
        )


def rows(out: Path) -> dict[str, dict]:
    table = sw.read_flights(out)
    keys = table["key"].to_pylist()
    assert len(keys) == len(set(keys)), "a flight appears twice"
    return {r["key"]: r for r in table.to_pylist()}


# ------------------------------------------------------------------ defect 1


def test_a_corrupt_row_is_moved_aside_and_flown_again(spec_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run(spec_dir, out).flown == 4
    parts = sorted((out / "flights").glob("part-*.parquet"))
    data = parts[0].read_bytes()
    parts[0].write_bytes(data[: len(data) // 2])  # truncated
    parts[1].write_bytes(b"")  # zero bytes
    # the report reads around them, says so, and does not crash
    res = CliRunner().invoke(sweep_report, [str(out), "--no-plots"])
    assert res.exit_code == 0, res.output
    assert "2 corrupt part files" in res.output
    with pytest.raises(Exception) as err:  # what the issue saw: pyarrow cannot read it
        pads.dataset(out / "flights", format="parquet").to_table()
    assert "Parquet" in str(err.value) or "parquet" in str(err.value)
    again = run(spec_dir, out)
    assert (again.corrupt, again.skipped, again.flown) == (2, 2, 2)
    assert sorted(p.name.split(".parquet")[0] for p in (out / "corrupt").iterdir()) == sorted(
        p.name.split(".parquet")[0] for p in parts[:2]
    )
    assert set(rows(out)) == {
        t["key"] for t in json.loads((out / "sweep.json").read_text())["tasks"]
    }
    res = CliRunner().invoke(sweep_report, [str(out), "--no-plots"])
    assert res.exit_code == 0 and "corrupt part files" not in res.output


# ------------------------------------------------------------------ defect 2


def test_an_edited_vehicle_file_is_flown_again(spec_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run(spec_dir, out).flown == 4
    assert run(spec_dir, out).flown == 0  # unchanged: nothing to fly
    vehicle = spec_dir / "myquad.toml"
    vehicle.write_text(vehicle.read_text().replace("mass_kg = 0.9", "mass_kg = 1.5"))
    again = run(spec_dir, out)
    assert (again.skipped, again.flown) == (0, 4)
    masses = {
        json.loads(r["extra_json"])["mass_kg_seen"] for r in rows(out).values() if r["extra_json"]
    }
    assert 1.5 in masses


# ------------------------------------------------------------------ defect 7


def test_tasks_carry_their_files_so_workers_need_none(spec_dir: Path, tmp_path: Path) -> None:
    tasks = sw.build_tasks(sw.load_spec(spec_dir / "s.toml"))
    assert all(t.inputs is not None for t in tasks)
    assert tasks[0].inputs.vehicle_text == (spec_dir / "myquad.toml").read_text()
    (spec_dir / "myquad.toml").unlink()  # a worker elsewhere has no such file
    row = sw.run_task(tasks[0])
    assert row["error"] is None and row["status"] == "COMPLETED"


def test_a_worker_with_other_sources_refuses_the_task(
    spec_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    task = sw.build_tasks(sw.load_spec(spec_dir / "s.toml"))[0]
    monkeypatch.setattr(runner_module, "flight_key", lambda inputs: "f" * 64)
    row = sw.run_task(task)
    assert "different configuration" in row["error"]


def test_the_sweep_exits_3_with_the_count_when_flights_errored(
    spec_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken_fly(scenario, **_: Any) -> FakeResult:
        if scenario.seed == 1:
            raise RuntimeError("the rotor fell off")
        return fake_fly(scenario, **_)

    monkeypatch.setattr(loop, "fly", broken_fly)
    real = runner_module.run_sweep

    def on_threads(*args: Any, **kw: Any) -> Any:
        with ThreadPoolExecutor(max_workers=2) as pool:
            return real(*args, **{**kw, "workers": None, "executor": pool})

    monkeypatch.setattr(runner_module, "run_sweep", on_threads)
    out = tmp_path / "out"
    res = CliRunner().invoke(sweep, [str(spec_dir / "s.toml"), "--out", str(out), "--quiet"])
    assert res.exit_code == 3, res.output
    assert "error: 2 of 4 flights are recorded with an error" in res.stderr
    res = CliRunner().invoke(sweep, [str(spec_dir / "s.toml"), "--out", str(out), "--quiet"])
    assert res.exit_code == 3 and "0 flown" in res.stdout  # still errored: still non-zero
    monkeypatch.setattr(loop, "fly", fake_fly)
    args = [str(spec_dir / "s.toml"), "--out", str(out), "--quiet", "--retry-failed"]
    res = CliRunner().invoke(sweep, args)
    assert res.exit_code == 0, res.output


# ------------------------------------------------------------------ defect 9


def test_a_second_sweep_into_the_same_out_is_refused(spec_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    with lock_out(out):
        with pytest.raises(sw.SweepError, match="in use by another sweep"):
            run(spec_dir, out)
        res = CliRunner().invoke(sweep, [str(spec_dir / "s.toml"), "--out", str(out)])
        assert res.exit_code == 1 and len(res.stderr.strip().splitlines()) == 1
    assert run(spec_dir, out).flown == 4  # the lock went with its holder


# ------------------------------------------------------------------ defects 5 and 10


@pytest.mark.parametrize("text", ["[1, 2]", '{"name": 3}', "not json", '{"tasks": [1]}'])
def test_a_report_on_a_bad_manifest_is_refused_in_one_line(tmp_path: Path, text: str) -> None:
    (tmp_path / "flights").mkdir()
    (tmp_path / "sweep.json").write_text(text)
    res = CliRunner().invoke(sweep_report, [str(tmp_path)])
    assert res.exit_code == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "sweep.json" in res.stderr and "Traceback" not in res.output


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--out", "/dev/null"], "--out: /dev/null exists and is not a folder"),
        (["--out", "/etc/hostname/below"], "which is not a folder"),
        (["--out", "o", "--scheduler", "not-a-url"], "--scheduler: 'not-a-url' is not"),
        (["--out", "o", "--workers", "0"], "--workers: must be >= 1"),
    ],
)
def test_bad_sweep_options_exit_2_before_anything(
    spec_dir: Path, tmp_path: Path, args: list[str], named: str
) -> None:
    res = CliRunner().invoke(sweep, [str(spec_dir / "s.toml"), *args])
    assert res.exit_code == 2 and named in res.stderr, res.output
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_a_huge_axis_is_checked_in_linear_time() -> None:
    t0 = time.perf_counter()
    spec = sw.parse_spec({"base": "hover", "axes": {"seeds": list(range(100_000))}})
    assert spec.n_flights == 100_000 and time.perf_counter() - t0 < 2.0
    with pytest.raises(ConfigError, match="duplicate value 5"):
        sw.parse_spec({"base": "hover", "axes": {"seeds": [*range(100_000), 5]}})
    with pytest.raises(ConfigError, match="more than 1000000"):
        sw.parse_spec(
            {
                "base": "hover",
                "axes": {"seeds": {"count": 1000}, "wind_amplitude_mps2": list(range(1001))},
            }
        )


# ------------------------------------------------------------------ columns and tables


def test_failure_causes_are_stored_and_tabled_with_wilson_intervals(
    spec_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    run(spec_dir, out)
    table = rows(out)
    causes = sorted(str(r["failure_cause"]) for r in table.values())
    assert causes == ["None", "None", "None", "tracking_lost"]
    res = CliRunner().invoke(sweep_report, [str(out), "--no-plots"])
    assert res.exit_code == 0, res.output
    assert "| pid | tracking_lost | 1/2 = 50.0 % [9.5, 90.5] |" in res.output
    assert "| pid | 2 | 1/2 = 50.0 % [9.5, 90.5] | COMPLETED 1, TRACKING_LOST 1 |" in res.output


def test_a_pole_index_is_stored_as_text_beside_ground() -> None:
    row = sw.summary_columns({"failure_obstacle": 12, "failure_cause": "tube_violation"}, {})
    assert row["failure_obstacle"] == "12" and row["failure_cause"] == "tube_violation"
    assert sw.summary_columns({"failure_obstacle": "ground"}, {})["failure_obstacle"] == "ground"


def test_the_fault_axis_names_its_faults(tmp_path: Path) -> None:
    spec = sw.parse_spec(
        {
            "base": "hover",
            "axes": {"fault": ["none", "gust", "mine"]},
            "fault_presets": {"mine": {"pose_dropouts_s": [[5.0, 6.0]]}},
        }
    )
    tasks = sw.build_tasks(spec)
    faults = [t.inputs.scenario.faults for t in tasks]
    assert [t.labels["fault"] for t in tasks] == ["none", "gust", "mine"]
    assert faults[0].start_times() == []
    assert faults[1].gusts[0].vector_mps2 == (0.0, 6.0, 0.0)
    assert faults[2].pose_dropouts_s == ((5.0, 6.0),)
    with pytest.raises(ConfigError, match=r"sweep\.axes\.fault\[0\]: unknown fault 'meteor'"):
        sw.parse_spec({"base": "hover", "axes": {"fault": ["meteor"]}})


def test_every_row_names_its_numerical_platform_and_a_mixed_sweep_is_flagged(
    spec_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    run(spec_dir, out)
    platforms = {r["numerics"] for r in rows(out).values()}
    assert platforms == {numerical_platform()}
    report = CliRunner().invoke(sweep_report, [str(out), "--no-plots"])
    assert report.exit_code == 0, report.output
    assert f"numerical platform: {numerical_platform()}." in report.output
    assert "numerical platforms" not in report.output  # one platform: no warning

    # a row flown elsewhere (here: rewritten so) makes the report say so, with counts
    row = sw.read_flights(out).to_pylist()[0]
    row["numerics"] = "aarch64; numpy 2.4.6 (SIMD ASIMDHP); BLAS openblas 0.3.31 NEOVERSEN1"
    sw.write_part(out / "flights", row)
    report = CliRunner().invoke(sweep_report, [str(out), "--no-plots"])
    assert report.exit_code == 0, report.output
    assert "flown on 2 numerical platforms." in report.output
    assert "(another BLAS kernel or SIMD routine)" in report.output
    assert f"`{numerical_platform()}`: 3" in report.output and "NEOVERSEN1`: 1" in report.output


def test_rows_of_the_older_schema_count_as_unrecorded_platforms() -> None:
    assert platform_note([{"numerics": None}, {}]) == ("numerical platform: not recorded.", None)
    phrase, warning = platform_note([{"numerics": "a"}, {"numerics": None}])
    assert phrase == "flown on 2 numerical platforms."
    assert "`a`: 1; `not recorded`: 1 flights" in warning
