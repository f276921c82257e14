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


@njit(cache=True, inline="always")  # inlined into rk4_step: no per-call reference counts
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
def on_ground(x: np.ndarray, dx: np.ndarray) -> bool:
    """Resting on the ground: at z <= 0 and not accelerating or moving upward."""
    return x[2] <= 0.0 and dx[5] <= 0.0 and x[5] <= 0.0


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
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    p, J, J_inv, c = scalars, inertia, inertia_inv, drag
    derivative_into(x, throttle, disturbance, p, J, J_inv, c, motor_xy, spin, k1)
    for i in range(n):
        xs[i] = x[i] + 0.5 * dt * k1[i]
    derivative_into(xs, throttle, disturbance, p, J, J_inv, c, motor_xy, spin, k2)
    for i in range(n):
        xs[i] = x[i] + 0.5 * dt * k2[i]
    derivative_into(xs, throttle, disturbance, p, J, J_inv, c, motor_xy, spin, k3)
    for i in range(n):
        xs[i] = x[i] + dt * k3[i]
    derivative_into(xs, throttle, disturbance, p, J, J_inv, c, motor_xy, spin, k4)
    grounded = on_ground(x, k1)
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
