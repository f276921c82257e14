"""tubefly's controller inside RotorPy (run when the ``rotorpy`` extra is installed)."""

import runpy
from pathlib import Path

import numpy as np
import pytest

rotorpy = pytest.importorskip("rotorpy")

from rotorpy.vehicles.hummingbird_params import quad_params  # noqa: E402

from tubefly.control.stack import ControllerInputError  # noqa: E402
from tubefly.conventions import wxyz_to_xyzw  # noqa: E402
from tubefly.errors import ConfigError  # noqa: E402
from tubefly.integrations.rotorpy import (  # noqa: E402
    ROTORPY_ABSTRACTIONS,
    RotorPyController,
    nominal_from_quad_params,
    rotor_corners,
)

EXAMPLE = runpy.run_path(str(Path(__file__).parents[2] / "examples" / "rotorpy_circle.py"))
LAPS = 0.6  # past the ramp and half a lap: every phase of the flight, in under a minute

KEYS = {
    "cmd_motor_speeds",
    "cmd_motor_thrusts",
    "cmd_thrust",
    "cmd_moment",
    "cmd_q",
    "cmd_w",
    "cmd_v",
    "cmd_acc",
}


def hover_call(ctrl: RotorPyController, t: float, yaw_rate: float = 0.0) -> dict:
    state = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0, 0, 1]), "w": np.zeros(3)}
    flat = {
        "x": np.zeros(3),
        "x_dot": np.zeros(3),
        "x_ddot": np.zeros(3),
        "x_dddot": np.zeros(3),
        "x_ddddot": np.zeros(3),
        "yaw": 0.0,
        "yaw_dot": yaw_rate,
    }
    return ctrl.update(t, state, flat)


def test_the_hummingbird_is_read_in_rotorpys_rotor_order() -> None:
    assert rotor_corners(quad_params) == ("FL", "FR", "RR", "RL")
    nominal = nominal_from_quad_params(quad_params)
    assert nominal.thrust_per_throttle_N is None
    assert nominal.arm_length_m == pytest.approx(0.17)
    assert nominal.max_rotor_thrust_N == pytest.approx(5.57e-06 * 1500**2)


def test_the_control_dict_has_every_key_rotorpy_reads_and_its_units() -> None:
    ctrl = RotorPyController.from_quad_params("casc", quad_params, output="wrench")
    u = hover_call(ctrl, 0.0)
    assert set(u) == KEYS
    weight = quad_params["mass"] * 9.81
    assert u["cmd_thrust"] == pytest.approx(weight, rel=1e-9)
    np.testing.assert_allclose(u["cmd_motor_thrusts"], weight / 4, rtol=1e-9)
    hover_speed = np.sqrt(weight / 4 / quad_params["k_eta"])
    np.testing.assert_allclose(u["cmd_motor_speeds"], hover_speed, rtol=1e-9)
    np.testing.assert_allclose(u["cmd_q"], [0, 0, 0, 1], atol=1e-12)  # scalar last
    np.testing.assert_allclose(u["cmd_acc"], [0, 0, 9.81], rtol=1e-9)
    assert set(ROTORPY_ABSTRACTIONS) >= {"cmd_motor_speeds", "cmd_ctbm", "cmd_ctbr"}


def test_a_yaw_moment_reaches_the_right_rotorpy_rotors() -> None:
    # positive yaw (CCW seen from above) needs more force on the rotors whose reaction
    # torque is positive: RotorPy's rotor_directions == +1 (r1 FL and r3 RR)
    ctrl = RotorPyController.from_quad_params("casc", quad_params, output="rotor_thrusts")
    hover_call(ctrl, 0.0)
    u = hover_call(ctrl, 0.002, yaw_rate=2.0)
    assert u["cmd_moment"][2] > 0
    f = u["cmd_motor_thrusts"]
    assert f[0] > f[1] and f[2] > f[3] and f[0] == pytest.approx(f[2])


def test_rotorpy_quaternions_are_converted() -> None:
    ctrl = RotorPyController.from_quad_params("se3", quad_params, output="wrench")
    yawed = np.array([np.cos(0.2), 0.0, 0.0, np.sin(0.2)])  # wxyz, yaw 0.4 rad
    state = RotorPyController.state_from_rotorpy(
        {"x": [0, 0, 0], "v": [0, 0, 0], "q": wxyz_to_xyzw(yawed), "w": [0, 0, 0]}
    )
    np.testing.assert_allclose(state.quat, yawed)
    assert ctrl.controller.name == "se3"


def test_time_going_back_is_refused_or_resets_on_request() -> None:
    strict = RotorPyController.from_quad_params("casc", quad_params, output="wrench")
    hover_call(strict, 0.0)
    hover_call(strict, 0.002)
    with pytest.raises(ControllerInputError, match="reset"):
        hover_call(strict, 0.0)
    lenient = RotorPyController.from_quad_params(
        "casc", quad_params, output="wrench", reset_on_rewind=True
    )
    first = hover_call(lenient, 0.0)
    hover_call(lenient, 0.002)
    again = hover_call(lenient, 0.0)
    np.testing.assert_array_equal(first["cmd_motor_thrusts"], again["cmd_motor_thrusts"])


def test_throttle_output_is_refused() -> None:
    nominal = nominal_from_quad_params(quad_params).model_copy(
        update={"thrust_per_throttle_N": 10.0}
    )
    from tubefly.control.factory import make_flight_controller

    fc = make_flight_controller("casc", nominal)
    with pytest.raises(ConfigError, match="rotor_thrusts"):
        RotorPyController(fc, quad_params)


@pytest.fixture(scope="module")
def flights() -> dict:
    fly = EXAMPLE["fly"]
    return {
        (actuator, name): fly(name, actuator, laps=LAPS)
        for actuator in ("motor speeds", "wrench")
        for name in ("casc", "se3")
    }


@pytest.mark.parametrize("actuator", ["motor speeds", "wrench"])
def test_casc_holds_its_tube_in_wind_under_a_thrust_mismatch(flights, actuator) -> None:
    casc = flights[(actuator, "casc")]
    assert casc.in_tube == 1.0, casc
    # it learnt the weaker rotors (0.8 at hover; in forward flight in wind translational
    # lift and rotor drag move the effective gain, and the estimate with it)
    assert 0.7 < casc.thrust_gain_hat < 0.95, casc


@pytest.mark.parametrize("actuator", ["motor speeds", "wrench"])
def test_casc_peak_error_is_below_rotorpys_se3(flights, actuator) -> None:
    casc, se3 = flights[(actuator, "casc")], flights[(actuator, "se3")]
    assert casc.peak_m < se3.peak_m, (casc, se3)
    assert casc.rms_m < se3.rms_m, (casc, se3)


def test_the_example_prints_its_table(capsys) -> None:
    rows = EXAMPLE["main"](["--laps", "0.05"])
    out = capsys.readouterr().out
    assert "tubefly CASC" in out and "RotorPy SE3Control" in out
    assert len(rows) == 5
