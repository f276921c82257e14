"""The flight controller's step as one compiled function over flat arrays.

:func:`stack_step` is :class:`~tubefly.control.stack.FlightController`'s update for the
CASC and PID position loops with the sliding attitude loop: the idle check before
take-off, the acceleration estimate, the position loop, flatness, the attitude loop, the
collective thrust and the mixer. The standalone controller calls it once per update and
the simulator's compiled loop (:mod:`tubefly.sim.kernel`) calls it at every control tick,
so both run one implementation. It repeats the Python composition it replaced operation
by operation (``np.dot`` where that used ``np.dot``), so the commands are the same bits.

The controller's own state is one flat vector (layout ``C_*``); the position loop's state
is its own vector (CASC's ``state``, PID's integrator), updated in place.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tubefly.arrays import copy_into
from tubefly.control.attitude import attitude_sliding_control_into
from tubefly.control.casc import B_INV, COLLECTIVE, casc_update
from tubefly.control.flatness import flat_attitude_into
from tubefly.control.mixer import commanded_wrench_into, mix_into
from tubefly.control.pid import pid_position
from tubefly.types import ActuatorMode, Command

KIND_CASC, KIND_PID = 0, 1
"""Position loops the compiled step flies."""

# the controller's state vector
C_LAST_T = 0  # time of the last update, s (NaN: none yet)
C_MOVING = 1  # 1 once the reference has moved (idle_until_motion)
C_IDLE_SET = 2  # 1 once the idle reference is known
C_IDLE_POS = slice(3, 6)  # the reference position of the first call (idling), m
C_V_SET = 6  # 1 once a velocity has been seen (acceleration estimate)
C_V_PREV = slice(7, 10)  # the last velocity, m/s
C_A_EST = slice(10, 13)  # the acceleration estimate, m/s^2
C_K_HAT = 13  # last thrust per throttle, N (NaN before the first step)
C_S_ATT = slice(14, 17)  # last attitude sliding variable, rad/s
C_Q_D = slice(17, 21)  # last desired attitude
C_W_D = slice(21, 24)  # last desired body rate, rad/s
C_QUAT = slice(24, 28)  # attitude of the last step's estimate
C_OMEGA = slice(28, 31)  # body rate of the last step's estimate, rad/s
C_ACCEL = slice(31, 34)  # acceleration used by the last step, m/s^2
C_THRUST_ACC = slice(34, 37)  # last desired specific thrust, m/s^2
C_ALPHA_D = slice(37, 40)  # last desired angular acceleration, rad/s^2
C_U = slice(40, 44)  # the mixer's last commands (throttles, or virtual ones)
N_CTRL_STATE = 44

# the command vector written by stack_step
CMD_THROTTLES = slice(0, 4)
CMD_THRUST = 4
CMD_MOMENT = slice(5, 8)
CMD_ROTOR_THRUSTS = slice(8, 12)
CMD_THRUST_DESIRED = 12
CMD_MOMENT_DESIRED = slice(13, 16)


def command_of(cmd: np.ndarray, output: ActuatorMode) -> Command:
    """The :class:`~tubefly.types.Command` a command row (CMD_* layout) stands for."""
    return Command(
        throttles=cmd[CMD_THROTTLES].copy(),
        thrust_N=float(cmd[CMD_THRUST]),
        moment_Nm=cmd[CMD_MOMENT].copy(),
        rotor_thrusts_N=cmd[CMD_ROTOR_THRUSTS].copy(),
        output=output,
        thrust_desired_N=float(cmd[CMD_THRUST_DESIRED]),
        moment_desired_Nm=cmd[CMD_MOMENT_DESIRED].copy(),
    )


N_CMD = 16

# the scalars of the stack (``scal``)
S_MASS, S_THRUST_MIN, S_K_NOMINAL, S_U_MAX, S_ACC_FILTER, S_IDLE, S_THROTTLES = range(7)
S_LOOP_K, S_LOOP_MASS, S_PID_LIMIT = 7, 8, 9
N_SCALARS = 10


def new_controller_state() -> np.ndarray:
    """The controller's state vector at construction (or after ``reset``)."""
    c = np.zeros(N_CTRL_STATE)
    c[C_LAST_T] = np.nan
    c[C_K_HAT] = np.nan
    c[C_Q_D] = (1.0, 0.0, 0.0, 0.0)
    c[C_QUAT] = (1.0, 0.0, 0.0, 0.0)
    return c


@njit(cache=True)
def _idle_command(cmd: np.ndarray, throttles_mode: bool) -> None:
    """Motors at idle (zero command): landed, before take-off."""
    cmd[:] = 0.0
    if not throttles_mode:
        cmd[CMD_THROTTLES] = np.nan


