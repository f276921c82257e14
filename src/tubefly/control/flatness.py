"""Desired attitude, body rate and angular acceleration from a desired thrust vector.

Differential flatness of the quadrotor (Mellinger & Kumar, ICRA 2011): the thrust
direction z_d = a / |a| (a: desired specific thrust, m/s^2, W) and the yaw psi fix the
attitude; the jerk and snap of the reference fix its rate and angular acceleration.
The paper (Sec. VI-B) uses "feedforward acceleration and jerk ... to generate a desired
attitude and angular rate", citing [21] for the mapping.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tubefly.rotation import quat_of_rotation


@njit(cache=True)
def desired_axes(
    thrust_accel: np.ndarray, yaw: float
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """The columns x_d, y_d, z_d of R_d (body -> world), z_d along the thrust vector.

    Nine scalars (x_d, then y_d, then z_d). If the thrust vector is (nearly) zero, z_d is
    world up.
    """
    ax, ay, az = thrust_accel[0], thrust_accel[1], thrust_accel[2]
    n = math.sqrt(ax**2 + ay**2 + az**2)
    if n < 1e-6:
        zx, zy, zz = 0.0, 0.0, 1.0
    else:
        zx, zy, zz = ax / n, ay / n, az / n
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    # y_d = z_d x x_c, x_c = (cos yaw, sin yaw, 0)
    yx = zy * 0.0 - zz * sin_yaw
    yy = zz * cos_yaw - zx * 0.0
    yz = zx * sin_yaw - zy * cos_yaw
    ny = math.sqrt(yx**2 + yy**2 + yz**2)
    if ny < 1e-6:  # thrust horizontal along the heading: keep y_d horizontal
        yx, yy, yz = -math.sin(yaw), math.cos(yaw), 0.0
    else:
        yx, yy, yz = yx / ny, yy / ny, yz / ny
    # x_d = y_d x z_d
    xx = yy * zz - yz * zy
    xy = yz * zx - yx * zz
    xz = yx * zy - yy * zx
    return xx, xy, xz, yx, yy, yz, zx, zy, zz


@njit(cache=True)
def flat_attitude_into(
    thrust_accel: np.ndarray,
    thrust_accel_rate: np.ndarray,
    thrust_accel_accel: np.ndarray,
    yaw: float,
    yaw_rate: float,
    q_out: np.ndarray,
    omega_out: np.ndarray,
    alpha_out: np.ndarray,
    work: np.ndarray,
) -> None:
    """:func:`flat_attitude` into (4,), (3,), (3,) arrays; ``work`` (5, 3) scratch.

    No temporaries. The dot products stay numpy's (its BLAS call rounds differently from
    a sum in index order, and the flights keep their bits).
    """
    x_d, y_d, z_d, h_w, h_a = work[0], work[1], work[2], work[3], work[4]
    x_d[0], x_d[1], x_d[2], y_d[0], y_d[1], y_d[2], z_d[0], z_d[1], z_d[2] = desired_axes(
        thrust_accel, yaw
    )
    n = max(math.sqrt(np.dot(thrust_accel, thrust_accel)), 1e-3)
    z_rate = np.dot(z_d, thrust_accel_rate)
    z_acc = np.dot(z_d, thrust_accel_accel)
    for i in range(3):
        h_w[i] = (thrust_accel_rate[i] - z_rate * z_d[i]) / n
        h_a[i] = (thrust_accel_accel[i] - z_acc * z_d[i]) / n
    w_x, w_y = -np.dot(h_w, y_d), np.dot(h_w, x_d)
    damp = 2.0 * z_rate / n
    omega_out[0], omega_out[1], omega_out[2] = w_x, w_y, yaw_rate * z_d[2]
    alpha_out[0] = -np.dot(h_a, y_d) - damp * w_x
    alpha_out[1] = np.dot(h_a, x_d) - damp * w_y
    alpha_out[2] = 0.0
    q_out[0], q_out[1], q_out[2], q_out[3] = quat_of_rotation(
        x_d[0], y_d[0], z_d[0], x_d[1], y_d[1], z_d[1], x_d[2], y_d[2], z_d[2]
    )


@njit(cache=True)
def flat_attitude(
    thrust_accel: np.ndarray,
    thrust_accel_rate: np.ndarray,
    thrust_accel_accel: np.ndarray,
    yaw: float,
    yaw_rate: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q_d, omega_d, alpha_d): desired attitude, body rate (rad/s) and angular accel.

    thrust_accel a (3,) m/s^2, its first and second time derivatives (the reference
    jerk and snap as feedforward), W. omega_d and alpha_d are in the desired body frame.
    h_w = (a_dot - (z_d . a_dot) z_d) / |a|; omega_d = (-h_w . y_d, h_w . x_d, psi_dot z_W . z_d).
    alpha_d keeps the leading terms: (a_ddot projected) / |a| - 2 (z_d . a_dot)/|a| omega.
    """
    q, omega, alpha = np.empty(4), np.empty(3), np.empty(3)
    flat_attitude_into(
        thrust_accel, thrust_accel_rate, thrust_accel_accel, yaw, yaw_rate, q, omega, alpha,
        np.empty((5, 3)),
    )  # fmt: skip
    return q, omega, alpha
