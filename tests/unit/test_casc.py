"""CASC position loop: the tube interface with a moving boundary layer.

The moving-layer tests run without the bandwidth limit (``bandwidth_max_radps = 0``), so
Phi follows ``set_phi`` alone; the limit's own floor K / omega_max is tested last.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tubefly.control.casc import CascGains, CascPositionLoop
from tubefly.params import Mismatch, NominalVehicle, VehicleParams
from tubefly.types import Reference, State

DT = 0.002


@pytest.fixture
def loop(vehicle: VehicleParams) -> CascPositionLoop:
    nominal = NominalVehicle.from_truth(vehicle, Mismatch())
    p = CascPositionLoop(nominal, CascGains(bandwidth_max_radps=np.zeros(3)))
    p.step(0.0, HOVER, REF, 0.0)
    return p


HOVER = State(
    np.array([0.0, 0, 2]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3)
)
REF = Reference(np.array([0.0, 0, 2]), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0)


def run(loop: CascPositionLoop, seconds: float) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for _ in range(round(seconds / DT)):
        loop.step(0.0, HOVER, REF, DT)
        out.append((loop.phi.copy(), loop.bound_m()))
    return out


def test_constant_phi_gives_phi_over_lambda(loop: CascPositionLoop) -> None:
    np.testing.assert_allclose(loop.bound_m(), loop.phi / loop.gains.lam)
    run(loop, 1.0)
    np.testing.assert_allclose(loop.bound_m(), 0.5 / 3.0, rtol=1e-12)


def test_phi_moves_at_most_its_rate_limit(loop: CascPositionLoop) -> None:
    loop.set_phi(2.0)
    trace = np.array([phi for phi, _ in run(loop, 4.0)])
    steps = np.diff(trace[:, 0])
    assert steps.max() <= loop.gains.phi_rate_max * DT * (1 + 1e-9)
    assert trace[-1, 0] == pytest.approx(2.0)


def test_bound_is_the_solution_of_z_dot_equals_minus_lambda_z_plus_phi(loop) -> None:
    lam = loop.gains.lam[0]
    loop.set_phi(2.0)
    grow = run(loop, 6.0)
    loop.set_phi(0.5)
    shrink = run(loop, 6.0)
    phis = np.array([p[0] for p, _ in grow + shrink])
    bounds = np.array([b[0] for _, b in grow + shrink])
    # reference: an independent ODE solve of z_dot = -lambda z + Phi(t), Phi piecewise linear
    ts = DT * np.arange(len(phis) + 1)
    phi_t = np.concatenate([[0.5], phis])
    sol = solve_ivp(
        lambda t, z: -lam * z + np.interp(t, ts, phi_t),
        (0.0, ts[-1]),
        [0.5 / lam],
        t_eval=ts[1:],
        rtol=1e-10,
        atol=1e-12,
        max_step=DT,
    )
    zs = sol.y[0]
    np.testing.assert_allclose(bounds, zs, atol=1e-6)
    n = len(grow)
    assert (bounds[:n] <= phis[:n] / lam + 1e-12).all()  # growing Phi: the tube lags below
    assert (bounds[n:] >= phis[n:] / lam - 1e-12).all()  # shrinking Phi: it lags above
    assert bounds[n - 1] == pytest.approx(2.0 / lam, rel=1e-3)


def test_shrinking_phi_raises_the_robustness_gain(loop: CascPositionLoop) -> None:
    """K_eff = K_budget + max(0, -Phi_dot) / beta_min, beta_min = b_lo b_inv_hat (0.5 here)."""
    loop.set_phi(2.0)
    run(loop, 4.0)
    loop.set_phi(0.5)
    run(loop, 0.1)
    assert loop.b_inv_hat == pytest.approx(loop.b_inv_nominal)  # at rest: nothing learnt
    beta_min = 1.0 / loop.gains.b_inv_bounds_ratio[1]
    K_eff = loop.diagnostics()["casc_K_mps2"]
    expected = loop.gains.hover_gain() + loop.gains.phi_rate_max / beta_min
    np.testing.assert_allclose(K_eff, expected, rtol=1e-9)


def test_phi_is_never_thinner_than_k_over_the_bandwidth_limit(vehicle: VehicleParams) -> None:
    """Shipped gains: Phi >= K / omega_max at once, and the tube follows continuously."""
    loop = CascPositionLoop(NominalVehicle.from_truth(vehicle, Mismatch()))
    loop.step(0.0, HOVER, REF, 0.0)
    g = loop.gains
    K = loop.diagnostics()["casc_K_mps2"]  # at rest: the budget's K at hover
    np.testing.assert_allclose(K, g.hover_gain())
    floor = g.hover_gain() / g.bandwidth_max_radps
    assert (floor > g.phi).all()  # the declared uncertainty needs more than Phi = 0.5
    np.testing.assert_allclose(loop.phi, floor)
    np.testing.assert_allclose(loop.bound_m(), floor / g.lam)
    loop.set_phi(2.0)  # a thicker target is taken, rate-limited
    run(loop, 1.0)
    np.testing.assert_allclose(loop.phi, np.minimum(2.0, floor + g.phi_rate_max * 1.0))
