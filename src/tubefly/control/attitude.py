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

from tubefly.rotation import quat_conjugate, quat_multiply


@njit(cache=True)
def attitude_error(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """q_e = q_d* (x) q with w >= 0 (double cover handled)."""
    q_e = quat_multiply(quat_conjugate(q_d), q)
    if q_e[0] < 0.0:
        q_e = -q_e
    return q_e


@njit(cache=True)
def attitude_sliding_control_into(
    q: np.ndarray,
    omega: np.ndarray,
    q_d: np.ndarray,
    omega_d: np.ndarray,
    alpha_d: np.ndarray,
    inertia: np.ndarray,
    lam: np.ndarray,
    gain: np.ndarray,
    phi: np.ndarray,
    moment_out: np.ndarray,
    s_out: np.ndarray,
    work: np.ndarray,
) -> None:
    """:func:`attitude_sliding_control` into (3,) arrays; ``work`` (8, 3) scratch.

    No temporaries. The matrix products stay numpy's (its BLAS call rounds differently
    from a sum in index order, and the flights keep their bits).
    """
    # q_e = q_d* (x) q, w >= 0
    pw, px, py, pz = q_d[0], -q_d[1], -q_d[2], -q_d[3]
    ew = pw * q[0] - px * q[1] - py * q[2] - pz * q[3]
    ex = pw * q[1] + px * q[0] + py * q[3] - pz * q[2]
    ey = pw * q[2] - px * q[3] + py * q[0] + pz * q[1]
    ez = pw * q[3] + px * q[2] - py * q[1] + pz * q[0]
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    R_e = work[0:3]  # quat_to_rotmat(q_e)
    R_e[0, 0] = 1.0 - 2.0 * (ey * ey + ez * ez)
    R_e[0, 1] = 2.0 * (ex * ey - ew * ez)
    R_e[0, 2] = 2.0 * (ex * ez + ew * ey)
    R_e[1, 0] = 2.0 * (ex * ey + ew * ez)
    R_e[1, 1] = 1.0 - 2.0 * (ex * ex + ez * ez)
    R_e[1, 2] = 2.0 * (ey * ez - ew * ex)
    R_e[2, 0] = 2.0 * (ex * ez - ew * ey)
    R_e[2, 1] = 2.0 * (ey * ez + ew * ex)
    R_e[2, 2] = 1.0 - 2.0 * (ex * ex + ey * ey)
    w_d, a_d, j_w, ang_acc, j_acc = work[3], work[4], work[5], work[6], work[7]
    np.dot(R_e.T, omega_d, w_d)
    np.dot(R_e.T, alpha_d, a_d)
    np.dot(inertia, omega, j_w)
    qv = (ex, ey, ez)
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        w_e = omega[i] - w_d[i]
        w_ej, w_ek = omega[j] - w_d[j], omega[k] - w_d[k]
        s = w_e + 2.0 * lam[i] * qv[i]
        qv_dot = 0.5 * (ew * w_e + (qv[j] * w_ek - qv[k] * w_ej))
        sat = np.minimum(np.maximum(s / phi[i], -1.0), 1.0)
        # d/dt (R_e^T omega_d) = R_e^T alpha_d - omega_e x (R_e^T omega_d)
        transport = w_ej * w_d[k] - w_ek * w_d[j]
        ang_acc[i] = a_d[i] - transport - 2.0 * lam[i] * qv_dot - gain[i] * sat
        s_out[i] = s
    np.dot(inertia, ang_acc, j_acc)
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        moment_out[i] = (omega[j] * j_w[k] - omega[k] * j_w[j]) + j_acc[i]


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
    rad/s^2) and phi (Phi_a, rad/s) are per body axis. M = omega x J omega + J a with
    a = R_e^T alpha_d - omega_e x (R_e^T omega_d) - 2 Lambda_a qv_dot - K_a sat(s_a / Phi_a)
    and s_a = omega_e + 2 Lambda_a q_v, q_e = q_d* (x) q.
    """
    moment, s = np.empty(3), np.empty(3)
    attitude_sliding_control_into(
        q, omega, q_d, omega_d, alpha_d, inertia, lam, gain, phi, moment, s, np.empty((8, 3))
    )
    return moment, s
