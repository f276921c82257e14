"""Disturbance profiles: the world-frame acceleration d(t, r) of the paper's eq. (17).

Lopez, Slotine, How, "Robust Collision Avoidance via Sliding Control", ICRA 2018. The
translational dynamics (17) read

    r_ddot = (1/m) L_q F^B - c |r_dot| r_dot - g + d,

with ``d`` an unknown but bounded disturbance, ``|d| <= D`` (Assumption 2), entering
additively as a world-frame acceleration in m/s^2. The paper's world-1 experiments apply a
crosswind ``d_y`` that is either a sinusoid (Fig. 6a: amplitude 2.5 m/s^2, period 5 s) or a
series of steps (Fig. 6b: maximum magnitude 2.5 m/s^2). This module provides those two
profiles, a constant and a zero profile, and Dryden turbulence ("gusts") in acceleration
units, all built from one validated configuration table, :class:`DisturbanceConfig`, by
:func:`make_disturbance`. :func:`max_magnitude_mps2` gives the bound ``D`` a controller
designer may use.

Every profile is a deterministic function of time (for a given seed) satisfying the
:class:`Disturbance` protocol.
"""

from __future__ import annotations

import math

import numpy as np

from tubefly.dynamics.disturbance.config import DisturbanceConfig, DisturbanceKind
from tubefly.dynamics.disturbance.dryden import (
    DrydenGusts,
    ShapingFilter,
    discretize_exact,
    dryden_lateral_filter,
    dryden_longitudinal_filter,
    stationary_covariance,
)
from tubefly.dynamics.disturbance.profiles import (
    ConstantDisturbance,
    Disturbance,
    NoDisturbance,
    SineDisturbance,
    StepDisturbance,
)

__all__ = [
    "ConstantDisturbance",
    "Disturbance",
    "DisturbanceConfig",
    "DisturbanceKind",
    "DrydenGusts",
    "NoDisturbance",
    "ShapingFilter",
    "SineDisturbance",
    "StepDisturbance",
    "discretize_exact",
    "dryden_lateral_filter",
    "dryden_longitudinal_filter",
    "make_disturbance",
    "max_magnitude_mps2",
    "stationary_covariance",
]

# --------------------------------------------------------------------------------------
# Construction and bound
# --------------------------------------------------------------------------------------


def make_disturbance(
    config: DisturbanceConfig, *, dt_s: float, duration_s: float, seed: int
) -> Disturbance:
    """The disturbance profile described by ``config``.

    ``dt_s`` (s) is the grid step of generated series (the physics step, e.g. 0.001 s),
    ``duration_s`` (s) the length of the flight (gusts hold their last value after it) and
    ``seed`` seeds ``np.random.default_rng`` (only gusts are random). Deterministic
    profiles ignore all three.
    """
    if not dt_s > 0.0 or not math.isfinite(dt_s):
        raise ValueError(f"dt_s must be > 0 (got {dt_s!r})")
    if not duration_s >= 0.0 or not math.isfinite(duration_s):
        raise ValueError(f"duration_s must be >= 0 (got {duration_s!r})")
    kind = config.kind
    if kind is DisturbanceKind.NONE:
        return NoDisturbance()
    if kind is DisturbanceKind.CONSTANT:
        return ConstantDisturbance(vector_mps2=config.vector_mps2, start_s=config.start_s)
    if kind is DisturbanceKind.SINE:
        return SineDisturbance(
            amplitude_mps2=config.amplitude_mps2,
            period_s=config.period_s,
            axis=config.axis,
            phase_rad=config.phase_rad,
            start_s=config.start_s,
        )
    if kind is DisturbanceKind.STEPS:
        return StepDisturbance(
            times_s=config.times_s,
            levels_mps2=config.levels_mps2,
            axis=config.axis,
            period_s=config.steps_period_s,
            start_s=config.start_s,
        )
    return DrydenGusts(
        mean_mps2=config.mean_mps2,
        sigma_mps2=config.sigma_mps2,
        correlation_time_s=config.correlation_time_s,
        dt_s=dt_s,
        duration_s=duration_s,
        seed=seed,
        start_s=config.start_s,
    )


def max_magnitude_mps2(config: DisturbanceConfig, *, gust_sigmas: float = 4.0) -> float:
    """An upper bound D on |d| (m/s^2), the paper's Assumption 2, for controller design.

    Exact for ``none``, ``constant``, ``sine`` (the amplitude) and ``steps`` (the largest
    |level|). For ``gusts`` the process is Gaussian and unbounded, so the bound is
    probabilistic: ``|mean_mps2| + gust_sigmas * |sigma_mps2|`` holds whenever every axis
    stays within ``gust_sigmas`` standard deviations of its mean (with the default 4, each
    sample of an axis exceeds it with probability 6.3e-5; a long flight may still see
    brief excursions beyond it).
    """
    kind = config.kind
    if kind is DisturbanceKind.NONE:
        return 0.0
    if kind is DisturbanceKind.CONSTANT:
        return float(np.linalg.norm(config.vector_mps2))
    if kind is DisturbanceKind.SINE:
        return float(config.amplitude_mps2)
    if kind is DisturbanceKind.STEPS:
        return float(max(abs(level) for level in config.levels_mps2))
    return float(np.linalg.norm(config.mean_mps2) + gust_sigmas * np.linalg.norm(config.sigma_mps2))
