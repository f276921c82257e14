"""Quaternion-based sliding attitude controller (the paper's inner loop, Sec. VI-B).

Error quaternion q_e = q_d* (x) q (from desired to actual body frame), taken with
q_e,w >= 0 so the shorter of the two rotations of the double cover is corrected.
Sliding variable (not in paper, the attitude analogue of (3)):
    s_a = omega_e + 2 Lambda_a q_e,v,    omega_e = omega - R(q_e)^T omega_d.
Control (analogue of (5), with the nominal inertia J_bar):
    M = omega x J_bar omega + J_bar (R(q_e)^T alpha_d - omega_e x R(q_e)^T omega_d
        - 2 Lambda_a q_e,v_dot - K_a sat(s_a / Phi_a)),
    q_e,v_dot = 1/2 (q_e,w I + [q_e,v x]) omega_e,
where d/dt (R(q_e)^T omega_d) = R(q_e)^T alpha_d - omega_e x R(q_e)^T omega_d (with
R(q_e) = R_d^T R, d/dt R(q_e)^T = -[omega x] R(q_e)^T + R(q_e)^T [omega_d x]), so that
with the true inertia s_a_dot = -K_a sat(s_a / Phi_a) exactly.
Inside the boundary layer s_a_dot = -(K_a/Phi_a) s_a, so for small errors each axis obeys
theta'' + (Lambda + K/Phi) theta' + Lambda K/Phi theta = 0: poles at -Lambda and -K/Phi.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tubefly.rotation import quat_conjugate, quat_multiply, quat_to_rotmat


@njit(cache=True)
def attitude_error(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """q_e = q_d* (x) q with w >= 0 (double cover handled)."""
    q_e = quat_multiply(quat_conjugate(q_d), q)
    if q_e[0] < 0.0:
        q_e = -q_e
    return q_e


@njit(cache=True)
def attitude_sliding_control(
    q: np.ndarray,
    omega: np.ndarray,
    q_d: np.ndarray,
    omega_d: np.ndarray,
    alpha_d: np.ndarray,
    inertia: np.ndarray,
    lam: np.ndarray,
    gain: np.ndarray,
    phi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Body moment M (3,) N m and the sliding variable s_a (3,) rad/s.

    omega_d, alpha_d are in the desired body frame; lam (Lambda_a, 1/s), gain (K_a,
    rad/s^2) and phi (Phi_a, rad/s) are per body axis.
    """
    q_e = attitude_error(q, q_d)
    Re_T = quat_to_rotmat(q_e).T
    w_d = Re_T @ omega_d
    w_e = omega - w_d
    qv = q_e[1:4]
    s = w_e + 2.0 * lam * qv
    qv_dot = 0.5 * (
        q_e[0] * w_e
        + np.array(
            [
                qv[1] * w_e[2] - qv[2] * w_e[1],
                qv[2] * w_e[0] - qv[0] * w_e[2],
                qv[0] * w_e[1] - qv[1] * w_e[0],
            ]
        )
    )
    sat = np.minimum(np.maximum(s / phi, -1.0), 1.0)
    # d/dt (R_e^T omega_d) = R_e^T alpha_d - omega_e x (R_e^T omega_d)
    transport = np.array(
        [
            w_e[1] * w_d[2] - w_e[2] * w_d[1],
            w_e[2] * w_d[0] - w_e[0] * w_d[2],
            w_e[0] * w_d[1] - w_e[1] * w_d[0],
        ]
    )
    ang_acc = Re_T @ alpha_d - transport - 2.0 * lam * qv_dot - gain * sat
    Jw = inertia @ omega
    gyro = np.array(
        [
            omega[1] * Jw[2] - omega[2] * Jw[1],
            omega[2] * Jw[0] - omega[0] * Jw[2],
            omega[0] * Jw[1] - omega[1] * Jw[0],
        ]
    )
    return gyro + inertia @ ang_acc, s
