"""The flight controller as a library: actuator modes, gains, reset, time, inputs."""

import numpy as np
import pytest

from tubefly.control.casc import B_INV
from tubefly.control.factory import ControllerKind, make_flight_controller, resolve_gains
from tubefly.control.stack import ControllerInputError, FlightGains
from tubefly.errors import ConfigError
from tubefly.params import Mismatch, NominalVehicle, VehicleParams
from tubefly.rotation import quat_from_axis_angle, quat_multiply, rotate
from tubefly.types import GRAVITY_MPS2, ActuatorMode, Reference, State

KINDS = [k.value for k in ControllerKind]
MODES = [m.value for m in ActuatorMode]
DT = 0.002
J_TRUE = np.diag([0.006, 0.006, 0.010])
WRENCH_NOMINAL = dict(  # a wrench user's vehicle: no throttle map, no rotor limit
    mass_kg=1.0,
    inertia_kgm2=tuple(tuple(r) for r in (1.1 * J_TRUE).tolist()),
    arm_length_m=0.15,
    yaw_torque_coefficient_m=0.016,
    drag_coefficient_per_m=(0.0, 0.0, 0.0),
    radius_m=0.3,
)


@pytest.fixture(scope="module")
def nominal(vehicle: VehicleParams) -> NominalVehicle:
    return NominalVehicle.from_truth(vehicle, Mismatch())


def inputs(k: int) -> tuple[float, State, Reference]:
    """A varied but deterministic input sequence (the vehicle wobbling near hover)."""
    t = DT * k
    s = np.sin(3.0 * t)
    q = quat_from_axis_angle(np.array([1.0, 0.5, 0.2]) / np.linalg.norm([1, 0.5, 0.2]), 0.1 * s)
    est = State(
        np.array([0.1 * s, -0.05, 2.0 + 0.02 * s]),
        np.array([0.3 * np.cos(3 * t), 0.1, 0.0]),
        q,
        np.array([0.2 * s, -0.1, 0.05]),
        np.array([0.5 * s, 0.0, 0.1]),
    )
    ref = Reference(
        np.array([0.0, 0.0, 2.0]),
        np.array([0.5, 0.0, 0.0]),
        np.array([0.0, 0.2 * s, 0.0]),
        np.zeros(3),
        np.zeros(3),
        0.1,
        0.0,
    )
    return t, est, ref


def commands(fc, n: int = 60, t0: float = 0.0) -> np.ndarray:
    out = []
    for k in range(n):
        t, est, ref = inputs(k)
        cmd = fc.update(t0 + t, est, ref)
        out.append(np.concatenate([cmd.throttles, cmd.rotor_thrusts_N, [cmd.thrust_N]]))
    return np.array(out)


def build(kind: str, nominal: NominalVehicle, output: str = "throttles", **kw):
    return make_flight_controller(kind, nominal, output=output, **kw)


# ---------------------------------------------------------------------------- reset, time


@pytest.mark.parametrize("output", MODES)
@pytest.mark.parametrize("kind", KINDS)
def test_reset_then_the_same_inputs_give_the_commands_of_a_fresh_controller(
    nominal, kind: str, output: str
) -> None:
    fresh = commands(build(kind, nominal, output))
    fc = build(kind, nominal, output)
    fc.set_phi(1.2)
    commands(fc, 40, t0=5.0)  # move estimates, integrators, Phi, clock away
    fc.reset()
    np.testing.assert_array_equal(commands(fc), fresh)


@pytest.mark.parametrize("kind", KINDS)
def test_time_that_repeats_or_goes_back_is_refused_and_changes_nothing(nominal, kind) -> None:
    fc = build(kind, nominal)
    commands(fc, 10)
    t, est, ref = inputs(9)
    before = fc.position_loop.diagnostics()
    for bad in (t, t - DT, float("nan")):
        with pytest.raises(ControllerInputError, match="t_s") as info:
            fc.update(bad, est, ref)
        assert "\n" not in str(info.value)
    after = fc.position_loop.diagnostics()
    for name in before:
        np.testing.assert_array_equal(before[name], after[name])
    fc.update(t + DT, est, ref)  # and it goes on