@njit(cache=True)
def stack_step(
    kind: int,
    c: np.ndarray,
    loop_state: np.ndarray,
    t: float,
    position: np.ndarray,
    velocity: np.ndarray,
    quat: np.ndarray,
    omega: np.ndarray,
    acceleration: np.ndarray,
    has_acceleration: bool,
    ref: np.ndarray,
    scal: np.ndarray,
    gains: tuple,
    cmd: np.ndarray,
) -> None:
    """One update of the flight controller; writes the command vector ``cmd`` (``CMD_*``).

    ``c``: the controller's state (``C_*``), ``loop_state``: CASC's state vector or PID's
    integrator, both updated in place. ``ref`` (17,): position, velocity, acceleration,
    jerk, snap (3 each, W), yaw, yaw rate. ``scal``: ``S_*``. ``gains``: (lam, K,
    drag_nominal, rates, limits, filters, budget) of CASC, (kp, kd, ki) of PID, the
    attitude loop's (lam, gain, phi), the nominal inertia (3, 3) and the allocation
    matrix with its inverse (4, 4); see ``FlightController._gains``.
    """
    throttles_mode = scal[S_THROTTLES] > 0.0
    moving = c[C_MOVING] > 0.0
    if not moving:
        if c[C_IDLE_SET] == 0.0:
            copy_into(c[C_IDLE_POS], ref[0:3])
            c[C_IDLE_SET] = 1.0
        moved = False
        for i in range(3):
            if abs(ref[i] - c[C_IDLE_POS.start + i]) > 1e-6 or abs(ref[3 + i]) > 1e-6:
                moved = True
        if not moved:
            c[C_LAST_T] = t
            _idle_command(cmd, throttles_mode)
            return
    dt = 0.0 if np.isnan(c[C_LAST_T]) or not moving else t - c[C_LAST_T]
    c[C_MOVING] = 1.0
    c[C_LAST_T] = t
    if has_acceleration:
        acc = acceleration
    else:  # finite difference of the velocity through a first-order low-pass
        if c[C_V_SET] > 0.0 and dt > 0.0:
            raw = (velocity - c[C_V_PREV]) / dt
            filtered = c[C_A_EST] + (dt / (scal[S_ACC_FILTER] + dt)) * (raw - c[C_A_EST])
            copy_into(c[C_A_EST], filtered)
        acc = c[C_A_EST].copy()
    copy_into(c[C_V_PREV], velocity)
    c[C_V_SET] = 1.0
    rp, rv, ra = ref[0:3], ref[3:6], ref[6:9]  # views: contiguous, the callers' types
    a = c[C_THRUST_ACC]  # the desired specific thrust, written by the position loop
    if kind == KIND_CASC:
        lam, K, drag, rates, limits, filters, budget = (
            gains[0],
            gains[1],
            gains[2],
            gains[3],
            gains[4],
            gains[5],
            gains[6],
        )
        casc_update(
            loop_state,
            position,
            velocity,
            quat,
            acc,
            rp,
            rv,
            ra,
            dt,
            lam,
            K,
            drag,
            rates,
            limits,
            filters,
            budget,
            a,
        )
        k_hat = scal[S_LOOP_MASS] / (4.0 * loop_state[B_INV])
    else:
        a_pid, nxt = pid_position(
            position,
            velocity,
            rp,
            rv,
            ra,
            loop_state,
            dt,
            gains[7],
            gains[8],
            gains[9],
            scal[S_PID_LIMIT],
        )
        copy_into(a[:], a_pid)
        copy_into(loop_state[:], nxt)
        k_hat = scal[S_LOOP_K]
    q_d, w_d, alpha_d = c[C_Q_D], c[C_W_D], c[C_ALPHA_D]
    work = np.empty((8, 3))  # the steps' scratch (one allocation instead of twenty)
    flat_attitude_into(a, ref[9:12], ref[12:15], ref[15], ref[16], q_d, w_d, alpha_d, work)
    moment = cmd[CMD_MOMENT_DESIRED]
    attitude_sliding_control_into(
        quat, omega, q_d, w_d, alpha_d, gains[13], gains[10], gains[11], gains[12], moment,
        c[C_S_ATT], work,
    )  # fmt: skip
    # collective thrust: the desired specific thrust projected on the body z axis
    # (rotation.rotate of z_B = (0, 0, 1))
    qw, ux, uy, uz = quat[0], quat[1], quat[2], quat[3]
    tx = 2.0 * (uy * 1.0 - uz * 0.0)
    ty = 2.0 * (uz * 0.0 - ux * 1.0)
    tz = 2.0 * (ux * 0.0 - uy * 0.0)
    z_body = work[0]
    z_body[0] = 0.0 + qw * tx + (uy * tz - uz * ty)
    z_body[1] = 0.0 + qw * ty + (uz * tx - ux * tz)
    z_body[2] = 1.0 + qw * tz + (ux * ty - uy * tx)
    thrust = np.dot(a, z_body) * scal[S_MASS]
    if scal[S_THRUST_MIN] > thrust:  # Python's max(thrust, floor): a NaN thrust stays NaN
        thrust = scal[S_THRUST_MIN]
    if not (np.isfinite(a[0]) and np.isfinite(a[1]) and np.isfinite(a[2])):
        thrust = np.nan
    u = c[C_U]
    mix_into(thrust, moment, gains[15], k_hat, scal[S_U_MAX], u)
    if kind == KIND_CASC:  # the prediction error uses what was applied
        loop_state[COLLECTIVE] = 0.25 * (u[0] + u[1] + u[2] + u[3])
    c[C_K_HAT] = k_hat
    copy_into(c[C_ACCEL], acc)
    copy_into(c[C_QUAT], quat)
    copy_into(c[C_OMEGA], omega)
    wrench = np.empty(4)  # T and M of what the mixer commands
    commanded_wrench_into(u, scal[S_K_NOMINAL], gains[14], cmd[CMD_ROTOR_THRUSTS], wrench)
    if throttles_mode:
        copy_into(cmd[CMD_THROTTLES], u)
    else:
        cmd[CMD_THROTTLES] = np.nan
    cmd[CMD_THRUST] = wrench[0]
    copy_into(cmd[CMD_MOMENT], wrench[1:4])
    cmd[CMD_THRUST_DESIRED] = thrust
