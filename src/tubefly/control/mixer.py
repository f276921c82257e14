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
def mix_into(
    thrust_N: float,
    moment_Nm: np.ndarray,
    alloc_inv: np.ndarray,
    k_hat: float,
    u_max: float,
    out: np.ndarray,
) -> None:
    """:func:`mix` into ``out`` (4,), on scalars (no temporaries; the same arithmetic)."""
    m0, m1, m2 = moment_Nm[0], moment_Nm[1], moment_Nm[2]
    if not (np.isfinite(thrust_N) and np.isfinite(m0) and np.isfinite(m1)):
        out[:] = np.nan  # let the loop see the failure, never hide it
        return
    if not (np.isfinite(m2) and np.isfinite(k_hat)):
        out[:] = np.nan
        return
    f_max = k_hat * u_max  # force at full throttle under the estimated linear map
    # rotor i's roll/pitch force alloc_inv[i, 1] M_x + alloc_inv[i, 2] M_y and yaw force
    # alloc_inv[i, 3] M_z, each times its scale (1, or the shrink of a spread too wide
    # for f_max with yaw dropped: x 0.0, as the array code did)
    rp_scale, yaw_scale = 1.0, 1.0
    rp_max, rp_min = -np.inf, np.inf
    for i in range(4):
        rp = alloc_inv[i, 1] * m0 + alloc_inv[i, 2] * m1
        rp_max, rp_min = max(rp_max, rp), min(rp_min, rp)
    spread = rp_max - rp_min
    if spread > f_max:
        rp_scale, yaw_scale = f_max / spread, 0.0
        rp_max, rp_min = -np.inf, np.inf
        for i in range(4):
            rp = (alloc_inv[i, 1] * m0 + alloc_inv[i, 2] * m1) * rp_scale
            rp_max, rp_min = max(rp_max, rp), min(rp_min, rp)
    lo = -rp_min
    hi = f_max - rp_max
    per_motor = min(max(0.25 * thrust_N, lo), hi)  # X frame: T shared equally
    scale = 1.0
    for i in range(4):
        base = per_motor + (alloc_inv[i, 1] * m0 + alloc_inv[i, 2] * m1) * rp_scale
        yaw = (alloc_inv[i, 3] * m2) * yaw_scale
        if yaw > 0.0:
            room = f_max - base
            if yaw * scale > room:
                scale = max(room, 0.0) / yaw
        elif yaw < 0.0:
            room = base
            if -yaw * scale > room:
                scale = max(room, 0.0) / -yaw
    for i in range(4):
        base = per_motor + (alloc_inv[i, 1] * m0 + alloc_inv[i, 2] * m1) * rp_scale
        yaw = (alloc_inv[i, 3] * m2) * yaw_scale
        throttle = (base + scale * yaw) / k_hat
        if throttle < 0.0:
            throttle = 0.0
        elif throttle > u_max:
            throttle = u_max
        out[i] = throttle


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
    out = np.empty(4)
    mix_into(thrust_N, moment_Nm, alloc_inv, k_hat, u_max, out)
    return out


@njit(cache=True)
def commanded_wrench_into(
    u: np.ndarray,
    k_nominal: float,
    alloc: np.ndarray,
    forces_out: np.ndarray,
    wrench_out: np.ndarray,
) -> None:
    """:func:`commanded_wrench` into ``forces_out`` (4,) and ``wrench_out`` (4,: T, M)."""
    for i in range(4):
        forces_out[i] = k_nominal * u[i]
    np.dot(alloc, forces_out, wrench_out)


@njit(cache=True)
def commanded_wrench(
    u: np.ndarray, k_nominal: float, alloc: np.ndarray
) -> tuple[np.ndarray, float, np.ndarray]:
    """(rotor forces (4,) N, thrust N, moment (3,) N m) that the commands u (4,) ask for.

    Under the nominal linear map ``F = k_nominal * u``; ``alloc`` is
    :func:`allocation_matrix`. NaN commands give NaN.
    """
    forces, wrench = np.empty(4), np.empty(4)
    commanded_wrench_into(u, k_nominal, alloc, forces, wrench)
    return forces, wrench[0], wrench[1:].copy()