# ---------------------------------------------------------------------------- inputs


def test_lists_and_ints_are_coerced(nominal) -> None:
    a, b = build("casc", nominal), build("casc", nominal)
    hover = State(np.array([0.0, 0, 2]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    ref = Reference(np.array([0.0, 0, 2]), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0, 0)
    loose_state = State([0, 0, 2], [0, 0, 0], (1, 0, 0, 0), [0, 0, 0], np.zeros(3, dtype=int))
    loose_ref = Reference([0, 0, 2], [0, 0, 0], [0, 0, 0], [0, 0, 0], (0, 0, 0), np.int64(0), 0)
    for k in range(3):
        full = State(hover.position, hover.velocity, hover.quat, hover.omega, np.zeros(3))
        ca = a.update(DT * k, full, ref)
        cb = b.update(DT * k if k else 0, loose_state, loose_ref)  # an int time too
        np.testing.assert_array_equal(ca.throttles, cb.throttles)


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("position", [0.0, 0.0], r"state.position: expected shape \(3,\)"),
        ("velocity", np.zeros((3, 1)), r"state.velocity: expected shape \(3,\)"),
        ("omega", "abc", r"state.omega"),
        ("quat", [0.0, 0.0, 0.0, 1.0, 0.0], r"state.quat: expected shape \(4,\)"),
        ("acceleration", [1, 2], r"state.acceleration"),
    ],
)
def test_wrong_shapes_are_refused_by_name(nominal, field, value, match) -> None:
    fc = build("casc", nominal)
    _, est, ref = inputs(0)
    bad = State(**{**{f: getattr(est, f) for f in State.__slots__}, field: value})
    with pytest.raises(ControllerInputError, match=match):
        fc.update(0.0, bad, ref)


def test_reference_shapes_are_refused_by_name(nominal) -> None:
    fc = build("pid", nominal)
    _, est, ref = inputs(0)
    bad = Reference(ref.position, ref.velocity, ref.acceleration, [0, 0], ref.snap, 0.0, 0.0)
    with pytest.raises(ControllerInputError, match=r"reference\.jerk"):
        fc.update(0.0, est, bad)
    bad = Reference(ref.position, ref.velocity, ref.acceleration, ref.jerk, ref.snap, "N", 0.0)
    with pytest.raises(ControllerInputError, match=r"reference\.yaw"):
        fc.update(0.0, est, bad)


def test_non_unit_quaternion_is_refused_with_the_convention(nominal) -> None:
    fc = build("casc", nominal)
    _, est, ref = inputs(0)
    bad = State(est.position, est.velocity, np.array([1.0, 0.0, 0.0, 0.01]) * 1.01, est.omega)
    with pytest.raises(ControllerInputError, match=r"scalar first \[w, x, y, z\]") as info:
        fc.update(0.0, bad, ref)
    assert "\n" not in str(info.value)
    ok = State(est.position, est.velocity, np.array([1.0005, 0.0, 0.0, 0.0]), est.omega)
    fc.update(0.0, ok, ref)  # within 1e-3: accepted


def test_acceleration_is_estimated_from_velocity_when_not_given(nominal) -> None:
    fc = build("casc", nominal)
    a_true = np.array([0.5, -0.2, 1.0])
    _, _, ref = inputs(0)
    for k in range(5):
        v = a_true * DT * k
        fc.update(DT * k, State(np.zeros(3), v, np.array([1.0, 0, 0, 0]), np.zeros(3)), ref)
    np.testing.assert_allclose(fc.last_acceleration, a_true, rtol=1e-9)


def test_filtered_acceleration_estimate_converges(nominal) -> None:
    fc = build("casc", nominal, gains={"acceleration_filter_s": 0.02})
    a_true = np.array([0.5, -0.2, 1.0])
    _, _, ref = inputs(0)
    for k in range(200):
        v = a_true * DT * k
        fc.update(DT * k, State(np.zeros(3), v, np.array([1.0, 0, 0, 0]), np.zeros(3)), ref)
    np.testing.assert_allclose(fc.last_acceleration, a_true, rtol=1e-6)


