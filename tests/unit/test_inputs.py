"""Issue 14: inputs that cannot crash, meaningless inputs refused, keys that see contents.

Regression tests of defects 2 (keys), 5 (tracebacks), 6 (meaningless inputs accepted)
and 8 (log units and column order). The fuzz suite (test_fuzz_inputs.py) generates many
more inputs; these name the cases of the issue one by one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tubefly.errors import ConfigError
from tubefly.experiments.sweeps.keys import flight_key, source_hash
from tubefly.params import load_vehicle
from tubefly.sim.log import FlightLog
from tubefly.sim.loop import Flight, log_channels, unit_of
from tubefly.sim.scenario import load_inputs, load_scenario

SHIPPED = Path(__file__).parents[2] / "vehicles" / "paper_quad.toml"
VEHICLE = SHIPPED.read_text()


def scenario_file(tmp_path: Path, text: str, vehicle: str | None = None) -> Path:
    if vehicle is not None:
        (tmp_path / "veh.toml").write_text(vehicle)
        text = 'vehicle = "veh.toml"\n' + text  # relative to the scenario file's folder
    path = tmp_path / "sc.toml"
    path.write_text(text)
    return path


def refused(tmp_path: Path, text: str, vehicle: str | None = None) -> str:
    with pytest.raises(ConfigError) as err:
        load_inputs(str(scenario_file(tmp_path, text, vehicle)))
    msg = str(err.value)
    assert "\n" not in msg
    return msg


# ------------------------------------------------------------------ defect 5: no traceback

TRACEBACK_CASES = {
    "inf hold_s": ("[mission]\nhold_s = inf\n", None, "scenario.mission.hold_s"),
    "inf timeout_s": ("timeout_s = inf\n", None, "scenario.timeout_s"),
    "inf physics_hz": ("[rates]\nphysics_hz = inf\n", None, "scenario.rates.physics_hz"),
    "1e300 physics_hz": ("[rates]\nphysics_hz = 1e300\n", None, "scenario.rates.physics_hz"),
    "long vehicle name": (f'vehicle = "{"x" * 10_000}"\n', None, "scenario.vehicle"),
    "nested 5000 deep": ("a = " + "[" * 5000 + "]" * 5000 + "\n", None, "nested too deeply"),
    "tiny mass": ("", VEHICLE.replace("mass_kg = 0.9", "mass_kg = 1e-9"), "vehicle.body.mass_kg"),
    "idle 0.99": (
        "",
        VEHICLE.replace("idle_fraction = 0.15", "idle_fraction = 0.99"),
        "take off at idle",
    ),
    "rotor speed inf": (
        "",
        VEHICLE.replace("rotor_speed_max_radps = 2000.0", "rotor_speed_max_radps = inf"),
        "vehicle.rotors.rotor_speed_max_radps",
    ),
    "imu noise 1e300": (
        "",
        VEHICLE.replace(
            "accel_noise_density_mps2_per_rthz = 0.003", "accel_noise_density_mps2_per_rthz = 1e300"
        ),
        "vehicle.imu.accel_noise_density_mps2_per_rthz",
    ),
    "arm 1e300": (
        "",
        VEHICLE.replace("arm_length_m = 0.125", "arm_length_m = 1e300"),
        "vehicle.rotors.arm_length_m",
    ),
    "nominal cannot hover": ("[mismatch]\nthrust_gain_ratio = 3.0\n", None, "scenario.mismatch"),
}


@pytest.mark.parametrize("case", TRACEBACK_CASES)
def test_inputs_that_gave_tracebacks_are_refused_in_one_line(tmp_path: Path, case: str) -> None:
    text, vehicle, named = TRACEBACK_CASES[case]
    assert named in refused(tmp_path, text, vehicle)


@pytest.mark.parametrize(
    ("content", "named"),
    [
        (b"\xff\xfe\x00garbage\x80", "not UTF-8 text"),
        (b"", "is empty"),
    ],
)
def test_garbage_and_empty_scenario_files_are_refused(
    tmp_path: Path, content: bytes, named: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(ConfigError, match=named):
        load_inputs(str(path))


def test_folders_devices_and_garbage_vehicles_are_refused(tmp_path: Path) -> None:
    (tmp_path / "garbage.toml").write_bytes(bytes(range(256)))
    for ref, named in (
        (str(tmp_path), "is a folder"),
        ("/dev/zero", "not a regular file"),
        (str(tmp_path / "garbage.toml"), "not UTF-8 text"),
        (str(tmp_path / "missing.toml"), "no such file"),
    ):
        with pytest.raises(ConfigError, match=named):
            load_vehicle(ref)
    with pytest.raises(ConfigError, match="is a folder"):
        load_inputs(str(tmp_path))


# ------------------------------------------------------------------ defect 6: meaningless

MEANINGLESS = {
    "nominal inertia asymmetric": (
        "[nominal]\nmass_kg = 0.9\ninertia_kgm2 = [[0.005, 0.001, 0], [0, 0.005, 0], [0, 0, 0.009]]"
        "\narm_length_m = 0.125\nyaw_torque_coefficient_m = 0.016\nthrust_per_throttle_N = 3.0"
        "\ndrag_coefficient_per_m = [0, 0, 0]\nradius_m = 0.3\n",
        None,
        "scenario.nominal.inertia_kgm2: must be symmetric",
    ),
    "nominal inertia negative definite": (
        "[nominal]\nmass_kg = 0.9\ninertia_kgm2 = [[-0.005, 0, 0], [0, -0.005, 0], [0, 0, -0.009]]"
        "\narm_length_m = 0.125\nyaw_torque_coefficient_m = 0.016\nthrust_per_throttle_N = 3.0"
        "\ndrag_coefficient_per_m = [0, 0, 0]\nradius_m = 0.3\n",
        None,
        "scenario.nominal.inertia_kgm2: must be positive definite",
    ),
    "triangle inequality": (
        "",
        VEHICLE.replace("[0.0, 0.0, 0.0088]", "[0.0, 0.0, 0.02]"),
        "triangle inequality",
    ),
    "radius 1e300": ("", VEHICLE.replace("radius_m = 0.3 ", "radius_m = 1e300 "), "radius_m"),
    "NaN start": ("[initial]\nposition_m = [nan, 0, 0]\n", None, "initial.position_m[0]"),
    "inf yaw": ("[initial]\nyaw_rad = inf\n", None, "scenario.initial.yaw_rad"),
    "inf inertia": (
        "",
        VEHICLE.replace("[0.0049, 0.0, 0.0]", "[inf, 0.0, 0.0]"),
        "vehicle.body.inertia_kgm2",
    ),
    "inf inertia_ratio": ("[mismatch]\ninertia_ratio = inf\n", None, "mismatch.inertia_ratio"),
    "ESC 1e-300": (
        "",
        VEHICLE.replace("esc_time_constant_s = 0.025", "esc_time_constant_s = 1e-300"),
        "esc_time_constant_s",
    ),
    "ESC faster than physics": (
        "",
        VEHICLE.replace("esc_time_constant_s = 0.025", "esc_time_constant_s = 0.0005"),
        "shorter than the physics step",
    ),
    "sine 1e300": (
        "[disturbance]\nkind = 'sine'\namplitude_mps2 = 1e300\n",
        None,
        "disturbance.amplitude_mps2",
    ),
    "altitude 1e300": ("[mission]\naltitude_m = 1e300\n", None, "mission.altitude_m"),
    "inverted bounds": (
        "[bounds]\nx_m = [10, -10]\n",
        None,
        "scenario.bounds.x_m: must be (min, max)",
    ),
    "start outside bounds": ("[initial]\nposition_m = [500, 0, 0]\n", None, "outside the bounds"),
    "z_max 1e-300": ("[bounds]\nz_max_m = 1e-300\n", None, "not inside the bounds"),
    "start underground": ("[initial]\nposition_m = [0, 0, -5]\n", None, "below the ground"),
    "perfect_state yes": ('perfect_state = "yes"\n', None, "perfect_state"),
    "number as text": ('[mission]\nhold_s = "2"\n', None, "mission.hold_s"),
    "NaN outlier": (
        "[faults]\npose_outliers = [{ t_s = 1.0, offset_m = [nan, 0, 0] }]\n",
        None,
        "pose_outliers[0].offset_m[0]",
    ),
    "fault after the end": (
        "[faults]\ngusts = [{ t_s = 100.0, vector_mps2 = [0, 5, 0] }]\n",
        None,
        "after the flight's end",
    ),
    "date value": ("name = 1979-05-27\n", None, "scenario.name"),
    "initial with a world": (
        "[world]\nname = 'world1'\n[mission]\nkind = 'world'\n[initial]\nyaw_rad = 1.0\n",
        None,
        "scenario.initial: does not apply",
    ),
    "n_poles beyond any forest": (
        "[world]\nname = 'world1'\nn_poles = 1000000\n[mission]\nkind = 'world'\n",
        None,
        "world.n_poles",
    ),
}


@pytest.mark.parametrize("case", MEANINGLESS)
def test_meaningless_inputs_are_refused_with_a_reason(tmp_path: Path, case: str) -> None:
    text, vehicle, named = MEANINGLESS[case]
    assert named in refused(tmp_path, text, vehicle)


WORLD = """
name = "w"
start = {start}
goal = {goal}
poles = [{{ x_m = 5.0, y_m = 0.0, radius_m = 0.15 }}]
[bounds]
x_min_m = -5.0
x_max_m = 20.0
y_min_m = -5.0
y_max_m = 5.0
z_min_m = -2.0
z_max_m = 5.0
"""


@pytest.mark.parametrize(
    ("start", "goal", "named"),
    [
        ("[5.3, 0.0, 0.0]", "[15.0, 0.0, 1.5]", "world.start: the vehicle's sphere"),
        ("[0.0, 0.0, -1.0]", "[15.0, 0.0, 1.5]", "world.start: (0, 0, -1) is below the ground"),
        ("[0.0, 0.0, 0.0]", "[0.0, 0.0, 0.0]", "world.goal: (0, 0, 0) is the start"),
        ("[0.0, 0.0, 0.0]", "[0.2, 0.0, 0.3]", "within the goal radius"),
    ],
)
def test_meaningless_worlds_are_refused(tmp_path: Path, start: str, goal: str, named: str) -> None:
    (tmp_path / "w.toml").write_text(WORLD.format(start=start, goal=goal))
    text = "[world]\nname = 'w.toml'\n[mission]\nkind = 'world'\n"
    assert named in refused(tmp_path, text)


def test_world_seed_must_not_be_negative() -> None:
    from tubefly.world.forest import preset

    with pytest.raises(ConfigError, match=r"world\.seed"):
        preset("world1", -1)


# ------------------------------------------------------------------ relative paths (defect 7)


def test_relative_paths_are_taken_from_the_scenario_file_and_the_text_is_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = scenario_file(tmp_path, "[mission]\nhold_s = 1.0\n", VEHICLE)
    monkeypatch.chdir("/")
    inputs = load_inputs(str(path))
    assert Path(inputs.scenario.vehicle) == tmp_path / "veh.toml"
    assert inputs.vehicle_text == VEHICLE
    (tmp_path / "veh.toml").unlink()  # the inputs need the file no more
    assert inputs.truth_vehicle().body.mass_kg == 0.9


# ------------------------------------------------------------------ defect 2: keys


def test_keys_hash_the_vehicle_contents_not_its_path(tmp_path: Path) -> None:
    path = scenario_file(tmp_path, "[mission]\nhold_s = 1.0\n", VEHICLE)
    key = flight_key(load_inputs(str(path)))
    (tmp_path / "veh.toml").write_text(VEHICLE.replace("mass_kg = 0.9", "mass_kg = 1.5"))
    assert flight_key(load_inputs(str(path))) != key  # same path, new contents: flown again
    (tmp_path / "veh.toml").write_text(VEHICLE)
    assert flight_key(load_inputs(str(path))) == key  # the same contents: the same flight
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / "veh.toml").write_text(VEHICLE)
    (other / "sc.toml").write_text(path.read_text())
    assert flight_key(load_inputs(str(other / "sc.toml"))) == key  # paths are not keyed


def test_keys_hash_world_files_and_the_package_sources(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "w.toml").write_text(WORLD.format(start="[0.0, 0.0, 0.0]", goal="[15.0, 0, 1.5]"))
    text = "[world]\nname = 'w.toml'\n[mission]\nkind = 'world'\n"
    path = scenario_file(tmp_path, text)
    key = flight_key(load_inputs(str(path)))
    (tmp_path / "w.toml").write_text(WORLD.format(start="[0.0, 0.0, 0.0]", goal="[16.0, 0, 1.5]"))
    moved_goal = flight_key(load_inputs(str(path)))
    assert moved_goal != key
    assert len(source_hash()) == 64
    import tubefly.experiments.sweeps.keys as keys

    monkeypatch.setattr(keys, "source_hash", lambda: "0" * 64)  # as if the code had changed
    assert flight_key(load_inputs(str(path))) != moved_goal


# ------------------------------------------------------------------ defect 8: logs


def test_every_log_channel_spells_its_unit_one_way() -> None:
    allowed = {"s", "m", "m/s", "m/s^2", "rad", "rad/s", "1", "N", "N m", "1/m", "ms", "m s"}
    allowed |= {"throttle/(m/s^2)"}
    for kind in ("casc", "pid", "pid-matched", "se3"):
        flight = Flight(load_scenario("hover", controller={"kind": kind}))
        extra = {"obstacle_count": 0.0, "buffer_m": 0.0, "plan_latency_ms": 0.0}
        chans = log_channels(flight.controller.position_loop.diagnostics() | extra)
        units = {c.name: c.unit for c in chans}
        assert set(units.values()) <= allowed, units
    assert unit_of("casc_b_inv_hat_throttle_per_mps2") == "throttle/(m/s^2)"
    assert unit_of("casc_s_mps") == "m/s" and unit_of("obstacle_count") == "1"


def test_a_log_with_reordered_columns_loads_the_same(tmp_path: Path) -> None:
    log = FlightLog()
    from tubefly.sim.log import Channel

    log.channels = {"t": Channel("t", "s"), "truth_position": Channel("truth_position", "m", 3)}
    log.data = {"t": np.arange(4.0)[:, None], "truth_position": np.arange(12.0).reshape(4, 3)}
    table = log.to_table()
    reordered = table.select(["truth_position[2]", "t", "truth_position[0]", "truth_position[1]"])
    pq.write_table(reordered, tmp_path / "log.parquet")
    back = FlightLog.load(tmp_path / "log.parquet")
    np.testing.assert_array_equal(back["truth_position"], log.data["truth_position"])
    pq.write_table(pa.table({"x": [1.0]}), tmp_path / "foreign.parquet")
    with pytest.raises(ConfigError, match=r"log\.x: no .channel. metadata"):
        FlightLog.load(tmp_path / "foreign.parquet")
