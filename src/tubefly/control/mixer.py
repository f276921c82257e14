"""Mixer: collective thrust and body moments -> rotor forces -> throttles (eq. 21).

X configuration, motors front-right, front-left, rear-left, rear-right (see
``tubefly.params.MOTOR_SPIN``). The throttle map is the flight software's *estimate*, a
linear ``throttle = F / k_hat`` (k_hat: N per unit throttle per rotor; the truth is
nonlinear and unknown to it). For the other actuator modes the same map turns forces
into the virtual throttle of ``NominalVehicle.command_map`` (limit ``u_max``, which may
be infinite when no rotor limit is known).

Saturation policy (keeps attitude authority): roll and pitch first, then collective
thrust, then yaw. The roll/pitch differential is kept whole when it fits in [0, F_max]
(scaled down only if its spread alone exceeds F_max); the collective is shifted into the
range it leaves; yaw gets the largest fraction of its demand that still fits.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tubefly.params import MOTOR_SPIN, motor_positions_m


def allocation_matrix(arm_length_m: float, yaw_torque_coefficient_m: float) -> np.ndarray:
    """A (4, 4) with [T, Mx, My, Mz] = A @ F for rotor forces F (N)."""
    xy = motor_positions_m(arm_length_m)
    return np.vstack([np.ones(4), xy[:, 1], -xy[:, 0], -MOTOR_SPIN * yaw_torque_coefficient_m])


@njit(cache=True)
def mix(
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
def commanded_wrench(
    u: np.ndarray, k_nominal: float, alloc: np.ndarray
) -> tuple[np.ndarray, float, np.ndarray]:
    """(rotor forces (4,) N, thrust N, moment (3,) N m) that the commands u (4,) ask for.

    Under the nominal linear map ``F = k_nominal * u``; ``alloc`` is
    :func:`allocation_matrix`. NaN commands give NaN.
    """
    forces = k_nominal * u
    wrench = alloc @ forces
    return forces, wrench[0], wrench[1:].copy()