def test_set_phi_refuses_non_positive_values(nominal) -> None:
    fc = build("casc", nominal)
    for bad in (0.0, -1.0, float("nan"), float("inf"), np.float64(-2.0), [0.5, 0.5]):
        with pytest.raises(ControllerInputError, match="phi"):
            fc.set_phi(bad)
    from tubefly.control.casc import PHI_TARGET

    for good in (0.7, np.float64(0.7), [0.7, 0.7, 0.7], np.full(3, 0.7)):  # one meaning
        fc.set_phi(good)
        assert fc.position_loop.state[PHI_TARGET].tolist() == [0.7, 0.7, 0.7]


# ---------------------------------------------------------------------------- actuator modes


def hover_inputs() -> tuple[State, Reference]:
    p = np.array([0.0, 0.0, 2.0])
    est = State(p, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3))
    return est, Reference(p, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0)


@pytest.mark.parametrize("output", MODES)
def test_every_command_carries_the_thrust_gain_estimate(nominal, output: str) -> None:
    est, ref = hover_inputs()
    fc = build("casc", nominal, output)
    fc.update(0.0, est, ref)
    base = fc.update(DT, est, ref)
    weight = nominal.mass_kg * GRAVITY_MPS2
    assert base.thrust_desired_N == pytest.approx(weight, rel=1e-9)
    assert base.thrust_N == pytest.approx(weight, rel=1e-9)
    # the estimate says the vehicle makes 20 % less thrust than nominal: ask 25 % more
    fc.position_loop.state[B_INV] = 1.25 * fc.position_loop.b_inv_nominal
    cmd = fc.update(2 * DT, est, ref)
    ratio = fc.thrust_gain_ratio_hat  # the step itself moved the estimate a little
    assert ratio == pytest.approx(0.8, rel=2e-3)
    assert cmd.thrust_desired_N == pytest.approx(weight, rel=1e-6)
    assert cmd.thrust_N == pytest.approx(cmd.thrust_desired_N / ratio, rel=1e-12)
    np.testing.assert_allclose(cmd.rotor_thrusts_N, cmd.thrust_N / 4, rtol=1e-12)
    if output == "throttles":
        np.testing.assert_allclose(
            cmd.throttles * nominal.thrust_per_throttle_N, cmd.rotor_thrusts_N, rtol=1e-12
        )
    else:
        assert np.isnan(cmd.throttles).all()
    assert cmd.output == output


def test_modes_agree_on_the_rotor_forces(nominal) -> None:
    runs = {m: commands(build("casc", nominal, m), 40) for m in MODES}
    # the throttle unit differs (thrust_per_throttle_N vs the virtual m g / 2), so the
    # adaptation differs slightly; the wrench and rotor-thrust modes share it exactly
    np.testing.assert_array_equal(runs["wrench"][:, 4:], runs["rotor_thrusts"][:, 4:])
    np.testing.assert_allclose(runs["throttles"][:, 4:], runs["wrench"][:, 4:], rtol=2e-2)


def test_nominal_without_throttle_map_is_accepted_for_wrench_and_refused_for_throttles() -> None:
    nominal = NominalVehicle(**WRENCH_NOMINAL)
    assert nominal.thrust_per_throttle_N is None
    make_flight_controller("casc", nominal, output="wrench")
    make_flight_controller("se3", WRENCH_NOMINAL, output="rotor_thrusts")  # a mapping works
    with pytest.raises(ConfigError, match="thrust_per_throttle_N") as info:
        make_flight_controller("casc", nominal)
    assert "\n" not in str(info.value)


def test_rotor_limit_is_validated() -> None:
    with pytest.raises(ConfigError, match="max_rotor_thrust_N"):
        make_flight_controller("casc", {**WRENCH_NOMINAL, "max_rotor_thrust_N": 2.0})


# ---------------------------------------------------------------------------- gains


