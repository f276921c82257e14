"""Sweep specs, tasks, rows and statistics (no flights)."""

from __future__ import annotations

import math
from pathlib import Path

import pyarrow.dataset as pads
import pytest
import scipy.stats

from tubefly.dynamics.disturbance import DisturbanceConfig
from tubefly.errors import ConfigError
from tubefly.experiments import sweeps as sw
from tubefly.experiments.sweeps import (
    cell_stats,
    is_success,
    markdown_table,
    wilson_interval,
    write_report,
)
from tubefly.experiments.sweeps.store import _base_row
from tubefly.sim.scenario import load_scenario

SWEEPS = Path(__file__).parents[2] / "sweeps"
Z95 = 1.959963984540054


def spec(axes: dict, base: str = "world1", **top) -> sw.SweepSpec:
    return sw.parse_spec({"base": base, "axes": axes, **top})


def scenario_of(task: sw.FlightTask):
    return load_scenario(task.base, **task.overrides)


# ---------------------------------------------------------------- spec parsing


def test_product_of_lists_linspace_and_seed_table() -> None:
    s = spec(
        {
            "controller": ["casc", "pid"],
            "speed_mps": {"start": 3.0, "stop": 8.0, "num": 6},
            "seeds": {"start": 10, "count": 3},
        }
    )
    assert s.axes["speed_mps"] == (3.0, 4.0, 5.0, 6.0, 7.0, 8.0)
    assert s.axes["seeds"] == (10, 11, 12)
    assert s.n_flights == 2 * 6 * 3
    tasks = sw.build_tasks(s)
    assert len(tasks) == 36 and len({t.key for t in tasks}) == 36
    # Seeds outermost: the first cells of the product all fly seed 10.
    assert [t.labels["seed"] for t in tasks[:12]] == [10] * 12


@pytest.mark.parametrize(
    ("axes", "named"),
    [
        ({"wind_speed": [1.0]}, "sweep.axes.wind_speed: unknown axis"),
        ({"controller": []}, "sweep.axes.controller: empty range"),
        ({"speed_mps": {"start": 3, "stop": 8, "num": 0}}, "sweep.axes.speed_mps: empty range"),
        ({"seeds": {"start": 0, "count": 0}}, "sweep.axes.seeds: empty range"),
        ({"seeds": []}, "sweep.axes.seeds: empty range"),
        ({"speed_mps": {"start": 3, "stop": 8}}, "sweep.axes.speed_mps: a range needs num"),
        ({"speed_mps": {"start": 3, "stop": 8, "num": 2, "step": 1}}, "sweep.axes.speed_mps.step"),
        (
            {"controller": {"start": 0, "stop": 1, "num": 2}},
            "sweep.axes.controller: must be a list",
        ),
        ({"controller": ["casc", "casc"]}, "sweep.axes.controller[1]: duplicate"),
        ({"speed_mps": [5.0, "fast"]}, "sweep.axes.speed_mps[1]: must be a finite number"),
        ({"speed_mps": [math.inf]}, "sweep.axes.speed_mps[0]: must be a finite number"),
        ({"n_poles": [10.5]}, "sweep.axes.n_poles[0]: must be an integer"),
        ({"n_poles": {"start": 0, "stop": 100, "num": 4}}, "sweep.axes.n_poles[1]"),
        ({"seeds": [-1]}, "sweep.axes.seeds[0]: must be an integer >= 0"),
        ({"n_poles": [10], "density_per_100m2": [1.0]}, "density_per_100m2: cannot be combined"),
    ],
)
def test_bad_axes_are_refused_in_one_line_naming_them(axes: dict, named: str) -> None:
    with pytest.raises(ConfigError) as err:
        spec(axes)
    assert named in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("data", "named"),
    [
        ({"base": "world1", "axis": {}}, "sweep.axis: unknown key"),
        ({"axes": {}}, "sweep.base"),
        ({"base": "world1", "axes": []}, "sweep.axes: must be a table"),
        ({"base": "world1", "overrides": 3}, "sweep.overrides"),
    ],
)
def test_bad_spec_tables_are_refused(data: dict, named: str) -> None:
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        sw.parse_spec(data)


