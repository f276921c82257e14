"""The compiled flight loop: the ticks from one perception event to the next in one kernel.

:func:`fly_ticks` runs the tick loop of :meth:`tubefly.sim.loop.Flight._fly` over plain
arrays: disturbance, IMU, pose sensor (with its latency), the error-state observer, the
flight controller (:func:`tubefly.control.kernel.stack_step`), the log buffer, the fault
monitor, the RK4 plant step and the truth checks. It stops at the sense phase of a given
tick (a depth frame, a pause of the stepping API, a once-per-second question), where
Python perceives and plans, when the observer has collected what its ground
initialisation needs (Python initialises it, once), or when the flight ends. Every
operation repeats the Python loop's, in its order, so both give the same bits
(``tests/unit/test_flight_kernel.py``).

Random draws come in as arrays drawn by the same generators in the same order (one row
per IMU sample and per pose), so the streams are those of the Python loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tubefly.arrays import copy_into
from tubefly.control.casc import B_INV, BOUND, E_P, K_USED, L_HAT, PHI, S, _outside_layer
from tubefly.control.kernel import (
    C_K_HAT,
    C_Q_D,
    C_S_ATT,
    CMD_MOMENT,
    CMD_THROTTLES,
    CMD_THRUST,
    KIND_CASC,
    stack_step,
)
from tubefly.dynamics.plant import rk4_step
from tubefly.estimation.eskf import POSE_REJECTED, POSE_RESET, POSE_STALE, imu_step, pose_correct
from tubefly.rotation import quat_from_axis_angle, quat_multiply, rotate_inverse
from tubefly.sim.checks import STATE_OK, STATE_TRACKING_LOST, check_mission_state, check_world_state
from tubefly.types import GRAVITY_MPS2
from tubefly.world.collision import Hit

# what stopped the kernel
EV_SENSED = 0  # stands at tick k_stop, sensed (IMU, pose, estimate), before perception
EV_END = 1  # the last tick ran (the mission's length)
EV_CHECK = 2  # a truth check ended the flight after tick k (F_CODE)
EV_REACT = 3  # the fault monitor reacted at tick k (F_REACT_T, F_REACT_RATE); next: k + 1
EV_INIT = 4  # the observer has what it needs to initialise (after tick k's IMU sample)

# where a call starts within tick k
PHASE_TOP, PHASE_AFTER_IMU, PHASE_CONTROL = 0, 1, 2

# the disturbance profiles the kernel samples (dynamics.disturbance)
D_NONE, D_CONSTANT, D_SINE, D_STEPS, D_DRYDEN = range(5)
# their parameters
DP_START, DP_OMEGA, DP_PHASE, DP_PERIOD, DP_INV_DT, DP_EPS, DP_LAST = range(7)

# the flight's work vector
F_TICK = 0  # the tick the kernel stands at (or ended at)
F_AIRBORNE = 1  # the world check's airborne flag
F_MIN_CLEARANCE = 2  # smallest clearance to the world, m
F_CODE = 3  # the check code that ended the flight
F_POLE = 4
F_HIT = 5
F_REACT_T = 6  # time of the monitor's reaction, s
F_REACT_RATE = 7  # the clock rate it asks for (0 or 1)
F_IMU_USED = 8  # IMU noise rows consumed
F_POSE_USED = 9  # pose noise rows consumed
N_F = 10
# the signals carried across calls (``signals``: separate contiguous arrays, so that the
# compiled steps they feed keep the one specialisation their Python callers compile)
N_EST = 16  # estimate: position, velocity, quat, omega, acceleration
N_REF = 17  # reference of the last control tick

# the observer's scalars (ErrorStateObserver attributes) and constants
O_NOISE_SCALE, O_T_INIT, O_T_LAST_IMU, O_T_LAST_ACCEPTED = range(4)
O_ACCEPTED, O_REJECTED, O_STALE, O_RESETS, O_CONSECUTIVE, O_LAST_NIS, O_NIS_SUM = range(4, 11)
O_INITIALISED, O_T_FIRST_IMU, O_HAS_LAST_POSE = 11, 12, 13  # the ground initialisation
N_O = 14
OP_LATENCY, OP_GATE, OP_MAX_REJECT, OP_VEL_VAR, OP_ADAPT, OP_DEGRADED = range(6)
OP_ADAPT_RATE, OP_SCALE_MAX, OP_INIT_DURATION = 6, 7, 8
N_OP = 9

# the fault monitor's state (FaultMonitor attributes) and constants
M_ACTIVE, M_CAUSE, M_FIRST_CAUSE, M_FIRST_T, M_FIRST_AFTER_FAULT = range(5)
M_COUNT, M_TOTAL, M_OVER, M_LAST_BAD, M_LAST_T = range(5, 10)
N_M = 10
MP_PERSIST, MP_CLEAR, MP_REACTS, MP_FAULT_T, MP_TUBE = range(5)
CAUSE_NONE, CAUSE_OBSERVER, CAUSE_SLIDING = 0, 1, 2

# pending poses: stamp, arrival, position (3), quat (4)
N_PENDING = 64
LOG_BASE_COLUMNS = 61
"""Columns of the channels every flight logs (``loop.log_channels`` without diagnostics)."""

_GRAVITY_W = np.array([0.0, 0.0, -GRAVITY_MPS2])
_HIT_GROUND = int(Hit.GROUND)


@njit(cache=True)
def disturbance_at(
    kind: int, par: np.ndarray, vectors: np.ndarray, times: np.ndarray, t: float, out: np.ndarray
) -> None:
    """d(t) of a shipped profile into ``out`` (the profiles' ``sample``, operation by operation)."""
    out[:] = 0.0
    if kind == D_NONE:
        return
    if kind == D_CONSTANT:
        if t >= par[DP_START]:
            copy_into(out[:], vectors[0])
        return
    if kind == D_SINE:
        if t >= par[DP_START]:
            sine = math.sin(par[DP_OMEGA] * (t - par[DP_START]) + par[DP_PHASE])
            for i in range(3):
                out[i] = vectors[0, i] * sine
        return
    if kind == D_STEPS:
        tau = t - par[DP_START]
        if tau < 0.0:
            return
        if not np.isnan(par[DP_PERIOD]):
            tau %= par[DP_PERIOD]
        copy_into(out[:], vectors[np.searchsorted(times, tau, side="right")])
        return
    if t < par[DP_START]:  # Dryden gusts: the generated series on the physics grid
        return
    k = int((t - par[DP_START]) * par[DP_INV_DT] + par[DP_EPS])
    last = int(par[DP_LAST])
    copy_into(out[:], vectors[k if k < last else last])


@njit(cache=True)
def _observer_pose(
    obs: tuple,
    o: np.ndarray,
    op: np.ndarray,
    stamp: float,
    arrival: float,
    z_p: np.ndarray,
    z_q: np.ndarray,
) -> None:
    """ErrorStateObserver.on_pose once initialised (gate, adaptive noise, counters)."""
    t_hist, x_hist, P_hist, u_hist, meta, psd, _aux, r_var0 = obs
    t_meas = stamp if np.isnan(op[OP_LATENCY]) else arrival - op[OP_LATENCY]
    if t_meas < o[O_T_INIT]:
        return
    force = o[O_CONSECUTIVE] >= op[OP_MAX_REJECT]
    r_var = r_var0 * o[O_NOISE_SCALE]
    gate = op[OP_GATE]
    code, nis = pose_correct(
        t_hist, x_hist, P_hist, u_hist, meta, t_meas, z_p, z_q, r_var, psd, gate, force,
        op[OP_VEL_VAR],
    )  # fmt: skip
    if code == POSE_STALE:
        o[O_STALE] += 1.0
        return
    if op[OP_ADAPT] > 0.0 and code != POSE_RESET and np.isfinite(nis):
        ratio = (gate if gate < nis else nis) / 6.0  # Python's min(nis, gate)
        scale = o[O_NOISE_SCALE] * (1.0 + op[OP_ADAPT_RATE] * (ratio - 1.0))
        if 1.0 > scale:
            scale = 1.0
        if op[OP_SCALE_MAX] < scale:
            scale = op[OP_SCALE_MAX]
        o[O_NOISE_SCALE] = scale
    if code == POSE_REJECTED:
        o[O_REJECTED] += 1.0
        o[O_CONSECUTIVE] += 1.0
        o[O_LAST_NIS] = nis
        return
    if code == POSE_RESET:
        o[O_RESETS] += 1.0
    else:
        o[O_ACCEPTED] += 1.0
        o[O_LAST_NIS] = nis
        o[O_NIS_SUM] += nis
    o[O_CONSECUTIVE] = 0.0
    if t_meas > o[O_T_LAST_ACCEPTED]:
        o[O_T_LAST_ACCEPTED] = t_meas


@njit(cache=True)
def _monitor_update(
    m: np.ndarray, mp: np.ndarray, t: float, outside: bool, degraded: bool
) -> float:
    """FaultMonitor.update; returns the clock rate a reaction asks for (NaN: none)."""
    if m[M_ACTIVE] > 0.0 and not np.isnan(m[M_LAST_T]):
        m[M_TOTAL] += t - m[M_LAST_T]
    m[M_LAST_T] = t
    m[M_OVER] = m[M_OVER] + 1.0 if outside else 0.0
    cause = CAUSE_NONE
    if degraded:
        cause = CAUSE_OBSERVER
    elif m[M_OVER] >= mp[MP_PERSIST]:
        cause = CAUSE_SLIDING
    if cause != CAUSE_NONE:
        m[M_LAST_BAD] = t
        if m[M_ACTIVE] == 0.0:
            m[M_ACTIVE] = 1.0
            m[M_CAUSE] = cause
            m[M_COUNT] += 1.0
            if np.isnan(m[M_FIRST_T]):
                m[M_FIRST_T] = t
                m[M_FIRST_CAUSE] = cause
            if np.isnan(m[M_FIRST_AFTER_FAULT]) and t >= mp[MP_FAULT_T]:
                m[M_FIRST_AFTER_FAULT] = t
            return 0.0 if mp[MP_REACTS] > 0.0 else np.nan
    elif m[M_ACTIVE] > 0.0 and t - m[M_LAST_BAD] >= mp[MP_CLEAR]:
        m[M_ACTIVE] = 0.0
        m[M_CAUSE] = CAUSE_NONE
        return 1.0 if mp[MP_REACTS] > 0.0 else np.nan
    return np.nan


@njit(cache=True)
def _log_row(
    row: np.ndarray,
    t: float,
    x: np.ndarray,
    accel: np.ndarray,
    signals: tuple,
    c: np.ndarray,
    kind: int,
    loop_state: np.ndarray,
    drag_nominal: np.ndarray,
    mass_nominal_over_4: float,
    truth_b: np.ndarray,
    extra: np.ndarray,
) -> None:
    """One log sample in ``loop.log_channels`` order (Flight._log, value by value)."""
    row[0] = t
    copy_into(row[1:14], x[0:13])  # position, velocity, quat, omega
    copy_into(row[14:17], accel)
    copy_into(row[17:21], x[13:17])
    e, d, r, cmd = signals
    copy_into(row[21:31], e[0:10])  # est position, velocity, quat
    copy_into(row[31:40], r[0:9])
    row[40] = r[15]
    copy_into(row[41:45], cmd[CMD_THROTTLES])
    row[45] = cmd[CMD_THRUST]
    copy_into(row[46:49], cmd[CMD_MOMENT])
    copy_into(row[49:53], c[C_Q_D])
    copy_into(row[53:56], c[C_S_ATT])
    copy_into(row[56:59], d)
    row[59] = mass_nominal_over_4 / c[C_K_HAT]
    # the secant thrust gain of the true rotor map (Flight._true_b_inv)
    mass, kf, w_max, idle = truth_b[0], truth_b[1], truth_b[2], truth_b[3]
    s = 0.0
    total = 0.0
    for i in range(4):
        w = x[13 + i]
        s += (w / w_max - idle) / (1 - idle)
        total += kf * w * w
    delta = s / 4.0
    row[60] = mass * delta / total if total > 0 and delta > 0 else np.nan
    j = LOG_BASE_COLUMNS
    if kind == KIND_CASC:
        copy_into(row[j : j + 3], loop_state[S])
        copy_into(row[j + 3 : j + 6], loop_state[PHI])
        copy_into(row[j + 6 : j + 9], loop_state[BOUND])
        row[j + 9] = loop_state[B_INV]
        copy_into(row[j + 10 : j + 13], drag_nominal + loop_state[L_HAT] / loop_state[B_INV])
        copy_into(row[j + 13 : j + 16], loop_state[E_P])
        copy_into(row[j + 16 : j + 19], loop_state[K_USED])
        j += 19
    else:
        copy_into(row[j : j + 3], loop_state)
        j += 3
    for i in range(extra.shape[0]):
        row[j + i] = extra[i]


@njit(cache=True)
def fly_ticks(
    k: int,
    phase: int,
    k_stop: int,
    n_ticks: int,
    dt: float,
    every: np.ndarray,
    x: np.ndarray,
    plant_args: tuple,
    work: np.ndarray,
    accel: np.ndarray,
    dist_kind: int,
    dist_par: np.ndarray,
    dist_vectors: np.ndarray,
    dist_times: np.ndarray,
    imu_noise: np.ndarray,
    imu_par: np.ndarray,
    imu_bias: np.ndarray,
    pose_noise: np.ndarray,
    pose_par: np.ndarray,
    pending: np.ndarray,
    pending_meta: np.ndarray,
    obs: tuple,
    o: np.ndarray,
    op: np.ndarray,
    kind: int,
    c: np.ndarray,
    loop_state: np.ndarray,
    scal: np.ndarray,
    gains: tuple,
    ref_table: np.ndarray,
    ref_k0: int,
    log_buf: np.ndarray,
    log_meta: np.ndarray,
    log_extra: np.ndarray,
    log_consts: np.ndarray,
    truth_b: np.ndarray,
    in_world: bool,
    lo: np.ndarray,
    hi: np.ndarray,
    radius: float,
    goal: np.ndarray,
    goal_radius: float,
    geometry: tuple,
    limit: float,
    mission_airborne: np.ndarray,
    m: np.ndarray,
    mp: np.ndarray,
    f: np.ndarray,
    signals: tuple,
    pre: tuple,
) -> int:
    """Fly from tick ``k`` until tick ``k_stop`` is sensed or the flight ends; EV_* code.

    ``phase``: where tick ``k`` starts (``PHASE_*``: the last call stopped within it).
    ``pre``: the observer's ground initialisation (IMU samples and poses collected, their
    counts, the last pose and gyro, the IMU sample it initialises with), which Python
    runs (``EV_INIT``). ``every``: (IMU, pose, control, log) periods in ticks. ``ref_table``
    holds the reference (17 per row, ``stack_step``'s layout) of the control ticks from
    ``ref_k0`` on. The plant, observer, controller, log and monitor arrays are updated in
    place; ``f`` (``F_*``) says where the kernel stopped; ``signals`` (estimate,
    disturbance, reference, command) carry the last control tick's across calls.
    """
    imu_every, pose_every, ctrl_every, log_every = every[0], every[1], every[2], every[3]
    t_hist, x_hist, P_hist, u_hist, meta, psd, aux, _r_var = obs
    poles, grid_f, grid_i, cell_start, cell_items, bounds_min, bounds_max = geometry
    scalars, inertia, inertia_inv, drag, motor_xy, spin = plant_args
    mass_nominal_over_4, degraded_after = log_consts[0], log_consts[1]
    est, d, ref, cmd = signals
    # the observer gives the acceleration; a run-time True (a literal True would make
    # stack_step compile a second time for it)
    has_acceleration = imu_every > 0
    q_now, specific, acc_m, gyro_m = np.empty(4), np.empty(3), np.empty(3), np.empty(3)
    throttle = cmd[CMD_THROTTLES].copy()  # held between control ticks
    ref_position = ref[0:3].copy()
    n_imu = int(f[F_IMU_USED])
    n_pose = int(f[F_POSE_USED])
    cap = pending.shape[0]
    init_imu, init_poses, init_meta, last_pose, last_gyro, imu_now = pre
    while True:
        t = k * dt
        if phase == PHASE_TOP:
            disturbance_at(dist_kind, dist_par, dist_vectors, dist_times, t, d)
            if k % imu_every == 0:
                if n_imu >= imu_noise.shape[0]:
                    raise IndexError("fly_ticks: fewer IMU noise rows than IMU samples")
                w = imu_noise[n_imu]
                n_imu += 1
                # Imu.sample, element by element (no temporaries)
                for i in range(4):
                    q_now[i] = x[6 + i]
                for i in range(3):
                    specific[i] = accel[i] - _GRAVITY_W[i]
                sf = rotate_inverse(q_now, specific)
                for i in range(3):
                    acc_m[i] = sf[i] + imu_bias[i] + imu_par[0] * w[i]
                    gyro_m[i] = x[10 + i] + imu_bias[3 + i] + imu_par[1] * w[3 + i]
                    imu_bias[i] = imu_bias[i] + imu_par[2] * w[6 + i]
                    imu_bias[3 + i] = imu_bias[3 + i] + imu_par[3] * w[9 + i]
                if o[O_INITIALISED] > 0.0:
                    if imu_step(t_hist, x_hist, P_hist, u_hist, meta, t, gyro_m, acc_m, psd, aux):
                        o[O_T_LAST_IMU] = t
                elif t > o[O_T_LAST_IMU]:  # ErrorStateObserver.on_imu before initialisation
                    if np.isnan(o[O_T_FIRST_IMU]):
                        o[O_T_FIRST_IMU] = t
                    o[O_T_LAST_IMU] = t
                    n = init_meta[0]
                    if n >= init_imu.shape[0]:
                        raise IndexError("fly_ticks: the initialisation's IMU buffer ran out")
                    for i in range(3):
                        last_gyro[i] = gyro_m[i]
                        init_imu[n, i] = gyro_m[i]
                        init_imu[n, 3 + i] = acc_m[i]
                    init_meta[0] = n + 1
                    ready = t - o[O_T_FIRST_IMU] >= op[OP_INIT_DURATION] and init_meta[1] > 0
                    if ready:  # Python initialises the observer, then tick k goes on
                        copy_into(imu_now[0:3], gyro_m)
                        copy_into(imu_now[3:6], acc_m)
                        f[F_TICK] = k
                        f[F_IMU_USED] = n_imu
                        f[F_POSE_USED] = n_pose
                        return EV_INIT
        if phase <= PHASE_AFTER_IMU:
            if k % pose_every == 0:
                if n_pose >= pose_noise.shape[0] or pending_meta[1] >= cap:
                    raise IndexError("fly_ticks: pose noise rows or pending slots ran out")
                w = pose_noise[n_pose]
                n_pose += 1
                slot = (pending_meta[0] + pending_meta[1]) % cap
                pending_meta[1] += 1
                pending[slot, 0] = t
                pending[slot, 1] = t + pose_par[2]
                copy_into(pending[slot, 2:5], x[0:3] + pose_par[0] * w[0:3])
                rotvec = pose_par[1] * w[3:6]
                angle = math.sqrt(np.dot(rotvec, rotvec))  # np.linalg.norm, the same bits
                q = x[6:10].copy()
                if angle > 0.0:
                    turned = quat_multiply(q, quat_from_axis_angle(rotvec, angle))
                    copy_into(pending[slot, 5:9], turned)
                else:
                    copy_into(pending[slot, 5:9], q)
            while pending_meta[1] > 0 and pending[pending_meta[0], 1] <= t + 1e-12:
                row = pending[pending_meta[0]]
                pending_meta[0] = (pending_meta[0] + 1) % cap
                pending_meta[1] -= 1
                if o[O_INITIALISED] > 0.0:
                    _observer_pose(obs, o, op, row[0], row[1], row[2:5].copy(), row[5:9].copy())
                else:  # before initialisation: kept, and the last one is the estimate
                    n = init_meta[1]
                    if n >= init_poses.shape[0]:
                        raise IndexError("fly_ticks: the initialisation's pose buffer ran out")
                    copy_into(init_poses[n], row)
                    init_meta[1] = n + 1
                    copy_into(last_pose[:], row)
                    o[O_HAS_LAST_POSE] = 1.0
            if k % ctrl_every == 0:
                if o[O_INITIALISED] > 0.0:
                    head = meta[0]
                    copy_into(est[0:10], x_hist[head, 0:10])
                    copy_into(est[10:13], u_hist[head, 0:3] - x_hist[head, 10:13])
                    copy_into(est[13:16], aux[0:3])
                else:  # ErrorStateObserver.estimate before initialisation
                    est[:] = 0.0
                    est[6] = 1.0
                    if o[O_HAS_LAST_POSE] > 0.0:
                        copy_into(est[0:3], last_pose[2:5])
                        copy_into(est[6:10], last_pose[5:9])
                    copy_into(est[10:13], last_gyro)
            if k == k_stop:
                f[F_TICK] = k
                f[F_IMU_USED] = n_imu
                f[F_POSE_USED] = n_pose
                return EV_SENSED
        phase = PHASE_TOP
        if k % ctrl_every == 0:
            copy_into(ref[:], ref_table[(k - ref_k0) // ctrl_every])
            stack_step(
                kind,
                c,
                loop_state,
                t,
                est[0:3],  # views: contiguous, the type FlightController.update passes
                est[3:6],
                est[6:10],
                est[10:13],
                est[13:16],
                has_acceleration,
                ref,
                scal,
                gains,
                cmd,
            )
            for i in range(4):
                throttle[i] = cmd[i]
            for i in range(3):
                ref_position[i] = ref[i]
        rate = np.nan
        if k % log_every == 0:
            row = log_meta[0]
            _log_row(
                log_buf[row], t, x, accel, signals, c, kind, loop_state, gains[2],
                mass_nominal_over_4, truth_b, log_extra,
            )  # fmt: skip
            log_meta[0] = row + 1
            outside = mp[MP_TUBE] > 0.0 and _outside_layer(loop_state)
            degraded = (
                o[O_INITIALISED] > 0.0 and o[O_T_LAST_IMU] - o[O_T_LAST_ACCEPTED] > degraded_after
            )
            rate = _monitor_update(m, mp, t, outside, degraded)
            if not np.isnan(rate):
                f[F_REACT_T] = t
                f[F_REACT_RATE] = rate
        if k == n_ticks:
            f[F_TICK] = k
            return EV_END
        rk4_step(
            x, throttle, d, dt, scalars, inertia, inertia_inv, drag,
            motor_xy, spin, work, accel,
        )  # fmt: skip
        t = (k + 1) * dt
        code = _check(
            x, lo, hi, ref_position, limit, radius, mission_airborne, in_world, goal, goal_radius,
            poles, grid_f, grid_i, cell_start, cell_items, bounds_min, bounds_max, f,
        )  # fmt: skip
        if code != 0:
            row = log_meta[0]
            _log_row(
                log_buf[row], t, x, accel, signals, c, kind, loop_state, gains[2],
                mass_nominal_over_4, truth_b, log_extra,
            )  # fmt: skip
            log_meta[0] = row + 1
            f[F_CODE] = code
            f[F_TICK] = k
            return EV_CHECK
        if not np.isnan(rate):
            f[F_TICK] = k
            f[F_IMU_USED] = n_imu
            f[F_POSE_USED] = n_pose
            return EV_REACT
        k += 1


@njit(cache=True)
def _check(
    x: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    ref_position: np.ndarray,
    limit: float,
    radius: float,
    mission_airborne: np.ndarray,
    in_world: bool,
    goal: np.ndarray,
    goal_radius: float,
    poles: np.ndarray,
    grid_f: np.ndarray,
    grid_i: np.ndarray,
    cell_start: np.ndarray,
    cell_items: np.ndarray,
    bounds_min: np.ndarray,
    bounds_max: np.ndarray,
    f: np.ndarray,
) -> int:
    """The truth checks after a plant step (Flight._fly's), the code (0: go on)."""
    if not in_world:
        code = check_mission_state(x, lo, hi, ref_position, limit, radius, mission_airborne)
        f[F_POLE] = -1
        f[F_HIT] = _HIT_GROUND
        return code
    airborne = f[F_AIRBORNE] > 0.0 or x[2] > radius
    f[F_AIRBORNE] = 1.0 if airborne else 0.0
    code, clearance, pole, hit = check_world_state(
        x, lo, hi, radius, airborne, goal, goal_radius, poles, grid_f, grid_i, cell_start,
        cell_items, bounds_min, bounds_max,
    )  # fmt: skip
    if clearance < f[F_MIN_CLEARANCE]:  # Python's min(min_clearance, clearance)
        f[F_MIN_CLEARANCE] = clearance
    f[F_POLE] = pole
    f[F_HIT] = hit
    if code == STATE_OK and limit < np.inf:
        err = x[0:3] - ref_position
        if np.dot(err, err) > limit * limit:
            code = STATE_TRACKING_LOST
    return code