def test_every_casc_gain_and_the_esc_lag_are_settable(nominal) -> None:
    fc = build(
        "casc",
        nominal,
        gains={
            "lam": 2.0,
            "K": [3.0, 3.0, 4.0],
            "esc_time_constant_s": 0.005,
            "gamma_pb": 0.01,
            "attitude": {"lam": 12},
        },
    )
    g = fc.position_loop.gains
    np.testing.assert_array_equal(g.lam, [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(g.K, [3.0, 3.0, 4.0])
    assert g.esc_time_constant_s == 0.005 and g.gamma_pb == 0.01
    np.testing.assert_array_equal(fc.position_loop._filters, [0.05, 0.005])
    np.testing.assert_array_equal(fc.attitude_gains.lam, [12.0, 12.0, 12.0])
    np.testing.assert_allclose(fc.bound_m(), 0.5 / 2.0)


def test_pid_and_se3_gains_are_settable(nominal) -> None:
    pid = build("pid", nominal, gains={"kp": [1, 2, 3], "ki": 0})
    np.testing.assert_array_equal(pid.position_loop.gains.kp, [1.0, 2.0, 3.0])
    matched = build("pid-matched", nominal, gains={"ki": 0.1})
    from tubefly.control.casc import CascGains

    casc = CascGains()  # CASC's bandwidth kept: poles at lambda and K/Phi (at hover)
    np.testing.assert_allclose(matched.position_loop.gains.kp, casc.lam * casc.layer_pole_radps())
    np.testing.assert_allclose(matched.position_loop.gains.kd, casc.lam + casc.layer_pole_radps())
    se3 = build("se3", nominal, gains={"k_R_per_J": 300.0})
    np.testing.assert_allclose(se3.position_loop.k_R, 300.0 * np.diag(nominal.inertia))


def test_typed_gains_are_accepted(nominal) -> None:
    from tubefly.control.casc import CascGains
    from tubefly.control.stack import AttitudeGains

    fc = build("casc", nominal, gains=CascGains(esc_time_constant_s=0.01))
    assert fc.position_loop.gains.esc_time_constant_s == 0.01
    fg = FlightGains(position=CascGains(lam=[4, 4, 4]), attitude=AttitudeGains(lam=[10, 10, 3]))
    fc = build("casc", nominal, gains=fg)
    assert isinstance(fc.position_loop.gains.lam, np.ndarray)
    with pytest.raises(ConfigError, match=r"gains\.position: the pid controller takes PidGains"):
        build("pid", nominal, gains=FlightGains(position=CascGains()))


@pytest.mark.parametrize(
    "kind,gains,match",
    [
        ("casc", {"lamda": 3.0}, r"^gains.lamda: unknown key"),
        ("casc", {"esc_time_constant_s": -0.01}, r"^gains.esc_time_constant_s: must be >= 0"),
        ("casc", {"phi": [0.5, 0.5]}, r"^gains.phi: must be one number or 3 numbers"),
        ("casc", {"K": "big"}, r"^gains.K: must be numbers"),
        ("casc", {"b_inv_bounds_ratio": (1.2, 2.0)}, r"^gains.b_inv_bounds_ratio"),
        ("casc", {"budget_gain": 0.5}, r"^gains.budget_gain: 0 \(constant K\) or >= 1"),
        ("casc", {"D_mps2": -1.0}, r"^gains.D_mps2: must be >= 0"),
        ("casc", {"attitude": {"gain": -1}}, r"^gains.attitude.gain: must be > 0"),
        ("casc", {"attitude": {"foo": 1}}, r"^gains.attitude.foo: unknown key"),
        ("casc", {"acceleration_filter_s": -1}, r"^gains.acceleration_filter_s"),
        ("pid", {"kp": float("nan")}, r"^gains.kp: must be finite"),
        ("pid", {"K": 3.0}, r"^gains.K: unknown key for the pid controller"),
        ("se3", {"attitude": {"lam": 1.0}}, r"^gains.attitude: the se3 controller"),
        ("se3", 3.0, r"^gains: expected"),
    ],
)
def test_bad_gains_are_refused_with_one_line_naming_the_field(nominal, kind, gains, match):
    with pytest.raises(ConfigError, match=match) as info:
        build(kind, nominal, gains=gains)
    assert "\n" not in str(info.value)


def test_a_rate_too_slow_for_the_gains_is_refused(nominal) -> None:
    build("casc", nominal, rate_hz=100.0)
    with pytest.raises(ConfigError, match=r"^rate_hz: 30 Hz is too slow for gains.attitude"):
        build("casc", nominal, rate_hz=30.0)  # the attitude's 18 rad/s pole needs >= 36 Hz
    with pytest.raises(ConfigError, match=r"^rate_hz"):
        build("casc", nominal, rate_hz=-1.0)


def test_unknown_kind_and_output_are_refused(nominal) -> None:
    with pytest.raises(ConfigError, match=r"^kind: unknown controller 'lqr'"):
        make_flight_controller("lqr", nominal)
    with pytest.raises(ConfigError, match=r"^output: unknown actuator mode 'pwm'"):
        make_flight_controller("casc", nominal, output="pwm")


def test_default_gains_resolve_to_the_classes_defaults() -> None:
    g = resolve_gains("casc")
    np.testing.assert_array_equal(g.position.lam, [3.0, 3.0, 3.0])
    assert g.acceleration_filter_s == 0.0


# ---------------------------------------------------------------------------- must show


def fly_wrench_hover(gain: float, seconds: float, give_acceleration: bool) -> tuple:
    """CASC on a rigid body whose wrench actuator makes ``gain`` times the command.

    Physics 1 kHz (semi-implicit Euler), control 500 Hz, the actuator's wrench lags its
    command by 20 ms; nominal inertia 10 % high; no throttle map (wrench user).
    Returns times and position errors (m) of the control samples, and the controller.
    """
    fc = make_flight_controller("casc", WRENCH_NOMINAL, output="wrench")
    hover = np.array([0.3, -0.2, 1.5])
    ref = Reference(hover, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0.4, 0.0)
    p, v, w = hover.copy(), np.zeros(3), np.zeros(3)
    q = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.4)
    thrust, moment = GRAVITY_MPS2, np.zeros(3)  # the actuator's output, at hover
    cmd_T, cmd_M = thrust, moment.copy()
    accel = np.zeros(3)
    dt, tau = 0.001, 0.02
    ts, errs = [], []
    for k in range(round(seconds / dt)):
        t = k * dt
        if k % 2 == 0:
            est = State(p.copy(), v.copy(), q.copy(), w.copy(), accel.copy())
            if not give_acceleration:
                est = State(est.position, est.velocity, est.quat, est.omega)
            cmd = fc.update(t, est, ref)
            cmd_T, cmd_M = cmd.thrust_N, cmd.moment_Nm
            ts.append(t)
            errs.append(np.linalg.norm(p - hover))
        thrust += dt / tau * (gain * cmd_T - thrust)
        moment = moment + dt / tau * (gain * cmd_M - moment)
        accel = rotate(q, np.array([0.0, 0.0, thrust])) / 1.0 - np.array([0, 0, GRAVITY_MPS2])
        w = w + dt * np.linalg.solve(J_TRUE, moment - np.cross(w, J_TRUE @ w))
        q = quat_multiply(q, np.concatenate([[1.0], 0.5 * dt * w]))
        q = q / np.linalg.norm(q)
        v = v + dt * accel
        p = p + dt * v
    return np.array(ts), np.array(errs), fc


@pytest.mark.parametrize("give_acceleration", [True, False])
def test_casc_hovers_within_2cm_after_5s_on_a_wrench_actuator_with_gain_0p8(
    give_acceleration: bool,
) -> None:
    ts, errs, fc = fly_wrench_hover(0.8, 8.0, give_acceleration)
    assert errs[ts >= 5.0].max() < 0.02, errs[ts >= 5.0].max()
    assert errs.max() < fc.bound_m()[2] * 1.01  # and inside the tube all along
    assert fc.thrust_gain_ratio_hat == pytest.approx(0.8, rel=0.02)
