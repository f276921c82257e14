"""The error-state Kalman filter's compiled kernels, over flat arrays only.

State layout, quaternion exponential and logarithm, propagation of the nominal state and
its covariance, and the pose correction (gate, update, reset). The filter that owns the
buffers and the replay of late poses is :class:`~tubefly.estimation.observer.ErrorStateObserver`;
the derivation is in ``docs/observer.md`` (Sola 2017).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tubefly.arrays import copy_into
from tubefly.rotation import (
    quat_conjugate,
    quat_multiply,
    quat_to_rotmat,
)
from tubefly.types import GRAVITY_MPS2

N_NOMINAL = 16
"""Length of the nominal state vector [p, v, q, b_g, b_a]."""
N_ERROR = 15
"""Dimension of the error state [dp, dv, dtheta, db_g, db_a]."""

# Layout of the nominal state (slices into the flat 16-vector).
X_POS, X_VEL, X_QUAT, X_BG, X_BA = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 10),
    slice(10, 13),
    slice(13, 16),
)
# Layout of the error state (first index of each 3-block of the 15x15 covariance).
E_POS, E_VEL, E_ATT, E_BG, E_BA = 0, 3, 6, 9, 12

# Outcomes of a pose correction (codes returned by the compiled kernel).
POSE_ACCEPTED, POSE_REJECTED, POSE_STALE, POSE_RESET = 0, 1, 2, 3

_MAX_EXTRAPOLATION_S = 0.01
"""Largest gap (s) between a pose's instant and its buffered state bridged with v, omega."""


# --------------------------------------------------------------------------------------
# Compiled kernels (flat arrays only)
# --------------------------------------------------------------------------------------


