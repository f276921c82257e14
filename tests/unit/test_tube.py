"""Facts about the tube coupling: collision buffer and the Phi laws."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tubefly.config import validated
from tubefly.errors import ConfigError
from tubefly.planning.tube import (
    BufferMode,
    ClearPathPhiLaw,
    CountPhiLaw,
    FixedPhiLaw,
    PhiLawConfig,
    PhiLawKind,
    collision_buffer,
    make_phi_law,
    phi_of_count,
)

DT = 1.0 / 60.0


# ------------------------------------------------------------------------- buffer
def test_tube_buffer_is_radius_plus_the_horizontal_corner_of_the_box_bound() -> None:
    # a scalar bound is the horizontal error's norm: the authors' 0.3 + Phi / lambda
    assert collision_buffer("tube", 0.3, 0.5 / 3.0) == pytest.approx(0.3 + 0.5 / 3.0)
    # per-axis bounds: |x~| <= 0.1, |y~| <= 0.25 put the vehicle anywhere in that box,
    # up to sqrt(0.1^2 + 0.25^2) from the reference; z is ignored (altitude band)
    bound = np.array([0.1, 0.25, 0.9])
    assert collision_buffer(BufferMode.TUBE, 0.3, bound) == pytest.approx(0.3 + np.hypot(0.1, 0.25))


def test_fixed_buffer_ignores_the_bound() -> None:
    assert collision_buffer("fixed", 0.3, 10.0) == pytest.approx(0.4)
    assert collision_buffer(BufferMode.FIXED, 0.3, 10.0, fixed_buffer_m=0.6) == 0.6


def test_unknown_buffer_mode_is_refused() -> None:
    with pytest.raises(ValueError):
        collision_buffer("loose", 0.3, 0.1)


# ---------------------------------------------------------------------- count law
def test_count_law_is_loose_in_the_open_tight_at_saturation() -> None:
    c = PhiLawConfig()
    assert phi_of_count(0, c) == pytest.approx(c.phi_max)
    for n in (c.n_sat, c.n_sat + 1, 100):
        assert phi_of_count(n, c) == pytest.approx(c.phi_min)
    values = [phi_of_count(n, c) for n in range(c.n_sat + 1)]
    assert all(a > b for a, b in itertools.pairwise(values))
    lin = PhiLawConfig(exponent=1.0, n_sat=4)
    assert phi_of_count(2, lin) == pytest.approx(0.5 * (lin.phi_min + lin.phi_max))


def fly_law(law, counts, clear=None, dt: float = DT) -> np.ndarray:
    out = []
    for k, n in enumerate(counts):
        out.append(law.update(k * dt, int(n), bool(clear[k]) if clear is not None else False))
    return np.array(out)


def test_count_law_reaches_its_targets_at_its_rate_limit() -> None:
    c = PhiLawConfig(kind="count")
    law = CountPhiLaw(c)
    phi = fly_law(law, [0] * 360)  # 6 s in the open
    assert phi[0] == pytest.approx(c.phi_min)  # conservative start
    assert phi[-1] == pytest.approx(c.phi_max)
    rise = np.flatnonzero(phi >= c.phi_max - 1e-12)[0] * DT
    assert rise == pytest.approx((c.phi_max - c.phi_min) / c.phi_rate_max, abs=DT)
    assert np.abs(np.diff(phi)).max() <= c.phi_rate_max * DT + 1e-12
    more = fly_law(law, [9] * 360)
    assert more[-1] == pytest.approx(c.phi_min)
    assert np.abs(np.diff(more)).max() <= c.phi_rate_max * DT + 1e-12


def test_count_law_is_continuous_in_time_with_bounded_slope() -> None:
    c = PhiLawConfig(kind="count", phi_rate_max=0.6)
    law = CountPhiLaw(c)
    rng = np.random.default_rng(0)
    ts = np.cumsum(rng.uniform(0.005, 0.05, 300))  # irregular cloud times
    fine_t, fine_phi, rates = [], [], []
    for k, t in enumerate(ts):
        law.update(float(t), int(rng.integers(0, 10)), False)
        assert abs(law.phi_dot) <= c.phi_rate_max + 1e-12
        t_next = ts[k + 1] if k + 1 < len(ts) else t + 0.05
        for tt in np.linspace(t, t_next, 5, endpoint=False):
            fine_t.append(tt)
            fine_phi.append(law.value(tt))
            rates.append(law.rate(tt))
    slope = np.diff(fine_phi) / np.diff(fine_t)
    assert np.abs(slope).max() <= c.phi_rate_max + 1e-9
    assert np.abs(rates).max() <= c.phi_rate_max + 1e-12
    assert min(fine_phi) >= c.phi_min - 1e-12 and max(fine_phi) <= c.phi_max + 1e-12


def test_phi_dot_is_the_slope_until_the_target_then_zero() -> None:
    c = PhiLawConfig(kind="count", initial=1.0)
    law = CountPhiLaw(c)
    law.update(0.0, 0, False)  # target 2.0, rising at 0.6
    assert law.phi_dot == pytest.approx(0.6)
    assert law.rate(0.5) == pytest.approx(0.6)
    assert law.value(0.5) == pytest.approx(1.3)
    assert law.rate(10.0) == 0.0 and law.value(10.0) == pytest.approx(2.0)


# ----------------------------------------------------------------- clear-path law
def test_clear_path_law_ramps_only_after_30_clear_clouds() -> None:
    c = PhiLawConfig(kind="clear_path")
    law = ClearPathPhiLaw(c)
    phi = fly_law(law, [0] * 100, clear=[True] * 100)
    # clouds 1..30: count <= 30, Phi is pushed down and stays clamped at phi_min
    np.testing.assert_allclose(phi[:31], c.phi_min)
    # from the 31st clear cloud on the target grows by p_dot per cloud
    assert law.target == pytest.approx(c.phi_min + (100 - 30) * c.p_dot)
    assert law.value(100 * DT) == pytest.approx(law.target)
    steps = np.diff(phi[31:])
    np.testing.assert_allclose(steps, c.p_dot, rtol=1e-9)


def test_clear_path_law_drops_on_a_blocked_cloud_and_clamps() -> None:
    c = PhiLawConfig(kind="clear_path")
    law = ClearPathPhiLaw(c)
    fly_law(law, [0] * 400, clear=[True] * 400)
    assert law.target == pytest.approx(c.phi_max)  # clamped
    law.update(400 * DT, 0, False)
    assert law.clear_count == 0
    assert law.target == pytest.approx(c.phi_max - c.p_dot)
    assert law.phi_dot == pytest.approx(-c.p_dot / c.cloud_period_s)


def test_fixed_law_is_constant() -> None:
    law = FixedPhiLaw(PhiLawConfig(kind="fixed", phi_fixed=0.8))
    phi = fly_law(law, np.arange(50) % 7, clear=[k % 2 == 0 for k in range(50)])
    np.testing.assert_allclose(phi, 0.8)
    assert law.phi_dot == 0.0 and law.rate(0.1) == 0.0


@pytest.mark.parametrize("kind", ["fixed", "count", "clear_path"])
def test_no_law_goes_below_its_thinnest(kind: str) -> None:
    """``thinnest`` (what the planner compares the layer with before blocking the
    guide's way) is the least Phi each law gives, squeezed on every cloud."""
    c = PhiLawConfig(kind=PhiLawKind(kind), phi_fixed=0.8, initial=1.5)
    law = make_phi_law(c)
    phi = [law.update(k * DT, 12, False, squeeze=True) for k in range(400)]
    assert law.thinnest == (0.8 if kind == "fixed" else c.phi_min)
    assert min(phi) == pytest.approx(law.thinnest)


@pytest.mark.parametrize(
    ("kind", "cls"),
    [("fixed", FixedPhiLaw), ("count", CountPhiLaw), ("clear_path", ClearPathPhiLaw)],
)
def test_factory_builds_each_kind(kind: str, cls: type) -> None:
    law = make_phi_law(PhiLawConfig(kind=PhiLawKind(kind)))
    assert isinstance(law, cls)
    phi = law.update(0.0, 3, True)
    assert np.isfinite(phi) and phi > 0.0


def test_phi_config_refusals_name_the_field() -> None:
    with pytest.raises(ConfigError, match="phi_min"):
        validated(PhiLawConfig, {"phi_min": 2.5, "phi_max": 2.0}, "phi_law")
    with pytest.raises(ConfigError, match=r"phi_law\.phi_rate: unknown key"):
        validated(PhiLawConfig, {"phi_rate": 1.0}, "phi_law")
    with pytest.raises(ConfigError, match=r"phi_law\.kind"):
        validated(PhiLawConfig, {"kind": "sometimes"}, "phi_law")
