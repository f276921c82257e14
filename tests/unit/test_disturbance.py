"""Facts about the disturbance profiles d(t, r) of eq. (17) (paper Fig. 6 and Dryden gusts)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tubefly.config import validated
from tubefly.dynamics.disturbance import (
    Disturbance,
    DisturbanceConfig,
    DisturbanceKind,
    DrydenGusts,
    discretize_exact,
    dryden_lateral_filter,
    dryden_longitudinal_filter,
    make_disturbance,
    max_magnitude_mps2,
    stationary_covariance,
)
from tubefly.errors import ConfigError

POSITION = np.zeros(3)
# The documented default staircase (DisturbanceConfig docstring), along world y.
STEP_TIMES_S = (0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5)
STEP_LEVELS_MPS2 = (0.0, 1.25, 2.5, 1.25, 0.0, -1.25, -2.5, -1.25)
STEP_PERIOD_S = 20.0


def config(**kwargs: object) -> DisturbanceConfig:
    return validated(DisturbanceConfig, dict(kwargs), "disturbance")


def build(cfg: DisturbanceConfig, *, dt_s: float = 1e-3, duration_s: float = 30.0, seed: int = 0):
    return make_disturbance(cfg, dt_s=dt_s, duration_s=duration_s, seed=seed)


def samples(dist: Disturbance, times_s: np.ndarray) -> np.ndarray:
    return np.array([dist.sample(float(t), POSITION) for t in times_s])


# ---------------------------------------------------------------------------------------
# Every kind
# ---------------------------------------------------------------------------------------

ALL_KINDS = [
    {"kind": "none"},
    {"kind": "constant", "vector_mps2": [0.5, -1.0, 0.25], "start_s": 1.0},
    {"kind": "sine"},
    {"kind": "sine", "axis": [1.0, 1.0, 0.0], "phase_rad": 0.7, "start_s": 2.0},
    {"kind": "steps"},
    {"kind": "steps", "times_s": [1.0, 3.0], "levels_mps2": [2.0, -1.0], "steps_period_s": None},
    {"kind": "gusts"},
    {"kind": "gusts", "mean_mps2": [0.5, 0.0, 0.0], "sigma_mps2": [1.0, 2.0, 0.5], "start_s": 1.5},
]


@pytest.mark.parametrize("table", ALL_KINDS, ids=lambda t: str(t["kind"]))
def test_sample_and_sample_many_agree_and_honour_the_protocol(table: dict) -> None:
    dist = build(config(**table), dt_s=1e-2, duration_s=30.0, seed=3)
    assert isinstance(dist, Disturbance)
    rng = np.random.default_rng(0)
    # Before the start, on and between grid points, and past the end of the duration.
    times = np.concatenate(([-1.0, 0.0, 1.5, 2.0], rng.uniform(-1.0, 40.0, 400)))
    many = dist.sample_many(times)
    assert many.shape == (times.size, 3)
    np.testing.assert_allclose(many, samples(dist, times), rtol=0, atol=1e-12)
    # Deterministic: a second profile from the same config and seed agrees at every time.
    again = build(config(**table), dt_s=1e-2, duration_s=30.0, seed=3)
    np.testing.assert_array_equal(again.sample_many(times[::-1]), many[::-1])


@pytest.mark.parametrize("table", ALL_KINDS, ids=lambda t: str(t["kind"]))
def test_max_magnitude_bounds_the_profile(table: dict) -> None:
    cfg = config(**table)
    bound = max_magnitude_mps2(cfg)
    norms = np.linalg.norm(build(cfg).sample_many(np.arange(0.0, 30.0, 1e-3)), axis=1)
    if cfg.kind is DisturbanceKind.GUSTS:
        # Probabilistic: mean + 4 sigma is exceeded almost never.
        assert np.mean(norms > bound) < 1e-3
    else:
        assert norms.max() <= bound + 1e-12
        assert norms.max() >= 0.999 * bound  # and it is tight


# ---------------------------------------------------------------------------------------
# Deterministic profiles
# ---------------------------------------------------------------------------------------


def test_none_is_zero() -> None:
    dist = build(config(kind="none"))
    times = np.linspace(-1.0, 100.0, 1001)
    assert not np.any(dist.sample_many(times))
    assert not np.any(samples(dist, times))
    assert max_magnitude_mps2(config()) == 0.0  # the default kind is none


def test_constant_is_constant_after_its_start() -> None:
    dist = build(config(kind="constant", vector_mps2=[0.5, -1.0, 0.25], start_s=1.0))
    after = dist.sample_many(np.linspace(1.0, 100.0, 500))
    np.testing.assert_array_equal(after, np.tile([0.5, -1.0, 0.25], (500, 1)))
    assert not np.any(dist.sample_many(np.linspace(0.0, 0.999, 50)))
    assert max_magnitude_mps2(config(kind="constant", vector_mps2=[3.0, 0.0, 4.0])) == 5.0


def test_default_sine_is_the_papers_crosswind() -> None:
    """Fig. 6a: amplitude 2.5 m/s^2, period 5 s, along world y."""
    dist = build(config(kind="sine"))
    t = np.linspace(0.0, 20.0, 2001)
    d = dist.sample_many(t)
    np.testing.assert_allclose(d[:, 1], 2.5 * np.sin(2.0 * np.pi * t / 5.0), atol=1e-12)
    assert not np.any(d[:, [0, 2]])
    # Peaks of +-2.5 a quarter and three quarters into each period; zero at each half period.
    np.testing.assert_allclose(
        samples(dist, [1.25, 3.75, 6.25]), [[0, 2.5, 0], [0, -2.5, 0], [0, 2.5, 0]], atol=1e-12
    )
    np.testing.assert_allclose(samples(dist, [0.0, 2.5, 5.0, 7.5]), np.zeros((4, 3)), atol=1e-12)
    # Periodic with period 5 s.
    np.testing.assert_allclose(dist.sample_many(t + 5.0), d, atol=1e-12)
    assert max_magnitude_mps2(config(kind="sine")) == 2.5


def test_sine_axis_is_normalised_and_phase_and_start_apply() -> None:
    cfg = config(
        kind="sine",
        amplitude_mps2=1.5,
        period_s=2.0,
        axis=[0.0, 3.0, 4.0],
        phase_rad=0.5,
        start_s=1.0,
    )
    assert cfg.axis == pytest.approx((0.0, 0.6, 0.8))
    dist = build(cfg)
    t = np.linspace(1.0, 9.0, 801)
    expected = 1.5 * np.sin(np.pi * (t - 1.0) + 0.5)[:, None] * np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(dist.sample_many(t), expected, atol=1e-12)
    assert not np.any(dist.sample_many(np.linspace(0.0, 0.999, 50)))


def test_default_steps_match_the_documented_staircase() -> None:
    """Fig. 6b: the documented levels along y, maximum magnitude 2.5 m/s^2, repeating."""
    cfg = config(kind="steps")
    assert cfg.times_s == STEP_TIMES_S
    assert cfg.levels_mps2 == STEP_LEVELS_MPS2
    assert cfg.steps_period_s == STEP_PERIOD_S
    dist = build(cfg, duration_s=60.0)
    ends = (*STEP_TIMES_S[1:], STEP_PERIOD_S)
    for repeat in range(3):
        offset = repeat * STEP_PERIOD_S
        for start, end, level in zip(STEP_TIMES_S, ends, STEP_LEVELS_MPS2, strict=True):
            for t in np.linspace(start + 1e-6, end - 1e-6, 7) + offset:
                np.testing.assert_array_equal(dist.sample(t, POSITION), [0.0, level, 0.0])
    d = dist.sample_many(np.arange(0.0, 60.0, 1e-3))
    assert np.abs(d).max() == 2.5
    assert max_magnitude_mps2(cfg) == 2.5


def test_steps_without_period_hold_the_last_level_and_are_zero_before_the_first() -> None:
    cfg = config(
        kind="steps",
        times_s=[1.0, 3.0],
        levels_mps2=[2.0, -1.0],
        steps_period_s=None,
        axis=[1, 0, 0],
        start_s=0.5,
    )
    dist = build(cfg)
    np.testing.assert_array_equal(samples(dist, [0.0, 1.0, 1.49]), np.zeros((3, 3)))
    np.testing.assert_array_equal(samples(dist, [1.5, 3.49]), [[2.0, 0, 0], [2.0, 0, 0]])
    np.testing.assert_array_equal(samples(dist, [3.5, 100.0, 1e6]), np.tile([-1.0, 0, 0], (3, 1)))


# ---------------------------------------------------------------------------------------
# Dryden gusts
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("tau_s", [0.05, 1.0, 20.0])
@pytest.mark.parametrize("dt_s", [1e-3, 1e-2, 0.5])
def test_dryden_filters_have_unit_variance_and_the_exact_discretisation_keeps_it(
    tau_s: float, dt_s: float
) -> None:
    for shaping in (dryden_longitudinal_filter(tau_s), dryden_lateral_filter(tau_s)):
        p = stationary_covariance(shaping)
        c = shaping.output_matrix
        assert c @ p @ c == pytest.approx(1.0, rel=1e-9)
        a_d, q_d = discretize_exact(shaping, dt_s)
        # The continuous stationary covariance is the fixed point of the discrete recursion.
        np.testing.assert_allclose(
            a_d @ p @ a_d.T + q_d, p, rtol=1e-9, atol=1e-12 * np.abs(p).max()
        )
        assert not np.any(np.triu(a_d, 1))


def test_van_loan_matches_the_closed_form_first_order_discretisation() -> None:
    tau_s, dt_s = 0.7, 0.05
    shaping = dryden_longitudinal_filter(tau_s)
    a_d, q_d = discretize_exact(shaping, dt_s)
    a = math.exp(-dt_s / tau_s)
    q = shaping.noise_intensity
    assert a_d[0, 0] == pytest.approx(a, rel=1e-12)
    assert q_d[0, 0] == pytest.approx(q / (2.0 * tau_s) * (1.0 - a * a), rel=1e-10)


def gust_config(
    sigma: float, tau_s: float, mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> DisturbanceConfig:
    # tau = L / V with V = 5 m/s.
    return config(
        kind="gusts",
        sigma_mps2=[sigma, sigma, sigma],
        mean_mps2=list(mean),
        length_scale_m=5.0 * tau_s,
        airspeed_mps=5.0,
    )


@pytest.mark.parametrize("sigma", [0.5, 2.0])
@pytest.mark.parametrize("dt_s", [1e-3, 1e-2])
def test_gust_standard_deviation_equals_sigma_for_any_time_step(dt_s: float, sigma: float) -> None:
    """The discrete samples have the requested std, whatever dt (3000 correlation times)."""
    tau_s = 0.1
    seed = int(1000 * dt_s) + int(10 * sigma)
    dist = build(gust_config(sigma, tau_s), dt_s=dt_s, duration_s=3000 * tau_s, seed=seed)
    assert isinstance(dist, DrydenGusts)
    ratio = dist.values_mps2.std(axis=0) / sigma
    np.testing.assert_allclose(ratio, 1.0, rtol=0.10)


def test_gust_autocorrelation_at_one_correlation_time() -> None:
    """Longitudinal: exp(-lag/tau); lateral: (1 - lag/(2 tau)) exp(-lag/tau); at lag tau."""
    tau_s, dt_s = 0.1, 2e-3
    dist = build(gust_config(1.0, tau_s), dt_s=dt_s, duration_s=5000 * tau_s, seed=11)
    lag = round(tau_s / dt_s)
    v = dist.values_mps2 - dist.values_mps2.mean(axis=0)
    rho = (v[:-lag] * v[lag:]).mean(axis=0) / v.var(axis=0)
    assert rho[0] == pytest.approx(math.exp(-1.0), abs=0.05)
    assert rho[1] == pytest.approx(0.5 * math.exp(-1.0), abs=0.05)
    assert rho[2] == pytest.approx(0.5 * math.exp(-1.0), abs=0.05)


def test_gust_mean_is_the_requested_mean() -> None:
    tau_s = 0.1
    dist = build(
        gust_config(1.0, tau_s, mean=(1.0, -0.5, 0.2)), dt_s=1e-2, duration_s=3000 * tau_s, seed=5
    )
    # Standard error of the mean ~ sigma * sqrt(2 tau / T) ~ 0.026.
    np.testing.assert_allclose(dist.values_mps2.mean(axis=0), [1.0, -0.5, 0.2], atol=0.12)


def test_gusts_start_stationary() -> None:
    """The first sample already has std sigma (the filter state starts stationary)."""
    cfg = gust_config(2.0, 5.0)
    first = np.array(
        [build(cfg, dt_s=1e-2, duration_s=0.0, seed=s).sample(0.0, POSITION) for s in range(600)]
    )
    np.testing.assert_allclose(first.std(axis=0) / 2.0, 1.0, rtol=0.12)


def test_gust_series_depends_only_on_the_seed() -> None:
    cfg = config(kind="gusts")
    a = build(cfg, seed=42).values_mps2
    b = build(cfg, seed=42).values_mps2
    c = build(cfg, seed=43).values_mps2
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1
    # Default sigma: 1 m/s^2 along x and y, none along z.
    assert not np.any(a[:, 2])


def test_gusts_are_held_between_grid_points_and_after_the_end() -> None:
    dt_s = 1e-2
    dist = build(config(kind="gusts", start_s=1.0), dt_s=dt_s, duration_s=5.0, seed=2)
    assert isinstance(dist, DrydenGusts)
    values = dist.values_mps2
    assert values.shape == (401, 3)  # 1 s .. 5 s inclusive
    np.testing.assert_allclose(dist.times_s[[0, -1]], [1.0, 5.0])
    for k in (0, 1, 17, 399):
        for frac in (0.0, 0.3, 0.999):
            np.testing.assert_array_equal(dist.sample(1.0 + (k + frac) * dt_s, POSITION), values[k])
    np.testing.assert_array_equal(samples(dist, [5.0, 6.0, 1e4]), np.tile(values[-1], (3, 1)))
    assert not np.any(samples(dist, [0.0, 0.5, 0.9999]))
    # A time computed by accumulating dt still lands on its own grid point.
    t = 1.0
    for _ in range(250):
        t += dt_s
    np.testing.assert_array_equal(dist.sample(t, POSITION), values[250])
    with pytest.raises(ValueError):
        values[0, 0] = 1.0  # read-only


def test_make_disturbance_refuses_a_bad_time_step() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        make_disturbance(config(kind="gusts"), dt_s=0.0, duration_s=1.0, seed=0)
    with pytest.raises(ValueError, match="duration_s"):
        make_disturbance(config(kind="sine"), dt_s=1e-3, duration_s=-1.0, seed=0)


# ---------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------


def test_tables_as_read_from_toml_are_accepted() -> None:
    cfg = config(
        kind="steps", times_s=[0, 1, 2], levels_mps2=[0, 2, -2], steps_period_s=3, axis=[0, 1, 0]
    )
    assert cfg.times_s == (0.0, 1.0, 2.0)
    assert cfg.kind is DisturbanceKind.STEPS
    assert config(kind="gusts", length_scale_m=20.0, airspeed_mps=4.0).correlation_time_s == 5.0


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"kind": "gusts", "sigma_mps2": [-1.0, 1.0, 0.0]}, "disturbance.sigma_mps2"),
        ({"kind": "gusts", "sigma_mps2": [1.0, 1.0]}, "disturbance.sigma_mps2"),
        ({"kind": "gusts", "length_scale_m": 0.0}, "disturbance.length_scale_m"),
        ({"kind": "gusts", "airspeed_mps": -5.0}, "disturbance.airspeed_mps"),
        ({"kind": "gusts", "mean_mps2": [0.0, float("inf"), 0.0]}, "disturbance.mean_mps2"),
        ({"kind": "sine", "period_s": 0.0}, "disturbance.period_s"),
        ({"kind": "sine", "amplitude_mps2": -2.5}, "disturbance.amplitude_mps2"),
        ({"kind": "sine", "amplitude_mps2": float("nan")}, "disturbance.amplitude_mps2"),
        ({"kind": "sine", "axis": [0.0, 0.0, 0.0]}, "disturbance.axis"),
        ({"kind": "sine", "start_s": -1.0}, "disturbance.start_s"),
        ({"kind": "constant", "vector_mps2": [1.0, 2.0]}, "disturbance.vector_mps2"),
        (
            {"kind": "steps", "times_s": [0.0, 2.0, 1.0], "levels_mps2": [0, 1, 2]},
            "disturbance.times_s",
        ),
        (
            {"kind": "steps", "times_s": [0.0, 1.0, 1.0], "levels_mps2": [0, 1, 2]},
            "disturbance.times_s",
        ),
        ({"kind": "steps", "times_s": [-1.0, 2.0], "levels_mps2": [0, 1]}, "disturbance.times_s"),
        ({"kind": "steps", "times_s": [], "levels_mps2": []}, "disturbance.times_s"),
        (
            {"kind": "steps", "times_s": [0.0, 1.0], "levels_mps2": [0, 1, 2]},
            "disturbance.levels_mps2",
        ),
        ({"kind": "steps", "times_s": [0.0, 1.0]}, "disturbance.levels_mps2"),
        (
            {"kind": "steps", "times_s": [0.0, 30.0], "levels_mps2": [0, 1]},
            "disturbance.steps_period_s",
        ),
        ({"kind": "steps", "steps_period_s": 17.5}, "disturbance.steps_period_s"),
        ({"kind": "sine", "sigma_mps2": [1.0, 1.0, 0.0]}, "disturbance.sigma_mps2"),
        ({"kind": "gusts", "axis": [1.0, 0.0, 0.0]}, "disturbance.axis"),
        ({"kind": "none", "start_s": 1.0}, "disturbance.start_s"),
        ({"kind": "wind"}, "disturbance.kind"),
        ({"kind": "sine", "amplitude": 2.5}, "disturbance.amplitude"),
    ],
)
def test_bad_tables_are_refused_in_one_line_naming_the_field(table: dict, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        validated(DisturbanceConfig, table, "disturbance")
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(field)
    assert message[len(field)] in ":.["
