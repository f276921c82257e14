"""Mismatch on every nominal parameter: the table, the presets, and how they are chosen."""

import pytest
from click.testing import CliRunner

from tubefly.cli import main
from tubefly.errors import ConfigError
from tubefly.params import MISMATCH_PRESETS, Mismatch, NominalVehicle, VehicleParams
from tubefly.sim.scenario import load_scenario


def test_default_is_the_documented_assumption(vehicle: VehicleParams) -> None:
    n = NominalVehicle.from_truth(vehicle, Mismatch())
    assert MISMATCH_PRESETS["paper"] == Mismatch()
    assert n.thrust_per_throttle_N == pytest.approx(vehicle.hover_thrust_per_throttle_N / 0.8)
    assert n.inertia[0, 0] == pytest.approx(1.1 * vehicle.inertia[0, 0])
    assert n.drag_coefficient_per_m == (0.0, 0.0, 0.0)
    # every other parameter as measured
    assert n.mass_kg == vehicle.body.mass_kg
    assert n.arm_length_m == vehicle.rotors.arm_length_m
    assert n.esc_time_constant_s == vehicle.rotors.esc_time_constant_s
    assert n.imu == vehicle.imu and n.pose_sensor == vehicle.pose_sensor


def test_harsh_preset_moves_every_nominal_parameter(vehicle: VehicleParams) -> None:
    m = MISMATCH_PRESETS["harsh"]
    n = NominalVehicle.from_truth(vehicle, m)
    assert n.mass_kg == pytest.approx(vehicle.body.mass_kg / 1.15)
    assert n.inertia[2, 2] == pytest.approx(0.8 * vehicle.inertia[2, 2])
    assert n.arm_length_m == pytest.approx(vehicle.rotors.arm_length_m / 1.05)
    assert n.yaw_torque_coefficient_m == pytest.approx(
        vehicle.rotors.yaw_torque_coefficient_m / 1.25
    )
    assert n.esc_time_constant_s == pytest.approx(vehicle.rotors.esc_time_constant_s / 2.0)
    assert n.pose_sensor.latency_s == pytest.approx(vehicle.pose_sensor.latency_s - 0.015)
    assert n.pose_sensor.position_noise_std_m == pytest.approx(
        vehicle.pose_sensor.position_noise_std_m / 2.0
    )
    assert n.imu.accel_noise_density_mps2_per_rthz == pytest.approx(
        vehicle.imu.accel_noise_density_mps2_per_rthz / 2.0
    )
    # the thrust gain b = 4 k / m the software believes, against the truth's, at hover
    b_true = 4 * vehicle.hover_thrust_per_throttle_N / vehicle.body.mass_kg
    b_nominal = 4 * n.thrust_per_throttle_N / n.mass_kg
    assert b_true / b_nominal == pytest.approx(0.7 / 1.15)


def test_presets_are_chosen_by_name_in_scenario_files_and_overrides(tmp_path) -> None:
    path = tmp_path / "harsh_hover.toml"
    path.write_text('name = "h"\nmismatch = "harsh"\n[mission]\nkind = "hover"\n')
    assert load_scenario(str(path)).mismatch == MISMATCH_PRESETS["harsh"]
    assert load_scenario("hover", mismatch="exact").mismatch == MISMATCH_PRESETS["exact"]
    custom = load_scenario("hover", mismatch={"mass_ratio": 1.1}).mismatch
    assert custom.mass_ratio == 1.1 and custom.thrust_gain_ratio == 0.8
    with pytest.raises(ConfigError, match=r"^scenario\.mismatch: unknown preset 'rough'"):
        load_scenario("hover", mismatch="rough")
    with pytest.raises(ConfigError, match=r"^scenario\.mismatch\.mass_ratio: "):
        load_scenario("hover", mismatch={"mass_ratio": -1.0})


def test_cli_refuses_an_unknown_preset_in_one_line() -> None:
    res = CliRunner().invoke(main, ["fly", "hover", "--mismatch", "rough"])
    assert res.exit_code == 2
    assert "scenario.mismatch: unknown preset 'rough'" in res.output
