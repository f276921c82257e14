"""Mixer allocation and saturation policy; the attitude loop's double cover."""

import numpy as np
import pytest

from tubefly.control.attitude import attitude_error, attitude_sliding_control
from tubefly.control.mixer import allocation_matrix, mix
from tubefly.rotation import quat_from_axis_angle

A = allocation_matrix(0.125, 0.016)
A_INV = np.linalg.inv(A)
K_HAT = 6.0  # N per unit throttle per rotor


def wrench(throttles: np.ndarray) -> np.ndarray:
    return A @ (throttles * K_HAT)


def test_unsaturated_mix_gives_back_the_wrench() -> None:
    T, M = 12.0, np.array([0.05, -0.08, 0.01])
    np.testing.assert_allclose(wrench(mix(T, M, A_INV, K_HAT)), [T, *M], atol=1e-12)


def test_saturation_keeps_roll_and_pitch_before_collective_and_yaw() -> None:
    # asking for nearly full thrust and a roll moment: collective gives way, roll does not
    T, M = 4 * K_HAT * 0.98, np.array([0.3, 0.0, 0.05])
    thr = mix(T, M, A_INV, K_HAT)
    assert thr.max() <= 1.0 and thr.min() >= 0.0
    got = wrench(thr)
    assert got[1] == pytest.approx(0.3, abs=1e-9)  # roll kept whole
    assert got[0] < T  # collective reduced
    assert abs(got[3]) < 0.05  # yaw gets what is left


def test_nan_input_gives_nan_throttles() -> None:
    assert np.isnan(mix(float("nan"), np.zeros(3), A_INV, K_HAT)).all()


def test_attitude_error_takes_the_short_way_round() -> None:
    q_d = np.array([1.0, 0.0, 0.0, 0.0])
    q = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.2)
    e1, e2 = attitude_error(q, q_d), attitude_error(-q, q_d)
    np.testing.assert_allclose(e1, e2)
    assert e1[0] > 0.0


def test_attitude_moment_is_the_same_for_both_quaternions_of_a_rotation() -> None:
    J = np.diag([0.005, 0.005, 0.009])
    q = quat_from_axis_angle(np.array([0.3, -1.0, 0.2]), 2.5)
    q_d = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.4)
    args = (
        np.array([0.2, -0.1, 0.3]),
        q_d,
        np.zeros(3),
        np.zeros(3),
        J,
        np.array([15.0, 15, 4]),
        np.array([150.0, 150, 16]),
        np.array([5.0, 5, 2]),
    )
    m1, _ = attitude_sliding_control(q, *args)
    m2, _ = attitude_sliding_control(-q, *args)
    np.testing.assert_allclose(m1, m2, atol=1e-12)


def test_attitude_moment_restores_a_small_tilt() -> None:
    J = np.diag([0.005, 0.005, 0.009])
    q = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.1)  # rolled +0.1 rad
    m, s = attitude_sliding_control(
        q,
        np.zeros(3),
        np.array([1.0, 0, 0, 0]),
        np.zeros(3),
        np.zeros(3),
        J,
        np.array([15.0, 15, 4]),
        np.array([150.0, 150, 16]),
        np.array([5.0, 5, 2]),
    )
    assert m[0] < 0.0 and abs(m[1]) < 1e-12 and abs(m[2]) < 1e-12
    assert s[0] == pytest.approx(2 * 15.0 * np.sin(0.05))


def test_attitude_sliding_variable_obeys_its_law_exactly_with_the_true_inertia() -> None:
    """s_a_dot = -K_a sat(s_a / Phi_a) (finite difference of the rigid body, J known).

    Needs the transport term omega_e x R_e^T omega_d of d/dt (R_e^T omega_d).
    """
    from tubefly.rotation import quat_multiply

    rng = np.random.default_rng(5)
    J = np.diag([0.0049, 0.0049, 0.0088])
    lam, gain, phi = np.array([15.0, 15.0, 4.0]), np.array([150.0, 150.0, 16.0]), np.full(3, 5.0)

    def advance(q: np.ndarray, w: np.ndarray, h: float) -> np.ndarray:
        ang = np.linalg.norm(w) * h
        axis = w / np.linalg.norm(w)
        dq = np.concatenate(([np.cos(ang / 2)], np.sin(ang / 2) * axis))
        return quat_multiply(q, dq)

    for _ in range(50):
        q = quat_from_axis_angle(rng.normal(size=3) / 1.0, rng.uniform(0, 0.6))
        q_d = quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, 0.6))
        w, w_d, a_d = rng.normal(0, 2, 3), rng.normal(0, 2, 3), rng.normal(0, 5, 3)
        M, s = attitude_sliding_control(q, w, q_d, w_d, a_d, J, lam, gain, phi)
        w_dot = np.linalg.solve(J, M - np.cross(w, J @ w))
        h = 1e-6
        _, s_next = attitude_sliding_control(
            advance(q, w, h),
            w + h * w_dot,
            advance(q_d, w_d, h),
            w_d + h * a_d,
            a_d,
            J,
            lam,
            gain,
            phi,
        )
        s_dot = (s_next - s) / h
        np.testing.assert_allclose(s_dot, -gain * np.clip(s / phi, -1, 1), atol=2e-3)
