"""The flight controller's, observer's and plant's steps against the array code they replaced.

The functions ``*_arrays`` are those steps as they were before they wrote into their
outputs without temporaries (``flat_attitude``, ``attitude_sliding_control``, ``mix``,
``commanded_wrench``, ``rotmat_to_quat``, the ESKF prediction and the RK4 step). The
new code must give the same bits on random inputs, saturated mixers and degenerate
attitudes included: the flights' logs depend on every one of them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from tubefly.control.attitude import attitude_error, attitude_sliding_control
from tubefly.control.flatness import flat_attitude
from tubefly.control.mixer import allocation_matrix, commanded_wrench, mix
from tubefly.dynamics.plant import (
    N_SCALARS,
    P_EFF,
    P_IDLE,
    P_KAPPA,
    P_KF,
    P_MASS,
    P_TAU,
    P_WMAX,
    rk4_step,
)
from tubefly.estimation.eskf import propagate, propagate_covariance, quat_exp
from tubefly.params import MOTOR_SPIN, motor_positions_m
from tubefly.rotation import (
    cross3,
    quat_multiply,
    quat_to_rotmat,
    rotmat_to_quat,
)
from tubefly.types import GRAVITY_MPS2

# ------------------------------------------------------------- the replaced code


@njit(cache=True)
def desired_rotation_arrays(thrust_accel: np.ndarray, yaw: float) -> np.ndarray:
    """R_d = [x_d y_d z_d] (3, 3), body -> world, with z_d along the thrust vector.

    If the thrust vector is (nearly) zero, z_d is world up.
    """
    n = math.sqrt(thrust_accel[0] ** 2 + thrust_accel[1] ** 2 + thrust_accel[2] ** 2)
    z_d = np.array([0.0, 0.0, 1.0]) if n < 1e-6 else thrust_accel / n
    x_c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y_d = cross3(z_d, x_c)
    ny = math.sqrt(y_d[0] ** 2 + y_d[1] ** 2 + y_d[2] ** 2)
    if ny < 1e-6:  # thrust horizontal along the heading: keep y_d horizontal
        y_d = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    else:
        y_d = y_d / ny
    x_d = cross3(y_d, z_d)
    R = np.empty((3, 3))
    R[:, 0] = x_d
    R[:, 1] = y_d
    R[:, 2] = z_d
    return R


@njit(cache=True)
def flat_attitude_arrays(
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
    R = desired_rotation_arrays(thrust_accel, yaw)
    x_d, y_d, z_d = R[:, 0].copy(), R[:, 1].copy(), R[:, 2].copy()
    n = max(math.sqrt(np.dot(thrust_accel, thrust_accel)), 1e-3)
    h_w = (thrust_accel_rate - np.dot(z_d, thrust_accel_rate) * z_d) / n
    omega = np.array([-np.dot(h_w, y_d), np.dot(h_w, x_d), yaw_rate * z_d[2]])
    h_a = (thrust_accel_accel - np.dot(z_d, thrust_accel_accel) * z_d) / n
    damp = 2.0 * np.dot(z_d, thrust_accel_rate) / n
    alpha = np.array([-np.dot(h_a, y_d) - damp * omega[0], np.dot(h_a, x_d) - damp * omega[1], 0.0])
    return rotmat_to_quat_arrays(R), omega, alpha


@njit(cache=True)
def attitude_sliding_control_arrays(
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


@njit(cache=True)
def mix_arrays(
    thrust_N: float,
    moment_Nm: np.ndarray,
    alloc_inv: np.ndarray,
    k_hat: float,
    u_max: float = 1.0,
) -> np.ndarray:
    """Throttles (4,) in [0, u_max] for a collective thrust (N) and body moment (N m).

    k_hat: N per unit throttle per rotor (the estimated map); u_max: the largest
    command (1 for throttles; may be ``inf``: then only the rotor forces' sign limits).
    """
    if not (np.isfinite(thrust_N) and np.all(np.isfinite(moment_Nm)) and np.isfinite(k_hat)):
        return np.full(4, np.nan)  # let the loop see the failure, never hide it
    f_max = k_hat * u_max  # force at full throttle under the estimated linear map
    f_rp = alloc_inv[:, 1] * moment_Nm[0] + alloc_inv[:, 2] * moment_Nm[1]
    f_yaw = alloc_inv[:, 3] * moment_Nm[2]
    spread = f_rp.max() - f_rp.min()
    if spread > f_max:
        f_rp = f_rp * (f_max / spread)
        f_yaw = f_yaw * 0.0
    lo = -f_rp.min()
    hi = f_max - f_rp.max()
    per_motor = min(max(0.25 * thrust_N, lo), hi)  # X frame: T shared equally
    base = per_motor + f_rp
    scale = 1.0
    for i in range(4):
        if f_yaw[i] > 0.0:
            room = f_max - base[i]
            if f_yaw[i] * scale > room:
                scale = max(room, 0.0) / f_yaw[i]
        elif f_yaw[i] < 0.0:
            room = base[i]
            if -f_yaw[i] * scale > room:
                scale = max(room, 0.0) / -f_yaw[i]
    forces = base + scale * f_yaw
    throttles = forces / k_hat
    for i in range(4):
        if throttles[i] < 0.0:
            throttles[i] = 0.0
        elif throttles[i] > u_max:
            throttles[i] = u_max
    return throttles


@njit(cache=True)
def commanded_wrench_arrays(
    u: np.ndarray, k_nominal: float, alloc: np.ndarray
) -> tuple[np.ndarray, float, np.ndarray]:
    """(rotor forces (4,) N, thrust N, moment (3,) N m) that the commands u (4,) ask for.

    Under the nominal linear map ``F = k_nominal * u``; ``alloc`` is
    :func:`allocation_matrix`. NaN commands give NaN.
    """
    forces = k_nominal * u
    wrench = alloc @ forces
    return forces, wrench[0], wrench[1:].copy()


@njit(cache=True)
def rotmat_to_quat_arrays(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method)."""
    q = np.empty(4)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q[0] = 0.25 * s
        q[1] = (R[2, 1] - R[1, 2]) / s
        q[2] = (R[0, 2] - R[2, 0]) / s
        q[3] = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q[0] = (R[2, 1] - R[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (R[0, 1] + R[1, 0]) / s
        q[3] = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q[0] = (R[0, 2] - R[2, 0]) / s
        q[1] = (R[0, 1] + R[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q[0] = (R[1, 0] - R[0, 1]) / s
        q[1] = (R[0, 2] + R[2, 0]) / s
        q[2] = (R[1, 2] + R[2, 1]) / s
        q[3] = 0.25 * s
    if q[0] < 0.0:
        q = -q
    return q / math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)


@njit(cache=True)
def quat_exp_arrays(rv: np.ndarray) -> np.ndarray:
    """Exp map: unit quaternion of rotation vector ``rv`` (rad), [S] Sec. 2 (Exp)."""
    angle = math.sqrt(rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2])
    out = np.empty(4)
    if angle < 1e-9:
        # second-order series, renormalised
        out[0] = 1.0
        out[1] = 0.5 * rv[0]
        out[2] = 0.5 * rv[1]
        out[3] = 0.5 * rv[2]
        n = math.sqrt(1.0 + 0.25 * angle * angle)
        for i in range(4):
            out[i] /= n
        return out
    s = math.sin(0.5 * angle) / angle
    out[0] = math.cos(0.5 * angle)
    out[1] = rv[0] * s
    out[2] = rv[1] * s
    out[3] = rv[2] * s
    return out


@njit(cache=True)
def propagate_arrays(
    x: np.ndarray,
    P: np.ndarray,
    u0: np.ndarray,
    u1: np.ndarray,
    dt: float,
    psd: np.ndarray,
    x_out: np.ndarray,
    P_out: np.ndarray,
) -> None:
    """One ESKF prediction from IMU sample u0 (at t) to u1 (at t + dt), [S] Sec. 5.

    x (16,) nominal state and P (15, 15) error covariance at t; u0, u1 (6,) raw IMU
    samples [gyro rad/s B, specific force m/s^2 B]; dt s; psd (4,) continuous noise
    densities squared [N_a^2 (m/s^2)^2/Hz, N_g^2 (rad/s)^2/Hz, N_bg^2, N_ba^2].
    Writes the state and covariance at t + dt into x_out, P_out (must not alias x, P).
    """
    bgx, bgy, bgz = x[10], x[11], x[12]
    bax, bay, baz = x[13], x[14], x[15]
    # mid-point bias-corrected rate, attitude by the exact exponential of it
    wv = np.empty(3)
    wv[0] = (0.5 * (u0[0] + u1[0]) - bgx) * dt
    wv[1] = (0.5 * (u0[1] + u1[1]) - bgy) * dt
    wv[2] = (0.5 * (u0[2] + u1[2]) - bgz) * dt
    dq = quat_exp_arrays(wv)
    q0 = x[6:10]
    q1 = quat_multiply(q0, dq)
    qn = math.sqrt(q1[0] ** 2 + q1[1] ** 2 + q1[2] ** 2 + q1[3] ** 2)
    R0 = quat_to_rotmat(q0)
    R1 = quat_to_rotmat(q1 / qn)
    f0x, f0y, f0z = u0[3] - bax, u0[4] - bay, u0[5] - baz
    f1x, f1y, f1z = u1[3] - bax, u1[4] - bay, u1[5] - baz
    a0 = np.empty(3)
    a1 = np.empty(3)
    for i in range(3):
        a0[i] = R0[i, 0] * f0x + R0[i, 1] * f0y + R0[i, 2] * f0z
        a1[i] = R1[i, 0] * f1x + R1[i, 1] * f1y + R1[i, 2] * f1z
    a0[2] -= GRAVITY_MPS2
    a1[2] -= GRAVITY_MPS2
    h = dt * dt / 6.0
    for i in range(3):
        x_out[i] = x[i] + x[3 + i] * dt + h * (2.0 * a0[i] + a1[i])
        x_out[3 + i] = x[3 + i] + 0.5 * dt * (a0[i] + a1[i])
    for i in range(4):
        x_out[6 + i] = q1[i] / qn
    for i in range(10, 16):
        x_out[i] = x[i]
    # Jacobian blocks: F_vtheta = -R [f x] dt, F_vba = -R dt, F_thetatheta = R(dq)^T
    fx = 0.5 * (f0x + f1x)
    fy = 0.5 * (f0y + f1y)
    fz = 0.5 * (f0z + f1z)
    A_vt = np.empty((3, 3))
    A_vb = np.empty((3, 3))
    for i in range(3):
        # row i of R [f x]: [R_i1 fz - R_i2 fy, R_i2 fx - R_i0 fz, R_i0 fy - R_i1 fx]
        A_vt[i, 0] = -dt * (R0[i, 1] * fz - R0[i, 2] * fy)
        A_vt[i, 1] = -dt * (R0[i, 2] * fx - R0[i, 0] * fz)
        A_vt[i, 2] = -dt * (R0[i, 0] * fy - R0[i, 1] * fx)
        for k in range(3):
            A_vb[i, k] = -dt * R0[i, k]
    Rd = quat_to_rotmat(dq)
    Th = Rd.T.copy()
    q_diag = np.zeros(15)
    for i in range(3):
        q_diag[3 + i] = psd[0] * dt
        q_diag[6 + i] = psd[1] * dt
        q_diag[9 + i] = psd[2] * dt
        q_diag[12 + i] = psd[3] * dt
    propagate_covariance(P, A_vt, A_vb, Th, dt, q_diag, P_out)


@njit(cache=True, inline="always")
def derivative_into_arrays(
    x: np.ndarray,
    throttle: np.ndarray,
    disturbance: np.ndarray,
    scalars: np.ndarray,
    inertia: np.ndarray,
    inertia_inv: np.ndarray,
    drag: np.ndarray,
    motor_xy: np.ndarray,
    spin: np.ndarray,
    dx: np.ndarray,
) -> None:
    """Write the time derivative of the 17-state into dx, eqs. (17)-(21), throttle held.

    Written with scalars only (no temporaries): this is the innermost loop.
    """
    mass = scalars[P_MASS]
    k_f = scalars[P_KF]
    kappa = scalars[P_KAPPA]
    w_max = scalars[P_WMAX]
    idle = scalars[P_IDLE]
    tau = scalars[P_TAU]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    vx, vy, vz = x[3], x[4], x[5]
    wx, wy, wz = x[10], x[11], x[12]
    thrust = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(4):
        f = k_f * scalars[P_EFF + i] * x[13 + i] * x[13 + i]  # eq. (21), truth: k_f w_i^2
        thrust += f
        mx += motor_xy[i, 1] * f
        my -= motor_xy[i, 0] * f
        mz -= spin[i] * kappa * f
    # (17)-(18): r_ddot = (1/m) q (x) [0, 0, T] (x) q* - c |r_dot| r_dot - g + d
    a_t = thrust / mass
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    dx[0] = vx
    dx[1] = vy
    dx[2] = vz
    dx[3] = a_t * 2.0 * (qx * qz + qw * qy) - drag[0] * speed * vx + disturbance[0]
    dx[4] = a_t * 2.0 * (qy * qz - qw * qx) - drag[1] * speed * vy + disturbance[1]
    dx[5] = (
        a_t * (1.0 - 2.0 * (qx * qx + qy * qy))
        - drag[2] * speed * vz
        + disturbance[2]
        - GRAVITY_MPS2
    )
    # (20): q_dot = 1/2 q (x) [0, omega]
    dx[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dx[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    dx[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    # (19): omega_dot = J^-1 (M - omega x J omega)
    jx = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
    jy = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
    jz = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
    tx = mx - (wy * jz - wz * jy)
    ty = my - (wz * jx - wx * jz)
    tz = mz - (wx * jy - wy * jx)
    for i in range(3):
        dx[10 + i] = inertia_inv[i, 0] * tx + inertia_inv[i, 1] * ty + inertia_inv[i, 2] * tz
    # ESC: first-order lag of rotor speed toward its affine-in-throttle set point
    for i in range(4):
        u = throttle[i]
        if u < 0.0:  # saturation at 0 and 1 (a NaN passes through, to be caught)
            u = 0.0
        elif u > 1.0:
            u = 1.0
        dx[13 + i] = (w_max * (idle + (1.0 - idle) * u) - x[13 + i]) / tau


@njit(cache=True)
def on_ground_arrays(x: np.ndarray, dx: np.ndarray) -> bool:
    """Resting on the ground: at z <= 0 and not accelerating or moving upward."""
    return x[2] <= 0.0 and dx[5] <= 0.0 and x[5] <= 0.0


@njit(cache=True)
def rk4_step_arrays(
    x: np.ndarray,
    throttle: np.ndarray,
    disturbance: np.ndarray,
    dt: float,
    scalars: np.ndarray,
    inertia: np.ndarray,
    inertia_inv: np.ndarray,
    drag: np.ndarray,
    motor_xy: np.ndarray,
    spin: np.ndarray,
    work: np.ndarray,
    accel: np.ndarray,
) -> None:
    """Advance x in place by one RK4 step of length dt; write the start acceleration.

    Throttle and disturbance are held over the step (zero-order hold). The quaternion is
    renormalised. Ground contact: a vehicle that would sink below z = 0 is put back on
    it with zero velocity and rate (static friction); the acceleration written to
    ``accel`` (m/s^2, W, at the start of the step) is then zero, so the IMU reads the
    ground's reaction. ``work`` is a (5, 17) scratch array.
    """
    n = x.shape[0]
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    p, J, J_inv, c = scalars, inertia, inertia_inv, drag
    derivative_into_arrays(x, throttle, disturbance, p, J, J_inv, c, motor_xy, spin, k1)
    for i in range(n):
        xs[i] = x[i] + 0.5 * dt * k1[i]
    derivative_into_arrays(xs, throttle, disturbance, p, J, J_inv, c, motor_xy, spin, k2)
    for i in range(n):
        xs[i] = x[i] + 0.5 * dt * k2[i]
    derivative_into_arrays(xs, throttle, disturbance, p, J, J_inv, c, motor_xy, spin, k3)
    for i in range(n):
        xs[i] = x[i] + dt * k3[i]
    derivative_into_arrays(xs, throttle, disturbance, p, J, J_inv, c, motor_xy, spin, k4)
    grounded = on_ground_arrays(x, k1)
    for i in range(3):
        accel[i] = 0.0 if grounded else k1[3 + i]
    for i in range(n):
        x[i] += (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    qn = math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
    for i in range(6, 10):
        x[i] /= qn
    if x[2] < 0.0:
        x[2] = 0.0
        for i in (3, 4, 5, 10, 11, 12):
            x[i] = 0.0


# ------------------------------------------------------------------- the tests


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _same(a: np.ndarray | float, b: np.ndarray | float) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


@pytest.mark.parametrize("seed", range(3))
def test_flatness_and_attitude_loop_are_the_array_code(seed: int) -> None:
    rng = np.random.default_rng(seed)
    inertia = np.diag([0.0023, 0.0024, 0.004]) + 1e-5 * rng.normal(size=(3, 3))
    lam, gain, phi = np.array([15.0, 15.0, 8.0]), np.array([90.0, 90.0, 30.0]), np.ones(3)
    for trial in range(400):
        scale = 10.0 ** rng.uniform(-7, 1.3)  # down to nearly zero thrust (world up)
        a = scale * rng.normal(size=3)
        if trial % 7 == 0:  # thrust along the heading: the horizontal y_d branch
            a = np.array([math.cos(0.3), math.sin(0.3), 0.0]) * rng.uniform(1e-3, 20.0)
        a_dot, a_ddot = rng.normal(size=3), rng.normal(size=3)
        yaw, yaw_rate = rng.uniform(-4.0, 4.0), rng.normal()
        want = flat_attitude_arrays(a, a_dot, a_ddot, yaw if trial % 7 else 0.3, yaw_rate)
        got = flat_attitude(a, a_dot, a_ddot, yaw if trial % 7 else 0.3, yaw_rate)
        assert all(_same(w, g) for w, g in zip(want, got, strict=True)), trial
        q = _unit(rng.normal(size=4))
        q_d = -q if trial % 5 == 0 else _unit(rng.normal(size=4))  # the double cover
        omega, w_d, alpha_d = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        args = (q, omega, q_d, w_d, alpha_d, inertia, lam, gain, phi)
        want = attitude_sliding_control_arrays(*args)
        got = attitude_sliding_control(*args)
        assert all(_same(w, g) for w, g in zip(want, got, strict=True)), trial


@pytest.mark.parametrize("u_max", [1.0, math.inf])
def test_mixer_and_wrench_are_the_array_code(u_max: float) -> None:
    rng = np.random.default_rng(11)
    alloc = allocation_matrix(0.17, 0.016)
    alloc_inv = np.linalg.inv(alloc)
    k_hat = 3.4
    for trial in range(2000):
        thrust = rng.uniform(-5.0, 25.0)
        # small moments, moments whose roll/pitch spread exceeds F_max, yaw that saturates
        moment = rng.normal(size=3) * 10.0 ** rng.uniform(-3, 0.5)
        if trial % 50 == 0:
            moment[rng.integers(3)] = np.nan
        want = mix_arrays(thrust, moment, alloc_inv, k_hat, u_max)
        got = mix(thrust, moment, alloc_inv, k_hat, u_max)
        assert _same(want, got), (trial, want, got)
        want_w = commanded_wrench_arrays(want, 3.1, alloc)
        got_w = commanded_wrench(got, 3.1, alloc)
        assert all(_same(w, g) for w, g in zip(want_w, got_w, strict=True)), trial


def test_rotmat_to_quat_is_the_array_code() -> None:
    rng = np.random.default_rng(5)
    for trial in range(2000):
        q = _unit(rng.normal(size=4))
        if trial % 4 == 1:  # each branch of Shepperd's method: near 180 deg about an axis
            q = _unit(np.r_[1e-3 * rng.normal(), np.eye(3)[trial % 3] + 1e-2 * rng.normal(size=3)])
        R = quat_to_rotmat(q)
        assert _same(rotmat_to_quat_arrays(R), rotmat_to_quat(R)), trial


def test_eskf_prediction_is_the_array_code() -> None:
    rng = np.random.default_rng(9)
    psd = np.array([4e-4, 3e-5, 1e-9, 4e-8])
    for trial in range(300):
        x = np.r_[rng.normal(size=6), _unit(rng.normal(size=4)), 1e-2 * rng.normal(size=6)]
        A = rng.normal(size=(15, 15))
        P = A @ A.T * 1e-3
        u0 = np.r_[rng.normal(size=3), rng.normal(size=3) + np.array([0.0, 0.0, GRAVITY_MPS2])]
        u1 = u0 + 1e-2 * rng.normal(size=6)
        if trial % 10 == 0:  # below the exponential's series threshold
            u1[0:3] = u0[0:3] = x[10:13]
        dt = 0.002
        want = np.empty(16), np.empty((15, 15))
        got = np.empty(16), np.empty((15, 15))
        propagate_arrays(x, P, u0, u1, dt, psd, *want)
        propagate(x, P, u0, u1, dt, psd, *got)
        assert _same(want[0], got[0]) and _same(want[1], got[1]), trial
        rv = 10.0 ** rng.uniform(-12, 0) * rng.normal(size=3)
        assert _same(quat_exp_arrays(rv), quat_exp(rv)), trial


def test_rk4_step_is_the_array_code() -> None:
    rng = np.random.default_rng(2)
    scalars = np.zeros(N_SCALARS)
    scalars[[P_MASS, P_KF, P_KAPPA, P_WMAX, P_IDLE, P_TAU]] = 0.75, 6e-6, 0.016, 1100, 0.05, 0.03
    inertia = np.diag([0.0023, 0.0024, 0.004])
    args = (inertia, np.linalg.inv(inertia), np.array([0.1, 0.1, 0.2]), motor_positions_m(0.17))
    args = (*args, MOTOR_SPIN.astype(float))
    for trial in range(500):
        scalars[P_EFF : P_EFF + 4] = rng.uniform(0.5, 1.0, size=4)
        x = np.r_[rng.normal(size=6), _unit(rng.normal(size=4)), rng.normal(size=3)]
        x = np.r_[x, rng.uniform(0.0, 1100.0, size=4)]
        if trial % 5 == 0:  # on the ground, sinking
            x[2], x[5] = 0.0, -0.5
        throttle = rng.uniform(-0.2, 1.2, size=4)  # saturated at both ends too
        d = rng.normal(size=3)
        want_x, got_x = x.copy(), x.copy()
        want_a, got_a = np.empty(3), np.empty(3)
        rk4_step_arrays(want_x, throttle, d, 1e-3, scalars, *args, np.empty((5, 17)), want_a)
        rk4_step(got_x, throttle, d, 1e-3, scalars, *args, np.empty((5, 17)), got_a)
        assert _same(want_x, got_x) and _same(want_a, got_a), trial
