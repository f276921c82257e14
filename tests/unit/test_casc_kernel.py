"""CASC's in-place step against the array code it replaced: the same bits.

``casc_step_arrays`` is the step as it was (the ``sliding`` laws applied to whole
vectors); :func:`~tubefly.control.casc.casc_update` repeats its operations per axis
without temporaries. Random states, estimates and references, first calls and later
ones, with and without the budget and the bandwidth limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from tubefly.control.casc import (
    ACCEL_F,
    B_INV,
    BOUND,
    COLLECTIVE,
    E_P,
    K_HOLD,
    K_USED,
    L_HAT,
    PHI,
    PHI_DOT,
    PHI_TARGET,
    U_F,
    U_LAGGED,
    U_R,
    Y_F,
    CascGains,
    CascPositionLoop,
    S,
    U,
    casc_step,
)
from tubefly.control.sliding import (
    b_inv_rate_composite,
    boundary_layer_distance,
    control_bracket,
    control_law,
    euler_step,
    gain_for_moving_layer,
    l_rate_composite,
    prediction_error,
    rate_limit_phi,
    robust_gain,
    sliding_variable,
    tracking_error,
    uncertainty_budget,
)
from tubefly.params import Mismatch, NominalVehicle, VehicleParams
from tubefly.types import GRAVITY_MPS2


@njit(cache=True)
def casc_step_arrays(
    state: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    quat: np.ndarray,
    acceleration: np.ndarray,
    ref_position: np.ndarray,
    ref_velocity: np.ndarray,
    ref_acceleration: np.ndarray,
    dt: float,
    lam: np.ndarray,
    K: np.ndarray,
    drag_nominal: np.ndarray,
    rates: np.ndarray,
    limits: np.ndarray,
    filters: np.ndarray,
    budget: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The array code casc_update replaced (sliding's laws on whole vectors)."""
    x = state.copy()
    gamma_b, gamma_pb, gamma_c, gamma_pc, phi_rate_max = (
        rates[0],
        rates[1],
        rates[2],
        rates[3],
        rates[4],
    )
    speed = math.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
    # regressor of (7): f - f_bar = c . Y, Y_i = -|v| v_i; nominal drag goes in f_bar
    Y = (-speed * velocity).reshape(3, 1)
    f_bar = drag_nominal * Y[:, 0]
    f_bar[2] -= GRAVITY_MPS2
    l_hat = x[L_HAT].reshape(3, 1)
    if dt > 0.0:
        # composite adaptation (14)-(16) over the last period, with filtered signals
        qw, qx, qy, qz = quat[0], quat[1], quat[2], quat[3]
        z_body = np.array(
            [2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)]
        )
        # the collective the mixer applied (after its limits), else the commanded one
        collective = x[COLLECTIVE] if np.isfinite(x[COLLECTIVE]) else x[U] @ z_body
        u_applied = collective * z_body
        x[U_LAGGED] += (dt / (filters[1] + dt)) * (u_applied - x[U_LAGGED])
        alpha = dt / (filters[0] + dt)
        x[ACCEL_F] += alpha * ((acceleration - f_bar) - x[ACCEL_F])
        x[Y_F] += alpha * (Y[:, 0] - x[Y_F])
        x[U_F] += alpha * (x[U_LAGGED] - x[U_F])
        Y_f = x[Y_F].reshape(3, 1)
        e_p = prediction_error(l_hat, Y_f, x[B_INV], x[ACCEL_F], 0.0, x[U_F])
        s_delta = boundary_layer_distance(x[S], x[PHI])
        b_rate = np.sum(
            b_inv_rate_composite(x[U_R], s_delta, x[ACCEL_F], 0.0, e_p, gamma_b, gamma_pb)
        )
        l_rate = l_rate_composite(Y_f, s_delta, e_p, gamma_c, gamma_pc)
        x[B_INV] = euler_step(x[B_INV], b_rate, dt, limits[0], limits[1])
        l_hat = euler_step(l_hat, l_rate, dt, limits[2], limits[3])
        x[L_HAT] = l_hat[:, 0]
        x[E_P] = e_p
    else:
        x[ACCEL_F] = acceleration - f_bar
        x[Y_F] = Y[:, 0]
        x[U_F] = x[B_INV] * x[ACCEL_F] - x[L_HAT] * Y[:, 0]
        x[U_LAGGED] = x[U_F]
    x[COLLECTIVE] = np.nan
    # (3); K from the budget (F + D + eta) / beta_min
    x_err, x_err_dot = tracking_error(position, velocity, ref_position, ref_velocity)
    s = sliding_variable(x_err, x_err_dot, lam)
    u0 = ref_acceleration - lam * x_err_dot - f_bar
    F_bound, beta_min = uncertainty_budget(
        Y, u0, l_hat, x[B_INV], budget[2], budget[3], budget[0], budget[1]
    )
    K_use = K
    omega_max = budget[9:12]
    if budget[5] > 0.0:
        K_b = budget[5] * robust_gain(F_bound, budget[6:9], budget[4], beta_min)
        # held at its recent peak, falling at most omega_max * phi_rate_max (more gain is
        # always admissible): with the Phi floor below, K/Phi stays omega_max instead of
        # following the noise of u0 (the lambda x~_dot term)
        for i in range(3):
            if dt > 0.0 and omega_max[i] > 0.0:
                K_b[i] = max(K_b[i], x[K_HOLD.start + i] - omega_max[i] * phi_rate_max * dt)
        x[K_HOLD] = K_b
        K_use = np.maximum(K, K_b)
    # Phi: rate-limited toward its target, but never thinner than K / omega_max (the
    # boundary layer's bandwidth limit); growing is safe at once (|s| <= Phi stays true)
    phi0 = x[PHI].copy()
    target = x[PHI_TARGET].copy()
    for i in range(3):
        if omega_max[i] > 0.0:
            floor = K_use[i] / omega_max[i]
            target[i] = max(target[i], floor)
            phi0[i] = max(phi0[i], floor)
    if dt > 0.0:
        # the exact step of the tube z_dot = -lambda z + Phi, Phi linear over the step
        phi, phi_dot = rate_limit_phi(phi0, target, phi_rate_max, dt)
        z_inf0 = phi0 / lam - phi_dot / lam**2
        x[BOUND] = z_inf0 + phi_dot * dt / lam + (x[BOUND] - z_inf0) * np.exp(-lam * dt)
        x[PHI] = phi
        x[PHI_DOT] = phi_dot
    else:
        x[BOUND] = np.maximum(x[BOUND], phi0 / lam)
        x[PHI] = phi0
    # (5)/(13) with the moving-layer gain
    K_eff = gain_for_moving_layer(K_use, x[PHI_DOT], beta_min)
    u_r = control_bracket(ref_acceleration, x_err_dot, f_bar, s, x[PHI], K_eff, lam)
    u = control_law(l_hat, Y, x[B_INV], u_r)
    x[S] = s
    x[U_R] = u_r
    x[U] = u
    x[K_USED] = K_eff
    return u / x[B_INV], x  # desired specific thrust a = b_hat u


