"""The quadrotor plant (truth), paper eqs. (17)-(21), integrated by fixed-step RK4.

Lopez, Slotine, How, "Robust Collision Avoidance via Sliding Control", ICRA 2018,
Sec. VI-A. The state is one flat float64 vector of 17 entries (the compiled kernels need
a flat vector; :class:`Plant` exposes it as a :class:`tubefly.types.State`):

    [0:3]   position r, m, W          [3:6]   velocity r_dot, m/s, W
    [6:10]  attitude q_a, [w,x,y,z]   [10:13] body rate omega^B, rad/s
    [13:17] rotor speeds, rad/s, motor order front-right, front-left, rear-left, rear-right

Neglected, as in the paper: blade flapping, rotor gyroscopic and inflow effects.
The ground is the plane z = 0: a landed vehicle rests on it (position r at z = 0) and
cannot sink into it; it lifts off when thrust exceeds its weight.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tubefly.params import MOTOR_SPIN, VehicleParams, motor_positions_m
from tubefly.types import GRAVITY_MPS2, State

N_STATE = 17
POS, VEL, QUAT, OMEGA, ROTOR = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 17)


# Layout of the scalar parameter vector of the compiled kernels (see Plant.__init__):
# mass, thrust and torque coefficients, rotor speed, idle, ESC lag, then the thrust
# efficiency of each rotor (1: healthy; an injected rotor fault lowers it).
P_MASS, P_KF, P_KAPPA, P_WMAX, P_IDLE, P_TAU, P_EFF = range(7)
N_SCALARS = P_EFF + 4


@njit(cache=True, inline="always")
def _esc_set_point(throttle: float, w_max: float, idle: float) -> float:
    """Rotor speed the ESC drives toward (rad/s), affine in the throttle clipped to [0, 1]."""
    if throttle < 0.0:  # saturation at 0 and 1 (a NaN passes through, to be caught)
        throttle = 0.0
    elif throttle > 1.0:
        throttle = 1.0
    return w_max * (idle + (1.0 - idle) * throttle)


@njit(cache=True, inline="always")
def _constants(
    throttle: np.ndarray,
    disturbance: np.ndarray,
    scalars: np.ndarray,
    inertia: np.ndarray,
    inertia_inv: np.ndarray,
    drag: np.ndarray,
    motor_xy: np.ndarray,
    spin: np.ndarray,
) -> tuple:
    """What the derivative holds fixed over a step, as one tuple of 46 floats.

    Per rotor i: k_f eff_i, its arm y_i and x_i, spin_i kappa; then the mass, J and J^-1
    (row by row), the drag, the disturbance, the ESC's lag and the four ESC set points.
    Floats in a tuple need no reference counts; the nine arrays they come from cost two
    atomic operations each on every evaluation of the derivative.
    """
    k_f, kappa = scalars[P_KF], scalars[P_KAPPA]
    w_max, idle = scalars[P_WMAX], scalars[P_IDLE]
    J, Ji, m = inertia, inertia_inv, motor_xy
    return (
        k_f * scalars[P_EFF], m[0, 1], m[0, 0], spin[0] * kappa,
        k_f * scalars[P_EFF + 1], m[1, 1], m[1, 0], spin[1] * kappa,
        k_f * scalars[P_EFF + 2], m[2, 1], m[2, 0], spin[2] * kappa,
        k_f * scalars[P_EFF + 3], m[3, 1], m[3, 0], spin[3] * kappa,
        scalars[P_MASS],
        J[0, 0], J[0, 1], J[0, 2], J[1, 0], J[1, 1], J[1, 2], J[2, 0], J[2, 1], J[2, 2],
        Ji[0, 0], Ji[0, 1], Ji[0, 2], Ji[1, 0], Ji[1, 1], Ji[1, 2], Ji[2, 0], Ji[2, 1], Ji[2, 2],
        drag[0], drag[1], drag[2],
        disturbance[0], disturbance[1], disturbance[2],
        scalars[P_TAU],
        _esc_set_point(throttle[0], w_max, idle),
        _esc_set_point(throttle[1], w_max, idle),
        _esc_set_point(throttle[2], w_max, idle),
        _esc_set_point(throttle[3], w_max, idle),
    )  # fmt: skip


@njit(cache=True, inline="always")
def _derivative_rows(src: np.ndarray, r: int, dst: np.ndarray, q: int, c: tuple) -> None:
    """dst[q] = f(src[r]): the time derivative of the 17-state, eqs. (17)-(21).

    ``c``: :func:`_constants` (throttle held). Written with scalars only (no
    temporaries): this is the innermost loop.
    """
    qw, qx, qy, qz = src[r, 6], src[r, 7], src[r, 8], src[r, 9]
    vx, vy, vz = src[r, 3], src[r, 4], src[r, 5]
    wx, wy, wz = src[r, 10], src[r, 11], src[r, 12]
    thrust = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(4):
        w_i = src[r, 13 + i]
        f = c[4 * i] * w_i * w_i  # eq. (21), truth: k_f w_i^2
        thrust += f
        mx += c[4 * i + 1] * f
        my -= c[4 * i + 2] * f
        mz -= c[4 * i + 3] * f
    # (17)-(18): r_ddot = (1/m) q (x) [0, 0, T] (x) q* - c |r_dot| r_dot - g + d
    a_t = thrust / c[16]
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    dst[q, 0] = vx
    dst[q, 1] = vy
    dst[q, 2] = vz
    dst[q, 3] = a_t * 2.0 * (qx * qz + qw * qy) - c[35] * speed * vx + c[38]
    dst[q, 4] = a_t * 2.0 * (qy * qz - qw * qx) - c[36] * speed * vy + c[39]
    dst[q, 5] = a_t * (1.0 - 2.0 * (qx * qx + qy * qy)) - c[37] * speed * vz + c[40] - GRAVITY_MPS2
    # (20): q_dot = 1/2 q (x) [0, omega]
    dst[q, 6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dst[q, 7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dst[q, 8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    dst[q, 9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    # (19): omega_dot = J^-1 (M - omega x J omega)
    jx = c[17] * wx + c[18] * wy + c[19] * wz
    jy = c[20] * wx + c[21] * wy + c[22] * wz
    jz = c[23] * wx + c[24] * wy + c[25] * wz
    tx = mx - (wy * jz - wz * jy)
    ty = my - (wz * jx - wx * jz)
    tz = mz - (wx * jy - wy * jx)
    for i in range(3):
        dst[q, 10 + i] = c[26 + 3 * i] * tx + c[27 + 3 * i] * ty + c[28 + 3 * i] * tz
    # ESC: first-order lag of rotor speed toward its affine-in-throttle set point
    for i in range(4):
        dst[q, 13 + i] = (c[42 + i] - src[r, 13 + i]) / c[41]


@njit(cache=True)
def derivative_into(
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
    """Write the time derivative of the 17-state into dx, eqs. (17)-(21), throttle held."""
    c = _constants(throttle, disturbance, scalars, inertia, inertia_inv, drag, motor_xy, spin)
    n = x.shape[0]
    _derivative_rows(x.reshape((1, n)), 0, dx.reshape((1, n)), 0, c)


@njit(cache=True, inline="always")
def on_ground(z: float, vz: float, az: float) -> bool:
    """Resting on the ground: at z <= 0 (m), not accelerating (az) or moving (vz) upward."""
    return z <= 0.0 and az <= 0.0 and vz <= 0.0


@njit(cache=True)
def rk4_step(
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
    c = _constants(throttle, disturbance, scalars, inertia, inertia_inv, drag, motor_xy, spin)
    # rows of work: k1, k2, k3, k4, then the state each is evaluated at
    for i in range(n):
        work[4, i] = x[i]
    _derivative_rows(work, 4, work, 0, c)
    for i in range(n):
        work[4, i] = x[i] + 0.5 * dt * work[0, i]
    _derivative_rows(work, 4, work, 1, c)
    for i in range(n):
        work[4, i] = x[i] + 0.5 * dt * work[1, i]
    _derivative_rows(work, 4, work, 2, c)
    for i in range(n):
        work[4, i] = x[i] + dt * work[2, i]
    _derivative_rows(work, 4, work, 3, c)
    grounded = on_ground(x[2], x[5], work[0, 5])
    for i in range(3):
        accel[i] = 0.0 if grounded else work[0, 3 + i]
    for i in range(n):
        x[i] += (dt / 6.0) * (work[0, i] + 2.0 * work[1, i] + 2.0 * work[2, i] + work[3, i])
    qn = math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
    for i in range(6, 10):
        x[i] /= qn
    if x[2] < 0.0:
        x[2] = 0.0
        for i in (3, 4, 5, 10, 11, 12):
            x[i] = 0.0


class Plant:
    """The true quadrotor: holds the 17-state and steps it with held throttles.

    Only the simulator loop, the sensors and the metrics may read it.
    """

    def __init__(self, vehicle: VehicleParams, position_m: np.ndarray, quat: np.ndarray) -> None:
        self.vehicle = vehicle
        rotors = vehicle.rotors
        scalars = np.zeros(N_SCALARS)
        scalars[P_MASS] = vehicle.body.mass_kg
        scalars[P_KF] = rotors.thrust_coefficient_N_per_radps2
        scalars[P_KAPPA] = rotors.yaw_torque_coefficient_m
        scalars[P_WMAX] = rotors.rotor_speed_max_radps
        scalars[P_IDLE] = rotors.idle_fraction
        scalars[P_TAU] = rotors.esc_time_constant_s
        scalars[P_EFF : P_EFF + 4] = 1.0
        self._args = (
            scalars,
            vehicle.inertia.copy(),
            np.linalg.inv(vehicle.inertia),
            vehicle.drag.copy(),
            motor_positions_m(rotors.arm_length_m),
            MOTOR_SPIN.astype(float),
        )
        self._work = np.zeros((5, N_STATE))
        self.x = np.zeros(N_STATE)
        self.x[POS] = position_m
        self.x[QUAT] = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
        # rotors spin at idle on the ground (throttle 0)
        self.x[ROTOR] = rotors.rotor_speed_max_radps * rotors.idle_fraction
        self.acceleration = np.zeros(3)

    def step(self, throttle: np.ndarray, disturbance: np.ndarray, dt: float) -> None:
        """Advance by dt (s) with throttle (4,) in [0, 1] and disturbance (3,) m/s^2, W."""
        if not disturbance.flags.writeable:  # numba compiles read-only arrays apart: one step
            disturbance = disturbance.copy()
        rk4_step(self.x, throttle, disturbance, dt, *self._args, self._work, self.acceleration)

    def set_rotor_efficiency(self, rotor: int, efficiency: float) -> None:
        """Scale rotor ``rotor``'s thrust and reaction torque by ``efficiency`` (fault, truth)."""
        if not 0 <= rotor < 4 or not 0.0 <= efficiency <= 1.0:
            raise ValueError(f"rotor {rotor}, efficiency {efficiency}: need 0..3 and [0, 1]")
        self._args[0][P_EFF + rotor] = efficiency

    @property
    def rotor_efficiency(self) -> np.ndarray:
        """(4,) thrust efficiency of each rotor (1: healthy)."""
        return self._args[0][P_EFF : P_EFF + 4].copy()

    def derivative(self, throttle: np.ndarray, disturbance: np.ndarray) -> np.ndarray:
        """The state derivative at the current state (for tests and linearisation)."""
        dx = np.empty(N_STATE)
        derivative_into(self.x, throttle, disturbance, *self._args, dx)
        return dx

    @property
    def state(self) -> State:
        """The true state as a :class:`State` (copies)."""
        x = self.x
        return State(
            position=x[POS].copy(),
            velocity=x[VEL].copy(),
            quat=x[QUAT].copy(),
            omega=x[OMEGA].copy(),
            acceleration=self.acceleration.copy(),
        )

    @property
    def rotor_speed(self) -> np.ndarray:
        """(4,) rad/s."""
        return self.x[ROTOR].copy()
