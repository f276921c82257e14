"""CASC's uncertainty budget: the K that makes the layer invariant, with the shipped gains.

For every plant inside the declared bounds (thrust gain b, unknown drag a, |d| <= D) and
every estimate inside its projection bounds, outside the layer s_dot sgn(s) <= -eta
(Slotine & Li sec. 7.1.3; docs/adaptation_laws.md sec. 8). And the composite laws with
the shipped rates keep V (9) non-increasing (docs/adaptation_laws.md sec. 4).
"""

import numpy as np
import pytest

from tubefly.control.casc import B_INV, L_HAT, CascGains, CascPositionLoop
from tubefly.control.sliding import (
    b_inv_rate_composite,
    boundary_layer_distance,
    control_bracket,
    control_law,
    l_rate_composite,
    prediction_error,
    robust_gain,
    uncertainty_budget,
)
from tubefly.params import Mismatch, NominalVehicle, VehicleParams
from tubefly.types import GRAVITY_MPS2, Reference, State

N_STATES = 2000


def test_budget_gain_makes_the_layer_attractive_for_every_plant_in_the_bounds() -> None:
    """Generic core, 3 axes, one shared b: the corners and random plants inside the box."""
    rng = np.random.default_rng(3)
    a_lo, a_hi, b_lo, b_hi, D, eta, lam, phi = 0.0, 0.12, 12.0, 30.0, 3.0, 0.2, 3.0, 0.5
    worst = -np.inf
    for _ in range(N_STATES):
        Y = rng.normal(0.0, 10.0, (3, 1))
        x_err_dot, x_ddot_d = rng.normal(0, 1, 3), rng.normal(0, 4, 3)
        f_bar = np.array([0.0, 0.0, -GRAVITY_MPS2])
        s = rng.choice([-1.0, 1.0], 3) * rng.uniform(phi, 3.0 * phi, 3)  # outside
        b_inv_hat = rng.uniform(1.0 / b_hi, 1.0 / b_lo)
        l_hat = rng.uniform(a_lo / b_hi, a_hi / b_lo, (3, 1))
        u0 = x_ddot_d - lam * x_err_dot - f_bar
        F, beta_min = uncertainty_budget(Y, u0, l_hat, b_inv_hat, a_lo, a_hi, b_lo, b_hi)
        K = robust_gain(F, D, eta, beta_min)
        u = control_law(
            l_hat, Y, b_inv_hat, control_bracket(x_ddot_d, x_err_dot, f_bar, s, phi, K, lam)
        )
        for a, b in ((a_lo, b_lo), (a_hi, b_lo), (a_lo, b_hi), (a_hi, b_hi), (None, None)):
            a = rng.uniform(a_lo, a_hi, 3) if a is None else np.full(3, a)
            b = rng.uniform(b_lo, b_hi) if b is None else b
            d = -np.sign(s) * D  # the disturbance pushing outward, at its bound
            x_ddot = f_bar + a * Y[:, 0] + b * u + d
            s_dot = x_ddot - x_ddot_d + lam * x_err_dot
            worst = max(worst, float(np.max(s_dot * np.sign(s))))
    assert worst <= -eta + 1e-9, worst


@pytest.fixture
def loop(vehicle: VehicleParams) -> CascPositionLoop:
    return CascPositionLoop(NominalVehicle.from_truth(vehicle, Mismatch()))


def test_shipped_quadrotor_loop_keeps_the_layer_for_every_plant_in_the_bounds(
    loop: CascPositionLoop,
) -> None:
    """The compiled casc_step with CascGains(): random states, estimates and plants."""
    g = loop.gains
    rng = np.random.default_rng(7)
    bi_lo, bi_hi = (r * loop.b_inv_nominal for r in g.b_inv_bounds_ratio)
    b_lo, b_hi = 1.0 / bi_hi, 1.0 / bi_lo
    a_lo, a_hi = g.drag_bounds_per_m
    eta, D = g.eta_mps2, np.asarray(g.D_mps2)
    worst, checked = -np.inf, 0
    for _ in range(N_STATES):
        loop.reset()
        b_inv_hat = rng.uniform(bi_lo, bi_hi)
        loop.state[B_INV] = b_inv_hat
        loop.state[L_HAT] = rng.uniform(a_lo * bi_lo, a_hi * bi_hi, 3)
        v = rng.normal(0.0, 3.0, 3)
        est = State(rng.normal(0, 0.2, 3), v, np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3))
        ref = Reference(
            np.zeros(3),
            v + rng.normal(0, 0.5, 3),
            rng.normal(0, 3, 3),
            np.zeros(3),
            np.zeros(3),
            0.0,
            0.0,
        )
        a_cmd, _, _, _ = loop.step(0.0, est, ref, 0.0)
        s, phi = loop.diagnostics()["casc_s_mps"], loop.phi
        u = a_cmd * b_inv_hat  # the throttle vector CASC asks for
        Y = -np.linalg.norm(v) * v
        for _ in range(4):
            b = rng.choice([b_lo, b_hi, rng.uniform(b_lo, b_hi)])
            a = rng.choice([a_lo, a_hi], 3)
            d = -np.sign(s) * D
            r_ddot = b * u + a * Y + np.array([0.0, 0.0, -GRAVITY_MPS2]) + d  # (17), per axis
            s_dot = r_ddot - ref.acceleration + g.lam * (v - ref.velocity)
            out = np.abs(s) > phi
            if out.any():
                checked += 1
                worst = max(worst, float(np.max((s_dot * np.sign(s))[out])))
    assert checked > 1000
    assert worst <= -eta + 1e-6, worst