@njit(cache=True)
def quat_exp_of(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    """Exp map on scalars: the unit quaternion (w, x, y, z) of rotation vector (rx, ry, rz)."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-9:
        # second-order series, renormalised
        n = math.sqrt(1.0 + 0.25 * angle * angle)
        return 1.0 / n, 0.5 * rx / n, 0.5 * ry / n, 0.5 * rz / n
    s = math.sin(0.5 * angle) / angle
    return math.cos(0.5 * angle), rx * s, ry * s, rz * s


@njit(cache=True)
def quat_exp(rv: np.ndarray) -> np.ndarray:
    """Exp map: unit quaternion of rotation vector ``rv`` (rad), [S] Sec. 2 (Exp)."""
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = quat_exp_of(rv[0], rv[1], rv[2])
    return out


@njit(cache=True)
def quat_log(q: np.ndarray) -> np.ndarray:
    """Log map: rotation vector (rad) of unit ``q``, shorter rotation, [S] Sec. 2 (Log)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    vn = math.sqrt(x * x + y * y + z * z)
    out = np.empty(3)
    if vn < 1e-12:
        out[0] = 2.0 * x
        out[1] = 2.0 * y
        out[2] = 2.0 * z
        return out
    k = 2.0 * math.atan2(vn, w) / vn
    out[0] = k * x
    out[1] = k * y
    out[2] = k * z
    return out


@njit(cache=True)
def propagate_covariance(
    P: np.ndarray,
    A_vt: np.ndarray,
    A_vb: np.ndarray,
    Th: np.ndarray,
    dt: float,
    q_diag: np.ndarray,
    P_out: np.ndarray,
) -> None:
    """P_out = F P F^T + Q for the block-sparse ESKF transition ([S] Sec. 5).

    F = I except F_pv = I dt, F_vtheta = A_vt, F_vba = A_vb, F_thetatheta = Th and
    F_thetabg = -I dt (3x3 blocks, error-state order dp, dv, dtheta, db_g, db_a).
    ``q_diag`` (15,) is the diagonal of the discrete process noise Q. P_out must not
    alias P.
    """
    M = np.empty((15, 15))
    # M = F P, row blocks
    for j in range(15):
        for i in range(3):
            pv = P[3 + i, j]
            M[i, j] = P[i, j] + dt * pv
            s = pv
            t = -dt * P[9 + i, j]
            for k in range(3):
                s += A_vt[i, k] * P[6 + k, j] + A_vb[i, k] * P[12 + k, j]
                t += Th[i, k] * P[6 + k, j]
            M[3 + i, j] = s
            M[6 + i, j] = t
            M[9 + i, j] = P[9 + i, j]
            M[12 + i, j] = P[12 + i, j]
    # P_out = M F^T, column blocks (row r of P_out is F applied to row r of M)
    for r in range(15):
        for i in range(3):
            mv = M[r, 3 + i]
            P_out[r, i] = M[r, i] + dt * mv
            s = mv
            t = -dt * M[r, 9 + i]
            for k in range(3):
                s += A_vt[i, k] * M[r, 6 + k] + A_vb[i, k] * M[r, 12 + k]
                t += Th[i, k] * M[r, 6 + k]
            P_out[r, 3 + i] = s
            P_out[r, 6 + i] = t
            P_out[r, 9 + i] = M[r, 9 + i]
            P_out[r, 12 + i] = M[r, 12 + i]
    for i in range(15):
        P_out[i, i] += q_diag[i]


@njit(cache=True, inline="always")
def _rotmat_into(w: float, x: float, y: float, z: float, R: np.ndarray) -> None:
    """rotation.quat_to_rotmat of (w, x, y, z) into ``R`` (3, 3), the same arithmetic."""
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def propagate(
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
    dw, dx, dy, dz = quat_exp_of(
        (0.5 * (u0[0] + u1[0]) - bgx) * dt,
        (0.5 * (u0[1] + u1[1]) - bgy) * dt,
        (0.5 * (u0[2] + u1[2]) - bgz) * dt,
    )
    pw, px, py, pz = x[6], x[7], x[8], x[9]
    # q1 = q0 (x) dq (rotation.quat_multiply), normalised
    q1w = pw * dw - px * dx - py * dy - pz * dz
    q1x = pw * dx + px * dw + py * dz - pz * dy
    q1y = pw * dy - px * dz + py * dw + pz * dx
    q1z = pw * dz + px * dy - py * dx + pz * dw
    qn = math.sqrt(q1w**2 + q1x**2 + q1y**2 + q1z**2)
    q1w, q1x, q1y, q1z = q1w / qn, q1x / qn, q1y / qn, q1z / qn
    # one scratch: R0, R1, then the Jacobian blocks A_vt, A_vb, Th
    blocks = np.empty((5, 3, 3))
    R0, R1, A_vt, A_vb, Th = blocks[0], blocks[1], blocks[2], blocks[3], blocks[4]
    _rotmat_into(pw, px, py, pz, R0)
    _rotmat_into(q1w, q1x, q1y, q1z, R1)
    f0x, f0y, f0z = u0[3] - bax, u0[4] - bay, u0[5] - baz
    f1x, f1y, f1z = u1[3] - bax, u1[4] - bay, u1[5] - baz
    h = dt * dt / 6.0
    for i in range(3):
        a0 = R0[i, 0] * f0x + R0[i, 1] * f0y + R0[i, 2] * f0z
        a1 = R1[i, 0] * f1x + R1[i, 1] * f1y + R1[i, 2] * f1z
        if i == 2:
            a0 -= GRAVITY_MPS2
            a1 -= GRAVITY_MPS2
        x_out[i] = x[i] + x[3 + i] * dt + h * (2.0 * a0 + a1)
        x_out[3 + i] = x[3 + i] + 0.5 * dt * (a0 + a1)
    x_out[6], x_out[7], x_out[8], x_out[9] = q1w, q1x, q1y, q1z
    for i in range(10, 16):
        x_out[i] = x[i]
    # Jacobian blocks: F_vtheta = -R [f x] dt, F_vba = -R dt, F_thetatheta = R(dq)^T
    fx = 0.5 * (f0x + f1x)
    fy = 0.5 * (f0y + f1y)
    fz = 0.5 * (f0z + f1z)
    for i in range(3):
        # row i of R [f x]: [R_i1 fz - R_i2 fy, R_i2 fx - R_i0 fz, R_i0 fy - R_i1 fx]
        A_vt[i, 0] = -dt * (R0[i, 1] * fz - R0[i, 2] * fy)
        A_vt[i, 1] = -dt * (R0[i, 2] * fx - R0[i, 0] * fz)
        A_vt[i, 2] = -dt * (R0[i, 0] * fy - R0[i, 1] * fx)
        for k in range(3):
            A_vb[i, k] = -dt * R0[i, k]
    _rotmat_into(dw, dx, dy, dz, R1)  # R(dq), transposed into Th
    for i in range(3):
        for k in range(3):
            Th[i, k] = R1[k, i]
    q_diag = np.zeros(15)
    for i in range(3):
        q_diag[3 + i] = psd[0] * dt
        q_diag[6 + i] = psd[1] * dt
        q_diag[9 + i] = psd[2] * dt
        q_diag[12 + i] = psd[3] * dt
    propagate_covariance(P, A_vt, A_vb, Th, dt, q_diag, P_out)


@njit(cache=True)
def imu_step(
    t_hist: np.ndarray,
    x_hist: np.ndarray,
    P_hist: np.ndarray,
    u_hist: np.ndarray,
    meta: np.ndarray,
    t: float,
    gyro: np.ndarray,
    accel: np.ndarray,
    psd: np.ndarray,
    aux: np.ndarray,
) -> bool:
    """Propagate the ring buffer's newest state with one IMU sample; False if skipped.

    Ring buffer (H slots): t_hist (H,) s, x_hist (H, 16), P_hist (H, 15, 15), u_hist
    (H, 6) the raw IMU sample taken at each stamp; meta [head slot, filled count].
    ``aux`` = [a_lp (3,) m/s^2 W, alpha of the first-order low-pass, primed flag]; the
    world acceleration a = R (a_m - b_a) + g of the new state is low-passed into a_lp.
    A sample not later than the newest stamp is skipped.
    """
    H = t_hist.shape[0]
    head = meta[0]
    dt = t - t_hist[head]
    if not dt > 0.0:
        return False
    new = (head + 1) % H
    u = u_hist[new]
    for i in range(3):
        u[i] = gyro[i]
        u[3 + i] = accel[i]
    propagate(x_hist[head], P_hist[head], u_hist[head], u, dt, psd, x_hist[new], P_hist[new])
    t_hist[new] = t
    meta[0] = new
    if meta[1] < H:
        meta[1] += 1
    # acceleration output: R (a_m - b_a) + g, first-order low-pass (alpha = 1: none)
    xn = x_hist[new]
    R = quat_to_rotmat(xn[6:10])
    fx, fy, fz = accel[0] - xn[13], accel[1] - xn[14], accel[2] - xn[15]
    alpha = aux[3]
    if aux[4] == 0.0:
        alpha = 1.0
        aux[4] = 1.0
    for i in range(3):
        a = R[i, 0] * fx + R[i, 1] * fy + R[i, 2] * fz
        if i == 2:
            a -= GRAVITY_MPS2
        aux[i] += alpha * (a - aux[i])
    return True


@njit(cache=True)
def _cholesky6(S: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a symmetric positive-definite 6x6 matrix."""
    L = np.zeros((6, 6))
    for i in range(6):
        for j in range(i + 1):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = math.sqrt(max(s, 1e-300))
            else:
                L[i, j] = s / L[j, j]
    return L


@njit(cache=True)
def _cho_solve6(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve L L^T y = b for y (6,)."""
    y = np.empty(6)
    for i in range(6):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(5, -1, -1):
        s = y[i]
        for k in range(i + 1, 6):
            s -= L[k, i] * y[k]
        y[i] = s / L[i, i]
    return y


@njit(cache=True)
def pose_residual(x: np.ndarray, z_p: np.ndarray, z_q: np.ndarray) -> np.ndarray:
    """Residual r (6,) = (p_m - p in m W, Log(q^* (x) q_m) in rad B) of a pose z."""
    r = np.empty(6)
    for i in range(3):
        r[i] = z_p[i] - x[i]
    copy_into(r[3:6], quat_log(quat_multiply(quat_conjugate(x[6:10]), z_q)))
    return r


@njit(cache=True)
def inject_and_reset(x: np.ndarray, P: np.ndarray, dx: np.ndarray) -> None:
    """Add the error estimate dx (15,) to x and reset P, [S] Sec. 6 (inject, reset)."""
    for i in range(6):
        x[i] += dx[i]
    q = quat_multiply(x[6:10], quat_exp(dx[6:9]))
    qn = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    for i in range(4):
        x[6 + i] = q[i] / qn
    for i in range(6):
        x[10 + i] += dx[9 + i]
    # G_thetatheta = I - [dtheta/2 x]; P <- G P G^T touches rows and columns 6:9 only
    hx, hy, hz = 0.5 * dx[6], 0.5 * dx[7], 0.5 * dx[8]
    G = np.empty((3, 3))
    G[0, 0], G[0, 1], G[0, 2] = 1.0, hz, -hy
    G[1, 0], G[1, 1], G[1, 2] = -hz, 1.0, hx
    G[2, 0], G[2, 1], G[2, 2] = hy, -hx, 1.0
    rows = np.empty((3, 15))
    for i in range(3):
        for j in range(15):
            rows[i, j] = G[i, 0] * P[6, j] + G[i, 1] * P[7, j] + G[i, 2] * P[8, j]
    for i in range(3):
        for j in range(15):
            P[6 + i, j] = rows[i, j]
    cols = np.empty((15, 3))
    for r in range(15):
        for i in range(3):
            cols[r, i] = P[r, 6] * G[i, 0] + P[r, 7] * G[i, 1] + P[r, 8] * G[i, 2]
    for r in range(15):
        for i in range(3):
            P[r, 6 + i] = cols[r, i]
    for i in range(15):
        for j in range(i + 1, 15):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s


@njit(cache=True)
def pose_update(
    x: np.ndarray,
    P: np.ndarray,
    z_p: np.ndarray,
    z_q: np.ndarray,
    r_var: np.ndarray,
    gate: float,
) -> tuple[bool, float]:
    """Gated ESKF update of (x, P) in place with a pose (z_p m W, z_q B -> W).

    r_var (6,) is the diagonal of R_pose (m^2, rad^2). Returns (accepted, NIS): the update
    is applied only if NIS = r^T S^-1 r <= gate (chi-square test, 6 dof).
    """
    idx = (0, 1, 2, 6, 7, 8)
    r = pose_residual(x, z_p, z_q)
    S = np.empty((6, 6))
    for a in range(6):
        for b in range(6):
            S[a, b] = P[idx[a], idx[b]]
        S[a, a] += r_var[a]
    L = _cholesky6(S)
    Sr = _cho_solve6(L, r)
    nis = 0.0
    for a in range(6):
        nis += r[a] * Sr[a]
    if not nis <= gate:
        return False, nis
    # K = P H^T S^-1 (15x6): row i solves S k_i = (H P)_{:, i}
    K = np.empty((15, 6))
    col = np.empty(6)
    for i in range(15):
        for a in range(6):
            col[a] = P[idx[a], i]
        k = _cho_solve6(L, col)
        for a in range(6):
            K[i, a] = k[a]
    dx = np.zeros(15)
    for i in range(15):
        for a in range(6):
            dx[i] += K[i, a] * r[a]
    # Joseph form: P = A P A^T + K R K^T, A = I - K H; A P = P - K (H P)
    AP = np.empty((15, 15))
    for i in range(15):
        for j in range(15):
            s = P[i, j]
            for a in range(6):
                s -= K[i, a] * P[idx[a], j]
            AP[i, j] = s
    for i in range(15):
        for j in range(i, 15):
            s = AP[i, j]
            for a in range(6):
                s += K[j, a] * (r_var[a] * K[i, a] - AP[i, idx[a]])
            P[i, j] = s
            P[j, i] = s
    inject_and_reset(x, P, dx)
    return True, nis


@njit(cache=True)
def pose_reset(
    x: np.ndarray,
    P: np.ndarray,
    z_p: np.ndarray,
    z_q: np.ndarray,
    r_var: np.ndarray,
    vel_var: float,
) -> None:
    """Reset position and attitude to a pose (gate lock-out recovery; not in [S]).

    The position and attitude blocks of P become the pose noise, decorrelated from the
    rest; the velocity variance is raised to at least ``vel_var`` (m/s)^2.
    """
    for i in range(3):
        x[i] = z_p[i]
    for i in range(4):
        x[6 + i] = z_q[i]
    for blk in (0, 6):
        for i in range(3):
            for j in range(15):
                P[blk + i, j] = 0.0
                P[j, blk + i] = 0.0
            P[blk + i, blk + i] = r_var[i if blk == 0 else 3 + i]
    for i in range(3):
        if P[3 + i, 3 + i] < vel_var:
            P[3 + i, 3 + i] = vel_var


@njit(cache=True)
def pose_correct(
    t_hist: np.ndarray,
    x_hist: np.ndarray,
    P_hist: np.ndarray,
    u_hist: np.ndarray,
    meta: np.ndarray,
    t_meas: float,
    z_p: np.ndarray,
    z_q: np.ndarray,
    r_var: np.ndarray,
    psd: np.ndarray,
    gate: float,
    force_reset: bool,
    vel_var: float,
) -> tuple[int, float]:
    """Correct the buffered state of instant t_meas (s) with a pose, then replay the IMU.

    Finds the newest buffered stamp t_k <= t_meas; brings the pose back from t_meas to
    t_k (p_m - v dt, q_m (x) Exp(-omega dt), dt = t_meas - t_k, at most
    ``_MAX_EXTRAPOLATION_S``); updates (gated) or resets that state; replays every IMU
    sample after t_k. Returns (POSE_ACCEPTED | POSE_REJECTED | POSE_STALE | POSE_RESET,
    NIS). A pose older than the whole buffer is POSE_STALE and ignored.
    """
    H = t_hist.shape[0]
    head = meta[0]
    count = meta[1]
    n_back = -1
    for n in range(count):
        if t_hist[(head - n) % H] <= t_meas + 1e-9:
            n_back = n
            break
    if n_back < 0:
        return POSE_STALE, 0.0
    slot = (head - n_back) % H
    x = x_hist[slot]
    P = P_hist[slot]
    gap = min(max(t_meas - t_hist[slot], 0.0), _MAX_EXTRAPOLATION_S)
    zp = np.empty(3)
    wv = np.empty(3)
    for i in range(3):
        zp[i] = z_p[i] - x[3 + i] * gap
        wv[i] = -(u_hist[slot, i] - x[10 + i]) * gap
    zq = quat_multiply(z_q, quat_exp(wv))
    if force_reset:
        pose_reset(x, P, zp, zq, r_var, vel_var)
        code, nis = POSE_RESET, 0.0
    else:
        accepted, nis = pose_update(x, P, zp, zq, r_var, gate)
        if not accepted:
            return POSE_REJECTED, nis
        code = POSE_ACCEPTED
    for m in range(n_back, 0, -1):
        j0 = (head - m) % H
        j1 = (j0 + 1) % H
        propagate(
            x_hist[j0],
            P_hist[j0],
            u_hist[j0],
            u_hist[j1],
            t_hist[j1] - t_hist[j0],
            psd,
            x_hist[j1],
            P_hist[j1],
        )
    return code, nis
