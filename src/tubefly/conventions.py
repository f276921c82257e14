"""Frames, quaternion order and motor order: tubefly's conventions and conversions.

tubefly (see :mod:`tubefly.types`):

* world frame W right-handed with z up. With x pointing East it is ENU (x East, y North,
  z Up); tubefly's own scenarios call x "toward the goal", y "left".
* body frame B: x forward, y left, z up along the thrust (FLU).
* quaternions Hamilton, scalar first ``[w, x, y, z]``, rotating B vectors into W
  (``v_W = q (x) v_B (x) q*``); body rates in B.
* motors of the X frame in the order front-right, front-left, rear-left, rear-right
  (:data:`TUBEFLY_MOTORS`), spins +1, -1, +1, -1 (+1: counter-clockwise seen from above,
  see ``tubefly.params.MOTOR_SPIN``).

The aerospace convention many autopilots use (PX4, ArduPilot) is NED world (x North,
y East, z Down) and FRD body (x forward, y right, z down). The maps between the two are
fixed rotations by 180 degrees: ENU <-> NED swaps x and y and negates z
(``P = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]``, about the axis (1, 1, 0)/sqrt 2), FLU <->
FRD negates y and z (about body x). A pose converts as ``R_NED<-FRD = P R_ENU<-FLU F``,
with ``F = diag(1, -1, -1)``; each map is its own inverse.

Every function takes one vector or quaternion, or a stack of them (shape ``(..., 3)``
or ``(..., 4)``), and returns new float64 arrays.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# --------------------------------------------------------------------------------------
# Quaternion component order
# --------------------------------------------------------------------------------------


def wxyz_to_xyzw(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """Scalar-first ``[w, x, y, z]`` (tubefly) -> scalar-last ``[x, y, z, w]``.

    Scalar-last is the order of scipy's ``Rotation.as_quat``, RotorPy, ROS messages'
    field order, Eigen's ``coeffs()`` and Gazebo's.
    """
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def xyzw_to_wxyz(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """Scalar-last ``[x, y, z, w]`` -> scalar-first ``[w, x, y, z]`` (tubefly)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def _quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of scalar-first quaternions, broadcast over leading axes."""
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


# --------------------------------------------------------------------------------------
# ENU / FLU <-> NED / FRD
# --------------------------------------------------------------------------------------

_S = 1.0 / np.sqrt(2.0)
Q_NED_FROM_ENU = np.array([0.0, _S, _S, 0.0])
"""The world change P as a quaternion [w, x, y, z]: 180 degrees about (1, 1, 0)/sqrt 2."""
Q_FLU_FROM_FRD = np.array([0.0, 1.0, 0.0, 0.0])
"""The body change F as a quaternion [w, x, y, z]: 180 degrees about body x."""


def enu_to_ned(v: np.ndarray | Sequence[float]) -> np.ndarray:
    """A world vector (position m, velocity m/s, acceleration m/s^2, force N) ENU -> NED.

    (x_E, y_N, z_U) -> (y_N, x_E, -z_U). Its own inverse: :func:`ned_to_enu` is the same map.
    """
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v: np.ndarray | Sequence[float]) -> np.ndarray:
    """A world vector NED -> ENU: (x_N, y_E, z_D) -> (y_E, x_N, -z_D)."""
    return enu_to_ned(v)


def flu_to_frd(v: np.ndarray | Sequence[float]) -> np.ndarray:
    """A body vector (body rate rad/s, moment N m, force N) FLU -> FRD: (x, -y, -z).

    Body rates: (p, q, r)_FLU -> (p, -q, -r)_FRD. A thrust T along +z FLU is -T along
    z FRD (PX4's thrust setpoint is negative up). Its own inverse.
    """
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def frd_to_flu(v: np.ndarray | Sequence[float]) -> np.ndarray:
    """A body vector FRD -> FLU: (x, -y, -z)."""
    return flu_to_frd(v)


def quat_enu_flu_to_ned_frd(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """Attitude FLU -> ENU (tubefly) to FRD -> NED, both scalar first ``[w, x, y, z]``.

    ``q_NED<-FRD = p (x) q_ENU<-FLU (x) f`` with p, f the world and body changes;
    returned with w >= 0 (the same rotation; the double cover is resolved that way).
    A level vehicle facing East, ``[1, 0, 0, 0]`` here, faces yaw +90 degrees in NED:
    ``[cos 45, 0, 0, sin 45]``.
    """
    q = np.asarray(q, dtype=np.float64)
    out = _quat_multiply(_quat_multiply(Q_NED_FROM_ENU, q), Q_FLU_FROM_FRD)
    return np.where(out[..., 0:1] < 0.0, -out, out)


def quat_ned_frd_to_enu_flu(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """Attitude FRD -> NED to FLU -> ENU (tubefly), scalar first; w >= 0.

    The inverse of :func:`quat_enu_flu_to_ned_frd` (the same formula: p and f are their
    own inverses up to sign).
    """
    return quat_enu_flu_to_ned_frd(q)


# --------------------------------------------------------------------------------------
# Motor order
# --------------------------------------------------------------------------------------

TUBEFLY_MOTORS = ("FR", "FL", "RL", "RR")
"""tubefly's motor order: front-right, front-left, rear-left, rear-right."""
ROTORPY_MOTORS = ("FL", "FR", "RR", "RL")
"""RotorPy's rotor order (``quad_params['rotor_pos']`` r1..r4 of its X quadrotors:
r1 at (+x, +y) front-left, r2 (+x, -y) front-right, r3 (-x, -y) rear-right, r4 (-x, +y)
rear-left; its ``rotor_directions`` (1, -1, 1, -1) are tubefly's spins in that order,
negated, as RotorPy signs the reaction torque)."""

PX4_MOTORS = ("FR", "RL", "FL", "RR")
"""PX4's quad X motor numbering 1..4 (as RotorPy's ``px4_sihsim_quadx_params`` places its
rotors: (+x, -y), (-x, +y), (+x, +y), (-x, -y), spins matching tubefly's)."""


def motor_permutation(source: Sequence[str], target: Sequence[str]) -> np.ndarray:
    """Indices ``idx`` with ``values_target = values_source[..., idx]``.

    ``source`` and ``target`` name the same four corners ("FR", "FL", "RL", "RR") in
    their orders, e.g. ``motor_permutation(TUBEFLY_MOTORS, ROTORPY_MOTORS)``.
    """
    src, dst = [s.upper() for s in source], [s.upper() for s in target]
    if sorted(src) != sorted(dst) or len(set(src)) != len(src):
        raise ValueError(f"motor orders must name the same corners once each ({source}, {target})")
    return np.array([src.index(name) for name in dst])


TUBEFLY_TO_ROTORPY = motor_permutation(TUBEFLY_MOTORS, ROTORPY_MOTORS)
"""``rotorpy_values = tubefly_values[..., TUBEFLY_TO_ROTORPY]`` (it is [1, 0, 3, 2])."""
ROTORPY_TO_TUBEFLY = motor_permutation(ROTORPY_MOTORS, TUBEFLY_MOTORS)
"""``tubefly_values = rotorpy_values[..., ROTORPY_TO_TUBEFLY]`` (also [1, 0, 3, 2])."""


def reorder_motors(
    values: np.ndarray | Sequence[float], source: Sequence[str], target: Sequence[str]
) -> np.ndarray:
    """Per-motor values (..., 4) from the order ``source`` to the order ``target``."""
    return np.asarray(values, dtype=np.float64)[..., motor_permutation(source, target)]