def test_composite_laws_with_the_shipped_rates_keep_v_non_increasing() -> None:
    """V_dot = -sum K|s_Delta| - rho b sum e_p^2 (d = 0) for CascGains()' own rates."""
    g = CascGains()
    rho = g.composite_ratio()
    assert rho == pytest.approx(6.0)  # one ratio: gamma_pb/gamma_b = gamma_pc/gamma_c
    rng = np.random.default_rng(11)
    lam, phi, K = np.asarray(g.lam), np.asarray(g.phi), np.full(3, 5.0)
    worst = -np.inf
    for _ in range(N_STATES):
        b = rng.uniform(12.0, 30.0)
        a = rng.uniform(0.0, 0.12, (3, 1))
        l_hat = rng.uniform(0.0, 0.01, (3, 1))
        b_inv_hat = rng.uniform(1 / 30.0, 1 / 12.0)
        Y = rng.normal(0.0, 10.0, (3, 1))
        f_bar = np.array([0.0, 0.0, -GRAVITY_MPS2])
        x_err_dot, x_ddot_d = rng.normal(0, 1, 3), rng.normal(0, 4, 3)
        s = rng.normal(0.0, 1.0, 3)
        u_r = control_bracket(x_ddot_d, x_err_dot, f_bar, s, phi, K, lam)
        u = control_law(l_hat, Y, b_inv_hat, u_r)
        x_ddot = f_bar + (a * Y)[:, 0] + b * u  # d = 0
        s_dot = x_ddot - x_ddot_d + lam * x_err_dot
        s_delta = boundary_layer_distance(s, phi)
        e_p = prediction_error(l_hat, Y, b_inv_hat, x_ddot, f_bar, u)
        b_rate = np.sum(
            b_inv_rate_composite(u_r, s_delta, x_ddot, f_bar, e_p, g.gamma_b, g.gamma_pb)
        )
        l_rate = l_rate_composite(Y, s_delta, e_p, g.gamma_c, g.gamma_pc)
        l_err, b_err = l_hat - a / b, b_inv_hat - 1.0 / b
        v_dot = float(
            s_delta @ s_dot
            + b * np.sum(l_err * l_rate) / g.gamma_c
            + b * b_err * b_rate / g.gamma_b
        )
        bound = -float(K @ np.abs(s_delta)) - rho * b * float(e_p @ e_p)
        worst = max(worst, v_dot - bound)
    assert worst <= 1e-9 * 100, worst


def test_reaching_time_and_the_stated_budget(loop: CascPositionLoop) -> None:
    g = loop.gains
    assert loop.reaching_time_s(np.array([0.1, -0.2, 0.3])) == 0.0
    assert loop.reaching_time_s(np.array([0.0, -1.5, 0.0])) == pytest.approx(1.0 / g.eta_mps2)
    budget = loop.budget()
    assert budget["budget_D_xy_mps2"] == 3.0 and budget["budget_eta_mps2"] == g.eta_mps2
    assert budget["budget_thrust_gain_ratio_min"] == pytest.approx(0.5)
    assert budget["budget_thrust_gain_ratio_max"] == pytest.approx(1.25)
    # hover, nominal estimates: (D + eta)/beta_min horizontally, + eps g vertically
    np.testing.assert_allclose(g.hover_gain(), [6.4, 6.4, (0.5 * GRAVITY_MPS2 + 1.2) / 0.5])