def test_spec_file_errors_are_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("base = 'world1'\n[axes\n")
    with pytest.raises(ConfigError, match="not valid TOML") as err:
        sw.load_spec(bad)
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="no such file"):
        sw.load_spec(tmp_path / "missing.toml")


def test_relative_base_path_is_resolved_against_the_spec(tmp_path: Path) -> None:
    (tmp_path / "sc").mkdir()
    (tmp_path / "sc" / "mine.toml").write_text("name = 'mine'\n[mission]\nkind = 'hover'\n")
    path = tmp_path / "s.toml"
    path.write_text("base = 'sc/mine.toml'\n[axes]\nseeds = [0, 1]\n")
    s = sw.load_spec(path)
    assert s.name == "s" and Path(s.base_ref).is_absolute()
    assert [scenario_of(t).name for t in sw.build_tasks(s)] == ["mine", "mine"]


@pytest.mark.parametrize("path", sorted(SWEEPS.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_specs_are_valid(path: Path) -> None:
    s = sw.load_spec(path)
    tasks = sw.build_tasks(s)
    expected = {
        "paper_conditions": 200,
        "stress": 216,
        "smoke": 4,
        "world1_seeds20": 80,
        "faults": 42,
        "safety": 1300,
    }
    expected = expected[s.name]
    assert len(tasks) == s.n_flights == expected


# ---------------------------------------------------------------- axis mapping


def test_wind_amplitude_maps_onto_each_kind() -> None:
    s = spec(
        {
            "wind": ["sine", "steps", "gusts", "constant"],
            "wind_amplitude_mps2": [4.0],
        }
    )
    by_kind = {t.labels["wind"]: scenario_of(t).disturbance for t in sw.build_tasks(s)}
    assert by_kind["sine"].amplitude_mps2 == 4.0
    assert by_kind["sine"].period_s == 5.0  # the base's other values are kept
    default_levels = DisturbanceConfig(kind="steps").levels_mps2
    assert max(abs(v) for v in by_kind["steps"].levels_mps2) == pytest.approx(4.0)
    assert by_kind["steps"].levels_mps2 == pytest.approx([v * 4.0 / 2.5 for v in default_levels])
    assert by_kind["gusts"].sigma_mps2 == (4.0, 4.0, 0.0)
    assert by_kind["constant"].vector_mps2 == (0.0, 4.0, 0.0)
    for dist in by_kind.values():
        assert sw.wind_amplitude_of(dist) == pytest.approx(4.0)


def test_wind_amplitude_does_not_apply_to_no_wind() -> None:
    with pytest.raises(ConfigError, match="wind_amplitude_mps2: does not apply to wind 'none'"):
        sw.build_tasks(spec({"wind": ["none", "sine"], "wind_amplitude_mps2": [1.0]}))


def test_speed_density_phi_law_and_controller_overrides() -> None:
    s = spec(
        {
            "controller": ["pid"],
            "speed_mps": [6.5],
            "density_per_100m2": [2.5],
            "phi_law": ["count"],
            "seeds": [7],
        }
    )
    (task,) = sw.build_tasks(s)
    sc = scenario_of(task)
    assert sc.controller.kind.value == "pid"
    assert sc.planner.v_max_mps == 6.5
    assert sc.world is not None and sc.world.n_poles == 30  # 2.5 per 100 m^2 x 1200 m^2
    assert sc.phi_law.kind.value == "count"
    assert sc.seed == 7
    assert task.labels["n_poles"] == 30 and task.labels["density_per_100m2"] == 2.5


def test_values_that_a_scenario_refuses_fail_before_any_flight() -> None:
    with pytest.raises(ConfigError, match=r"controller='pidd'.*scenario\.controller\.kind"):
        sw.build_tasks(spec({"controller": ["casc", "pidd"]}))
    with pytest.raises(ConfigError, match="speed_mps: base 'hover' flies no world"):
        sw.build_tasks(spec({"speed_mps": [3.0]}, base="hover"))
    with pytest.raises(ConfigError, match="n_poles: needs a world1 base"):
        sw.build_tasks(spec({"n_poles": [3]}, base="world2"))
    with pytest.raises(ConfigError, match="have the same configuration"):
        sw.build_tasks(spec({"density_per_100m2": [1.0, 1.01]}))  # both 12 poles


def test_fixed_overrides_merge_with_axis_tables() -> None:
    s = spec(
        {"wind_amplitude_mps2": [1.0, 2.0]},
        overrides={"disturbance": {"period_s": 8.0}, "timeout_s": 20.0},
    )
    for task, amp in zip(sw.build_tasks(s), (1.0, 2.0), strict=True):
        sc = scenario_of(task)
        assert sc.disturbance.period_s == 8.0 and sc.disturbance.amplitude_mps2 == amp
        assert sc.timeout_s == 20.0


def test_key_is_the_configuration_and_the_version(monkeypatch: pytest.MonkeyPatch) -> None:
    a = load_scenario("hover", seed=1)
    assert sw.flight_key(a) == sw.flight_key(load_scenario("hover", seed=1))
    assert sw.flight_key(a) != sw.flight_key(load_scenario("hover", seed=2))
    key = sw.flight_key(a)
    monkeypatch.setattr("tubefly.experiments.sweeps.keys.__version__", "99.0")
    assert sw.flight_key(a) != key


# ---------------------------------------------------------------- rows and storage

WORLD_SUMMARY = {
    "status": "COLLISION",
    "controller": "pid",
    "seed": 0,
    "perfect_state": False,
    "sim_time_s": 12,  # an int where a float is expected: stored as float64
    "peak_xy_error_m": 0.3,
    "world": "world1",
    "world_seed": 0,
    "collision_with": "pole 3",
    "collision_time_s": 11.5,
    "plan_ms_median": 0.9,
    "replans": 300,
    "brand_new_key": [1, 2],
}
HOVER_SUMMARY = {
    "status": "COMPLETED",
    "controller": "casc",
    "seed": 1,
    "sim_time_s": 6.0,
    "peak_xy_error_m": 0.01,
    "collision_with": None,
    "replans": None,
}


def test_rows_of_any_kind_read_as_one_table(tmp_path: Path) -> None:
    tasks = sw.build_tasks(spec({"controller": ["casc", "pid"], "seeds": [0, 1]}))
    folder = tmp_path / "flights"
    folder.mkdir()
    rows = [
        {**_base_row(tasks[0]), **sw.summary_columns(HOVER_SUMMARY, tasks[0].labels)},
        {**_base_row(tasks[1]), **sw.summary_columns(WORLD_SUMMARY, tasks[1].labels)},
        sw.error_row(tasks[2], ValueError("no such world"), "Traceback ..."),
    ]
    for row in rows:
        sw.write_part(folder, row)
    assert not list(folder.glob(".*"))  # no temporary file is left
    table = pads.dataset(folder, format="parquet").to_table()  # default discovery
    assert table.schema.equals(sw.SCHEMA, check_metadata=False)
    got = {r["key"]: r for r in table.to_pylist()}
    world = got[tasks[1].key]
    assert world["sim_time_s"] == 12.0 and world["replans"] == 300
    assert '"brand_new_key": [1, 2]' in world["extra_json"]
    assert world["controller"] == "pid"  # the summary agrees: nothing extra
    err = got[tasks[2].key]
    assert err["error"] == "ValueError: no such world" and err["status"] is None
    assert err["controller"] == "casc" and err["seed"] == 1


def test_a_disagreeing_summary_value_is_kept() -> None:
    (task,) = sw.build_tasks(spec({"controller": ["casc"]}, base="hover"))
    cols = sw.summary_columns({"controller": "something-else", "seed": 0}, task.labels)
    assert cols["extra_json"] == '{"summary.controller": "something-else"}'


# ---------------------------------------------------------------- statistics


def test_wilson_interval_closed_form() -> None:
    # k = 5, n = 10: centred on 1/2, half-width z sqrt(1/40 + z^2/400) / (1 + z^2/10).
    half = Z95 * math.sqrt(0.25 / 10 + Z95**2 / 400) / (1 + Z95**2 / 10)
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.5 - half, abs=1e-12) and hi == pytest.approx(0.5 + half)
    assert (lo, hi) == pytest.approx((0.236593, 0.763407), abs=1e-6)
    # k = 0: [0, z^2 / (n + z^2)]; k = n mirrors it.
    assert wilson_interval(0, 10) == pytest.approx((0.0, Z95**2 / (10 + Z95**2)))
    assert wilson_interval(10, 10) == pytest.approx((10 / (10 + Z95**2), 1.0))
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


@pytest.mark.parametrize(("k", "n"), [(0, 1), (1, 3), (17, 50), (49, 50), (120, 200)])
def test_wilson_interval_agrees_with_scipy(k: int, n: int) -> None:
    ci = scipy.stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_success_rule() -> None:
    assert is_success({"status": "GOAL_REACHED", "mission": "world"})
    assert not is_success({"status": "COMPLETED", "mission": "world"})
    assert is_success({"status": "COMPLETED", "mission": "hover"})
    assert not is_success({"status": "TIMEOUT", "mission": "track"})


def fake_rows() -> list[dict]:
    rows = []
    for controller, successes in (("casc", 9), ("pid", 4)):
        for amp in (1.0, 3.0):
            for seed in range(10):
                ok = seed < (successes if amp == 3.0 else 10)
                rows.append(
                    {
                        "key": f"{controller}-{amp}-{seed}",
                        "mission": "world",
                        "controller": controller,
                        "wind_amplitude_mps2": amp,
                        "seed": seed,
                        "status": "GOAL_REACHED" if ok else "COLLISION",
                        "peak_xy_error_m": 0.1 * (seed + 1),
                        "plan_ms_median": 1.0,
                        "error": "RuntimeError: x" if seed == 9 and controller == "pid" else None,
                    }
                )
    return rows


def test_cell_statistics_and_table() -> None:
    stats = cell_stats(fake_rows(), ["controller", "wind_amplitude_mps2"])
    assert [(s.cell["controller"], s.cell["wind_amplitude_mps2"]) for s in stats] == [
        ("casc", 1.0),
        ("casc", 3.0),
        ("pid", 1.0),
        ("pid", 3.0),
    ]
    pid3 = stats[3]
    assert (pid3.n, pid3.errors, pid3.successes, pid3.collisions) == (9, 1, 4, 5)
    assert pid3.success_ci == wilson_interval(4, 9)
    assert stats[0].median_peak_xy_error_m == pytest.approx(0.55)
    table = markdown_table(stats, ["controller", "wind_amplitude_mps2"])
    assert "| pid | 3 | 9 | 1 | 4/9 = 44.4 % [" in table
    assert len(table.strip().splitlines()) == 2 + 4


def test_report_from_a_dataset(tmp_path: Path) -> None:
    folder = sw.flights_dir(tmp_path)
    folder.mkdir()
    template = dict.fromkeys(sw.SCHEMA.names)
    for row in fake_rows():
        sw.write_part(folder, {**template, **row})
    report = write_report(tmp_path)
    assert (tmp_path / "report.md").read_text() == report.markdown
    assert "| casc | 3 | 10 | 0 | 9/10 = 90.0 % [" in report.markdown
    assert [p.name for p in report.plots] == ["success_vs_wind_amplitude_mps2.png"]
    assert report.plots[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_sweep_of_parts_is_the_union_of_its_parts() -> None:
    spec = sw.parse_spec(
        {
            "name": "u",
            "parts": [
                {"base": "world1", "axes": {"controller": ["casc", "pid"], "seeds": [0, 1]}},
                {"base": "world2", "axes": {"phi_law": ["count", "clear_path"], "seeds": [5]}},
            ],
        }
    )
    assert spec.n_flights == 2 * 2 + 2 * 1
    assert spec.axes["base"] == ("world1", "world2")
    assert set(spec.axes) == {"base", "controller", "seeds", "phi_law"}
    tasks = sw.build_tasks(spec)
    assert len(tasks) == 6 and len({t.key for t in tasks}) == 6
    assert [t.labels["base"] for t in tasks].count("world2") == 2
    with pytest.raises(ConfigError, match=r"sweep\.parts\[1\]\.axes\.wnd"):
        sw.parse_spec(
            {"parts": [{"base": "world1"}, {"base": "world1", "axes": {"wnd": ["sine"]}}]}
        )
    with pytest.raises(ConfigError, match=r"sweep\.axes: goes inside each"):
        sw.parse_spec({"axes": {}, "parts": [{"base": "world1"}]})