@pytest.mark.parametrize(
    "gains",
    [
        CascGains(),
        CascGains(budget_gain=0.0),
        CascGains(bandwidth_max_radps=np.zeros(3), budget_gain=1.5),
    ],
)
def test_casc_update_is_the_array_code(gains: CascGains, vehicle: VehicleParams) -> None:
    loop = CascPositionLoop(NominalVehicle.from_truth(vehicle, Mismatch()), gains)
    args = (
        loop._lam, loop._K, loop.drag_nominal, loop._rates, loop._limits, loop._filters,
        loop._budget,
    )  # fmt: skip
    rng = np.random.default_rng(7)
    for trial in range(40):
        state = loop.state.copy()
        state[:COLLECTIVE] += 0.3 * rng.standard_normal(COLLECTIVE)
        state[PHI] = np.abs(state[PHI]) + 0.05
        state[PHI_TARGET] = np.abs(state[PHI_TARGET]) + 0.05
        state[B_INV] = abs(state[B_INV]) + 0.01
        for step in range(30):
            q = rng.standard_normal(4)
            q /= np.linalg.norm(q)
            p, v, acc, rp, rv, ra = (rng.standard_normal(3) * 3.0 for _ in range(6))
            dt = 0.0 if step == 0 else float(rng.choice([0.002, 0.001, 0.0137]))
            if step % 3 == 1:
                state[COLLECTIVE] = rng.uniform(0.2, 0.8)
            a_ref, x_ref = casc_step_arrays(state, p, v, q, acc, rp, rv, ra, dt, *args)
            a_new, x_new = casc_step(state, p, v, q, acc, rp, rv, ra, dt, *args)
            assert np.array_equal(a_ref, a_new, equal_nan=True), (trial, step)
            assert np.array_equal(x_ref, x_new, equal_nan=True), (trial, step)
            state = x_new
