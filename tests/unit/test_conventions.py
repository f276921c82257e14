"""Frame, quaternion-order and motor-order conversions: round trips and known answers."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tubefly.control.mixer import allocation_matrix
from tubefly.conventions import (
    PX4_MOTORS,
    ROTORPY_MOTORS,
    ROTORPY_TO_TUBEFLY,
    TUBEFLY_MOTORS,
    TUBEFLY_TO_ROTORPY,
    enu_to_ned,
    flu_to_frd,
    frd_to_flu,
    motor_permutation,
    ned_to_enu,
    quat_enu_flu_to_ned_frd,
    quat_ned_frd_to_enu_flu,
    reorder_motors,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)
from tubefly.params import MOTOR_SPIN
from tubefly.rotation import quat_to_rotmat

RNG = np.random.default_rng(7)
QUATS = RNG.normal(size=(50, 4))
QUATS /= np.linalg.norm(QUATS, axis=1, keepdims=True)
VECS = RNG.normal(size=(50, 3))
P = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])  # ENU -> NED
F = np.diag([1.0, -1, -1])  # FRD -> FLU


def same_rotation(p: np.ndarray, q: np.ndarray) -> bool:
    return bool(np.allclose(p, q, atol=1e-12) or np.allclose(p, -q, atol=1e-12))


def test_scalar_order_known_answer_and_round_trip() -> None:
    np.testing.assert_array_equal(wxyz_to_xyzw([1, 2, 3, 4]), [2, 3, 4, 1])
    np.testing.assert_array_equal(xyzw_to_wxyz([2, 3, 4, 1]), [1, 2, 3, 4])
    np.testing.assert_array_equal(xyzw_to_wxyz(wxyz_to_xyzw(QUATS)), QUATS)


def test_scalar_last_is_scipys_order() -> None:
    for q in QUATS[:10]:
        R = Rotation.from_quat(wxyz_to_xyzw(q)).as_matrix()
        np.testing.assert_allclose(R, quat_to_rotmat(q), atol=1e-12)


def test_world_vectors_enu_ned_known_answer_and_round_trip() -> None:
    np.testing.assert_array_equal(enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(ned_to_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(VECS)), VECS)
    np.testing.assert_allclose(enu_to_ned(VECS), VECS @ P.T)


def test_body_vectors_flu_frd_known_answer_and_round_trip() -> None:
    # body rates (p, q, r) and moments: y and z flip
    np.testing.assert_array_equal(flu_to_frd([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])
    np.testing.assert_array_equal(frd_to_flu(flu_to_frd(VECS)), VECS)


def test_quaternion_known_answer_level_east_is_yaw_90_in_ned() -> None:
    q = quat_enu_flu_to_ned_frd([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-15)
    # a level vehicle facing North in ENU (yaw +90 deg) faces yaw 0 in NED
    north = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(quat_enu_flu_to_ned_frd(north), [1, 0, 0, 0], atol=1e-15)


def test_quaternion_round_trip_and_matrix_form() -> None:
    for q in QUATS:
        q_ned = quat_enu_flu_to_ned_frd(q)
        assert q_ned[0] >= 0.0
        assert same_rotation(quat_ned_frd_to_enu_flu(q_ned), q)
        np.testing.assert_allclose(quat_to_rotmat(q_ned), P @ quat_to_rotmat(q) @ F, atol=1e-12)


def test_converted_pose_maps_converted_vectors() -> None:
    # a body vector in FRD, rotated by the NED attitude, is the converted ENU result
    for q, v_frd in zip(QUATS, VECS, strict=True):
        via_enu = enu_to_ned(quat_to_rotmat(q) @ frd_to_flu(v_frd))
        direct = quat_to_rotmat(quat_enu_flu_to_ned_frd(q)) @ v_frd
        np.testing.assert_allclose(direct, via_enu, atol=1e-12)


def test_stacked_inputs() -> None:
    out = quat_enu_flu_to_ned_frd(QUATS)
    assert out.shape == QUATS.shape
    for q, q_ned in zip(QUATS, out, strict=True):
        np.testing.assert_allclose(quat_enu_flu_to_ned_frd(q), q_ned)


def test_motor_order_known_answers_and_round_trip() -> None:
    np.testing.assert_array_equal(TUBEFLY_TO_ROTORPY, [1, 0, 3, 2])
    np.testing.assert_array_equal(ROTORPY_TO_TUBEFLY, [1, 0, 3, 2])
    np.testing.assert_array_equal(motor_permutation(TUBEFLY_MOTORS, PX4_MOTORS), [0, 2, 1, 3])
    values = np.array([10.0, 11.0, 12.0, 13.0])  # FR, FL, RL, RR
    np.testing.assert_array_equal(values[TUBEFLY_TO_ROTORPY], [11.0, 10.0, 13.0, 12.0])
    for order in (ROTORPY_MOTORS, PX4_MOTORS):
        there = reorder_motors(values, TUBEFLY_MOTORS, order)
        np.testing.assert_array_equal(reorder_motors(there, order, TUBEFLY_MOTORS), values)
    with pytest.raises(ValueError, match="same corners"):
        motor_permutation(TUBEFLY_MOTORS, ("FR", "FR", "RL", "RR"))


def test_rotorpy_allocation_is_tubefly_allocation_in_rotorpy_order() -> None:
    # RotorPy's Hummingbird layout and its allocator, as in rotorpy.vehicles.multirotor:
    # rows [1; (r x z)[0:2]; (k_m / k_eta) * rotor_directions]
    d, kappa = 0.17, 1.36e-07 / 5.57e-06
    rotor_pos = d * np.array([[1, 1, 0], [1, -1, 0], [-1, -1, 0], [-1, 1, 0]]) / np.sqrt(2)
    directions = np.array([1, -1, 1, -1])
    rows_xy = np.cross(rotor_pos, [0.0, 0.0, 1.0])[:, 0:2].T
    f_to_TM = np.vstack([np.ones(4), rows_xy, kappa * directions])
    A = allocation_matrix(d, kappa)  # tubefly order
    np.testing.assert_allclose(A[:, TUBEFLY_TO_ROTORPY], f_to_TM, atol=1e-15)
    np.testing.assert_array_equal(-MOTOR_SPIN[TUBEFLY_TO_ROTORPY], directions)
