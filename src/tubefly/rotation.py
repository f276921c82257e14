"""Quaternion math: Hamilton convention, scalar first ``[w, x, y, z]``, body -> world.

A quaternion ``q`` rotates a body-frame vector ``v_b`` into the world frame as
``v_w = q (x) [0, v_b] (x) q*`` (paper eq. 18). Angular rates are body-frame.

Hand-written rather than scipy's ``Rotation`` because these run inside numba-compiled
hot loops (plant, controllers), where scipy cannot be called; tests check them against
scipy (which is scalar-last).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product a x b of two 3-vectors (np.cross is slow on tiny arrays in numba)."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=True, inline="always")
def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p (x) q`` of two ``[w, x, y, z]`` quaternions."""
    out = np.empty(4)
    out[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    out[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    out[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    out[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]
    return out


@njit(cache=True, inline="always")
def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse, for a unit quaternion)."""
    out = np.empty(4)
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]
    return out


@njit(cache=True, inline="always")
def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with the same direction as ``q``."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n


@njit(cache=True, inline="always")
def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix R (3, 3) with ``v_world = R @ v_body`` for unit ``q``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


@njit(cache=True)
def quat_of_rotation(
    r00: float,
    r01: float,
    r02: float,
    r10: float,
    r11: float,
    r12: float,
    r20: float,
    r21: float,
    r22: float,
) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), w >= 0, of the rotation matrix [[r00, r01, r02], ...].

    Shepperd's method on scalars (a tuple, no array: the flight controller's hot path).
    """
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w**2 + x**2 + y**2 + z**2)
    return w / n, x / n, y / n, z / n


@njit(cache=True)
def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method)."""
    q = np.empty(4)
    q[0], q[1], q[2], q[3] = quat_of_rotation(
        R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2]
    )
    return q


@njit(cache=True, inline="always")
def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate body vector ``v`` into the world frame (eq. 18), without building R."""
    # v' = v + 2 w (u x v) + 2 u x (u x v), u = vector part of q
    ux, uy, uz, w = q[1], q[2], q[3], q[0]
    tx = 2.0 * (uy * v[2] - uz * v[1])
    ty = 2.0 * (uz * v[0] - ux * v[2])
    tz = 2.0 * (ux * v[1] - uy * v[0])
    out = np.empty(3)
    out[0] = v[0] + w * tx + (uy * tz - uz * ty)
    out[1] = v[1] + w * ty + (uz * tx - ux * tz)
    out[2] = v[2] + w * tz + (ux * ty - uy * tx)
    return out


@njit(cache=True, inline="always")
def rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate world vector ``v`` into the body frame."""
    return rotate(quat_conjugate(q), v)


@njit(cache=True)
def quat_from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` (rad) about unit ``axis``."""
    n = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    h = 0.5 * angle
    s = math.sin(h) / n
    out = np.empty(4)
    out[0] = math.cos(h)
    out[1] = axis[0] * s
    out[2] = axis[1] * s
    out[3] = axis[2] * s
    return out


@njit(cache=True)
def quat_from_yaw(yaw: float) -> np.ndarray:
    """Quaternion of a rotation by ``yaw`` (rad) about world z."""
    out = np.zeros(4)
    out[0] = math.cos(0.5 * yaw)
    out[3] = math.sin(0.5 * yaw)
    return out


@njit(cache=True)
def yaw_of(q: np.ndarray) -> float:
    """Heading (rad) of the body x axis projected on the world x-y plane."""
    return math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))


@njit(cache=True)
def quat_angle(q: np.ndarray) -> float:
    """Rotation angle (rad, in [0, pi]) of unit ``q``, double cover handled."""
    vn = math.sqrt(q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    return 2.0 * math.atan2(vn, abs(q[0]))


def wrap_angle(angle: float) -> float:
    """``angle`` (rad) wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
