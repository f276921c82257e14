"""Facts about the CASC core (paper Sec. IV) and its 1-DOF closed loop."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tubefly.control import sliding as sl
from tubefly.demos.sliding_1dof import (
    Gains1Dof,
    Model1Dof,
    Plant1Dof,
    SumOfSines,
    simulate_1dof,
)
from tubefly.errors import ConfigError

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
finite = st.floats(-10.0, 10.0, allow_nan=False)

# --------------------------------------------------------------------------------------
# Closed forms: (3), sat, (8), (13)
# --------------------------------------------------------------------------------------


def test_sliding_variable_closed_form() -> None:
    x_err, x_err_dot = sl.tracking_error(
        np.array([1.0, -2.0]), np.array([0.5, 0.0]), np.array([0.5, -1.0]), np.array([1.0, 2.0])
    )
    np.testing.assert_allclose(x_err, [0.5, -1.0])
    np.testing.assert_allclose(x_err_dot, [-0.5, -2.0])
    # s = x~_dot + lambda x~ (3), lambda = 3
    np.testing.assert_allclose(sl.sliding_variable(x_err, x_err_dot, 3.0), [1.0, -5.0])
    assert sl.sliding_variable(0.2, -0.1, 2.0) == pytest.approx(0.3)


def test_sat_and_s_delta_closed_form() -> None:
    z = np.array([-3.0, -1.0, -0.25, 0.0, 0.5, 1.0, 7.0])
    np.testing.assert_array_equal(sl.sat(z), [-1.0, -1.0, -0.25, 0.0, 0.5, 1.0, 1.0])
    phi = 0.5
    s = np.array([-2.0, -0.5, -0.1, 0.0, 0.3, 0.5, 0.8])
    # (8): zero inside the layer, signed distance outside
    np.testing.assert_allclose(
        sl.boundary_layer_distance(s, phi), [-1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3], atol=1e-15
    )
    assert sl.tube_half_width(0.2, 4.0) == pytest.approx(0.05)


@SETTINGS
@given(s=finite, phi=st.floats(1e-3, 5.0))
def test_s_delta_is_distance_to_layer(s: float, phi: float) -> None:
    sd = sl.boundary_layer_distance(s, phi)
    assert abs(sd) == pytest.approx(max(0.0, abs(s) - phi), abs=1e-12)
    assert sd * s >= 0.0
    if abs(s) <= phi:
        assert sd == 0.0  # exactly: the dead zone of the tracking laws


def test_control_law_closed_form() -> None:
    # one axis, two parameters: u = -l.Y + b_inv (x_ddot_d - lam x~_dot - f_bar - K sat(s/Phi))
    s = np.array([0.05])  # inside the layer: sat = s/Phi = 0.5
    u_r = sl.control_bracket(
        np.array([1.0]), np.array([0.2]), np.array([-9.81]), s, np.array([0.1]), 2.0, 4.0
    )
    np.testing.assert_allclose(u_r, [1.0 - 0.8 + 9.81 - 1.0])
    u = sl.control_law(np.array([[0.5, -1.0]]), np.array([[2.0, 3.0]]), np.array([0.25]), u_r)
    np.testing.assert_allclose(u, [-(1.0 - 3.0) + 0.25 * 9.01])


# --------------------------------------------------------------------------------------
# The derived signs: V (9) along the closed loop, in closed form, several axes
# --------------------------------------------------------------------------------------


def _closed_loop_v_dot(
    rng: np.random.Generator, composite: bool, phi_dot: float, d_scale: float
) -> dict[str, np.ndarray | float]:
    """V_dot (9) of 3 axes x 2 params, per-axis b, computed from the plant (2), (7)."""
    n, p = 3, 2
    b = rng.uniform(0.5, 3.0, n)
    a = rng.normal(size=(n, p))
    l_hat = rng.normal(size=(n, p))
    b_inv_hat = rng.uniform(0.2, 2.0, n)
    Y = rng.normal(size=(n, p))
    f_bar = rng.normal(size=n)
    x_err = rng.normal(size=n)
    x_err_dot = rng.normal(size=n)
    x_ddot_d = rng.normal(size=n)
    d = d_scale * rng.normal(size=n)
    lam, K, phi, rho = 2.0, 0.7, 0.3, 1.5
    gamma = rng.uniform(0.5, 2.0, (n, p))
    gamma_b = rng.uniform(0.5, 2.0, n)

    s = sl.sliding_variable(x_err, x_err_dot, lam)
    K_eff = sl.gain_for_moving_layer(K, phi_dot, 1.0)
    u_r = sl.control_bracket(x_ddot_d, x_err_dot, f_bar, s, phi, K_eff, lam)
    u = sl.control_law(l_hat, Y, b_inv_hat, u_r)
    x_ddot = f_bar + np.sum(a * Y, axis=1) + b * u + d  # plant (2) with (7)
    s_dot = x_ddot - x_ddot_d + lam * x_err_dot
    s_delta = sl.boundary_layer_distance(s, phi)
    e_p = sl.prediction_error(l_hat, Y, b_inv_hat, x_ddot, f_bar, u)
    if composite:
        l_dot = sl.l_rate_composite(Y, s_delta, e_p, gamma, rho * gamma)
        b_dot = sl.b_inv_rate_composite(u_r, s_delta, x_ddot, f_bar, e_p, gamma_b, rho * gamma_b)
    else:
        l_dot = sl.l_rate_tracking(Y, s_delta, gamma)
        b_dot = sl.b_inv_rate_tracking(u_r, s_delta, gamma_b)
    l_err = l_hat - a / b[:, None]
    b_err = b_inv_hat - 1.0 / b
    # d(s_Delta^2/2)/dt = s_Delta (s_dot - Phi_dot sgn s); then the parameter terms of (9)
    v_dot_s = np.sum(s_delta * (s_dot - phi_dot * np.sign(s)))
    v_dot_par = np.sum(b * np.sum(l_err * l_dot / gamma, axis=1)) + np.sum(
        b * b_err * b_dot / gamma_b
    )
    return {
        "v_dot": v_dot_s + v_dot_par,
        "v_dot_s": v_dot_s,
        "v_dot_par": v_dot_par,
        "s_delta": s_delta,
        "K_eff": K_eff,
        "e_p": e_p,
        "b": b,
        "d": d,
        "rho": rho,
    }


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), phi_dot=st.floats(-2.0, 2.0))
def test_tracking_laws_give_v_dot_of_the_derivation(seed: int, phi_dot: float) -> None:
    c = _closed_loop_v_dot(np.random.default_rng(seed), False, phi_dot, 1.0)
    sd = c["s_delta"]
    expected = np.sum(-(c["K_eff"] + phi_dot) * np.abs(sd) + c["d"] * sd)
    assert c["v_dot"] == pytest.approx(expected, rel=1e-9, abs=1e-9)
    # hence V_dot <= -(K - D)|s_Delta| with K_eff = K + max(0, -Phi_dot), K = 0.7
    assert c["v_dot"] <= np.sum(-(0.7 - np.abs(c["d"])) * np.abs(sd)) + 1e-9


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), phi_dot=st.floats(-2.0, 2.0))
def test_composite_laws_add_minus_rho_b_e_p_squared(seed: int, phi_dot: float) -> None:
    c = _closed_loop_v_dot(np.random.default_rng(seed), True, phi_dot, 0.0)
    expected = np.sum(
        -(c["K_eff"] + phi_dot) * np.abs(c["s_delta"]) - c["rho"] * c["b"] * c["e_p"] ** 2
    )
    assert c["v_dot"] == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert c["v_dot"] <= 1e-9


def test_printed_signs_of_10_12_would_increase_v() -> None:
    # The printed (10)-(12) are the derived laws with s_Delta -> -s_Delta: they flip the
    # parameter terms of V_dot, which then no longer cancel and make V grow.
    rng = np.random.default_rng(1)
    grows = 0
    for _ in range(200):
        c = _closed_loop_v_dot(rng, False, 0.0, 0.0)
        assert c["v_dot"] <= 1e-9  # derived signs
        grows += c["v_dot_s"] - c["v_dot_par"] > 1e-6  # printed signs
    assert grows > 50


# --------------------------------------------------------------------------------------
# Projection, rate limiter, moving-layer gain
# --------------------------------------------------------------------------------------


@SETTINGS
@given(
    theta0=st.floats(0.2, 0.8),
    push=st.floats(-1e3, 1e3),
    dt=st.floats(1e-4, 0.5),
)
def test_projection_keeps_b_inv_hat_in_bounds(theta0: float, push: float, dt: float) -> None:
    lo, hi = 0.2, 0.8  # b_inv_hat bounds, lo > 0
    theta = np.array([theta0, theta0])
    for _ in range(50):  # driven outward, hard, every step
        theta = sl.euler_step(theta, np.array([push, -push]), dt, lo, hi)
        assert np.all(theta >= lo) and np.all(theta <= hi)
    if abs(push) * dt * 50 > 0.6:
        assert sorted(theta.tolist()) == [lo, hi]  # pinned at the bounds, not beyond


def test_project_rate_stops_only_outward_rates() -> None:
    theta = np.array([0.2, 0.2, 0.5, 0.8, 0.8])
    rate = np.array([-1.0, 1.0, -3.0, 1.0, -1.0])
    np.testing.assert_array_equal(sl.project_rate(theta, rate, 0.2, 0.8), [0, 1, -3, 0, -1])
    assert sl.project_rate(0.9, 2.0, 0.2, 0.8) == 0.0
    assert sl.clamp(0.9, 0.2, 0.8) == 0.8


@SETTINGS
@given(
    targets=st.lists(st.floats(0.01, 2.0), min_size=1, max_size=30),
    rate=st.floats(0.01, 5.0),
    dt=st.floats(1e-3, 0.1),
)
def test_phi_rate_limiter_respects_max_rate(targets: list[float], rate: float, dt: float) -> None:
    phi = 0.5
    for target in targets:
        for _ in range(5):
            nxt, phi_dot = sl.rate_limit_phi(phi, target, rate, dt)
            assert abs(nxt - phi) <= rate * dt + 1e-15  # (rounding of phi + step)
            assert abs(phi_dot) <= rate * (1 + 1e-12)
            assert nxt - phi == pytest.approx(phi_dot * dt, abs=1e-15)
            # never overshoots the target
            assert min(phi, target) - 1e-15 <= nxt <= max(phi, target) + 1e-15
            phi = nxt
    far = sl.rate_limit_phi(np.array([1.0, 1.0]), np.array([0.0, 1.0 + 1e-4]), 0.5, 0.01)
    np.testing.assert_allclose(far[0], [0.995, 1.0001])


def test_gain_for_moving_layer_closed_form() -> None:
    assert sl.gain_for_moving_layer(2.0, -0.5, 1.0) == pytest.approx(2.5)
    assert sl.gain_for_moving_layer(2.0, -0.5, 0.5) == pytest.approx(3.0)
    assert sl.gain_for_moving_layer(2.0, 0.7, 0.5) == pytest.approx(2.0)  # growing Phi: keep K


# --------------------------------------------------------------------------------------
# Closed loop (1-DOF demo): the theorem, V, convergence
# --------------------------------------------------------------------------------------


@SETTINGS
@given(
    amps=st.lists(st.floats(0.0, 1.0, allow_subnormal=False), min_size=1, max_size=4),
    freq_seed=st.integers(0, 2**31),
    D=st.floats(0.0, 2.0, allow_subnormal=False),
    x0=st.floats(-0.5, 0.5),
    x_dot0=st.floats(-1.0, 3.0),
    phi=st.floats(0.05, 0.3),
    lam=st.floats(1.0, 6.0),
)
def test_boundary_layer_is_invariant_without_adaptation(
    amps: list[float],
    freq_seed: int,
    D: float,
    x0: float,
    x_dot0: float,
    phi: float,
    lam: float,
) -> None:
    rng = np.random.default_rng(freq_seed)
    A = np.asarray(amps) * rng.choice([-1.0, 1.0], len(amps))
    # scale to |d| <= D, the bound K is built with
    A = A * D / np.sum(np.abs(A)) if np.sum(np.abs(A)) > 1e-6 else 0.0 * A
    dist = SumOfSines(
        tuple(A.tolist()),
        tuple(rng.uniform(0.1, 20.0, len(amps)).tolist()),
        tuple(rng.uniform(0.0, 2 * math.pi, len(amps)).tolist()),
    )
    eta = 2.0
    r = simulate_1dof(
        adaptation="none",
        T=4.0,
        dt=1e-3,
        gains=Gains1Dof(lam=lam, phi=phi, K=None, eta=eta),  # K: beta K >= F + D + eta
        disturbance=dist,
        disturbance_bound=D,
        x0=x0,
        x_dot0=x_dot0,
    )
    tol = 1e-9
    # reaching: d|s|/dt <= -eta outside the layer, so s enters by (|s(0)| - Phi)/eta <= 3.5 s
    k0 = r.entry_index()
    assert k0 is not None
    assert r.t[k0] <= max(0.0, abs(r.s[0]) - phi) / eta + 1e-3
    assert np.all(np.abs(r.s[:k0]) <= abs(r.s[0]) - eta * r.t[:k0] + tol)
    # once in, s never leaves the layer
    assert np.all(np.abs(r.s[k0:]) <= phi + tol)
    # and x~_dot = -lambda x~ + s with |s| <= Phi gives the tube with its transient
    tau = r.t[k0:] - r.t[k0]
    envelope = phi / lam + (abs(r.x_err[k0]) - phi / lam) * np.exp(-lam * tau)
    assert np.all(np.abs(r.x_err[k0:]) <= envelope + tol)
    # once x~ is inside the tube it stays: |x~| <= Phi/lambda at every step after
    inside = np.nonzero(np.abs(r.x_err) <= phi / lam)[0]
    inside = inside[inside >= k0]
    assert inside.size > 0
    assert np.all(np.abs(r.x_err[inside[0] :]) <= phi / lam + tol)


def _exact_model() -> Model1Dof:
    p = Plant1Dof()
    return Model1Dof(a_bar=(p.a1, p.a2), b_bar=p.b)


@pytest.mark.parametrize("moving_layer_gain", [True, False])
def test_shrinking_phi_needs_the_moving_layer_gain(moving_layer_gain: bool) -> None:
    # Exact model, d = 0, K = eta: s_dot = -K_eff sat(s/Phi). Phi shrinks at 0.5/s > K,
    # so the layer stays invariant only with K_eff = K + max(0, -Phi_dot)/beta_min.
    gains = Gains1Dof(
        phi=0.3,
        phi_final=0.05,
        phi_switch_time=0.0,
        phi_dot_max=0.5,
        K=0.05,
        moving_layer_gain=moving_layer_gain,
    )
    r = simulate_1dof(
        adaptation="none",
        T=2.0,
        gains=gains,
        model=_exact_model(),
        disturbance=SumOfSines((), (), ()),
        disturbance_bound=0.0,
        x0=0.06,  # s(0) = lambda x~(0) = 0.24 < Phi(0): inside the layer
        x_dot0=0.9 + 0.5 * 2.1 + 0.25 * 3.7,  # = x_d_dot(0)
    )
    assert abs(r.s[0]) < r.phi[0]
    assert np.max(np.diff(r.phi)) <= 0 and np.min(np.diff(r.phi)) >= -0.5 * 1e-3 * (1 + 1e-9)
    stays = bool(np.all(np.abs(r.s) <= r.phi + 1e-9))
    assert stays is moving_layer_gain


V_TOL = 1e-6  # of V(0); measured 1.2e-8: RK4 error where s crosses |s| = Phi (kink of sat)


@pytest.mark.parametrize("K", [0.05, None])
@pytest.mark.parametrize("adaptation", ["tracking", "composite"])
def test_v_never_increases_without_disturbance(adaptation: str, K: float | None) -> None:
    r = simulate_1dof(adaptation=adaptation, T=30.0, gains=Gains1Dof(K=K), disturbance_bound=0.0)
    assert np.all(np.isfinite(r.V))
    assert np.max(np.diff(r.V)) <= V_TOL * r.V[0]
    assert r.V[-1] < 0.5 * r.V[0]  # and it does decrease


@pytest.mark.parametrize("K", [0.05, None])
def test_composite_converges_faster_than_tracking(K: float | None) -> None:
    runs = {
        mode: simulate_1dof(adaptation=mode, T=60.0, gains=Gains1Dof(K=K), disturbance_bound=0.0)
        for mode in ("tracking", "composite")
    }
    t_comp = runs["composite"].time_to_within(0.05)
    t_track = runs["tracking"].time_to_within(0.05)
    assert t_comp < 30.0
    assert np.all(runs["composite"].relative_error()[-1] < 0.05)
    assert t_comp < t_track  # with the robust K, tracking-only stalls in the dead zone: inf


def test_tracking_adaptation_has_a_dead_zone() -> None:
    r = simulate_1dof(adaptation="tracking", T=5.0, gains=Gains1Dof(K=None))
    k0 = r.entry_index()
    assert k0 is not None
    # robust K keeps s in the layer, where s_Delta = 0: the estimates stop moving
    assert np.all(np.abs(r.s[k0:]) <= r.phi[k0:] + 1e-9)
    np.testing.assert_array_equal(np.ptp(r.estimates[k0 + 1 :], axis=0), 0.0)


def test_unknown_mode_is_refused_with_its_field() -> None:
    with pytest.raises(ConfigError, match="adaptation"):
        simulate_1dof(adaptation="bogus", T=0.1)
    with pytest.raises(ConfigError, match=r"plant\.b"):
        simulate_1dof(T=0.1, plant=Plant1Dof(b=10.0))


def test_example_runs_headless(tmp_path: Path) -> None:
    script = Path(__file__).resolve().parents[2] / "examples" / "sliding_1dof.py"
    env = dict(os.environ, MPLBACKEND="Agg")
    out = subprocess.run(
        [sys.executable, str(script), "--out", str(tmp_path), "--T", "2"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert "composite" in out.stdout
    assert (tmp_path / "sliding_1dof.png").stat().st_size > 0
