"""Forests the project was not tuned on: mixed trunk radii, clustered thickets, a density gradient.

World 1 and 2 are uniform forests of identical 0.15 m poles. A planner tuned on them can
hide a weakness that a different forest shows at once, so ``thicket`` is an
out-of-distribution generator, registered as a preset (``world = "thicket"``, with its
parameters as world options):

- trunk radii drawn uniformly in ``radius_range_m`` (default 0.08-0.40 m);
- ``n_clusters`` thickets, each of ``poles_per_cluster`` poles scattered around a centre
  with a Gaussian spread of ``cluster_sigma_m``: walls to go round, not through;
- ``n_scattered`` poles between them, with a density that grows linearly along x by the
  factor ``density_ratio`` from the forest's entry to its exit;
- the gaps and keep-outs of :func:`~tubefly.world.forest.generate_forest`.

The box, start and goal are world 1's: x in [10, 70] m and y in [-10, 10] m for the
poles, start (0, 0, 0), goal (80, 0, 1.5), bounds x [-5, 85], y [-12, 12], z [0, 5].
"""

from __future__ import annotations

import numpy as np

from tubefly.errors import ConfigError
from tubefly.world.forest import (
    CLEAR_RADIUS_M,
    MIN_GAP_M,
    POLE_HEIGHT_M,
    Section,
    World,
)

_X = (10.0, 70.0)
_Y = (-10.0, 10.0)
_START = (0.0, 0.0, 0.0)
_GOAL = (80.0, 0.0, 1.5)


def thicket(
    seed: int = 0,
    *,
    n_clusters: int = 8,
    poles_per_cluster: tuple[int, int] = (6, 14),
    cluster_sigma_m: float = 1.5,
    n_scattered: int = 50,
    density_ratio: float = 3.0,
    radius_range_m: tuple[float, float] = (0.08, 0.40),
    height_m: float = POLE_HEIGHT_M,
    min_gap_m: float = MIN_GAP_M,
    clear_radius_m: float = CLEAR_RADIUS_M,
    max_attempts: int = 200,
) -> World:
    """An out-of-distribution forest (module docstring); ``seed`` seeds everything.

    Args:
        seed: seed of :func:`numpy.random.default_rng`.
        n_clusters: thickets.
        poles_per_cluster: (min, max) poles of a thicket, drawn uniformly (inclusive).
        cluster_sigma_m: spread of a thicket's poles around its centre, m.
        n_scattered: poles outside the thickets.
        density_ratio: density of the scattered poles at the forest's exit over that at
            its entry (>= 1: denser toward the goal; < 1: sparser).
        radius_range_m: (min, max) trunk radius, m.
        height_m: pole height, m.
        min_gap_m: minimum surface-to-surface gap between poles, m.
        clear_radius_m: horizontal clearance of pole surfaces from start and goal, m.
        max_attempts: draws per pole before it is given up (a thicket may come out
            smaller than asked where it is full; scattered poles are always placed or
            the call fails with a ConfigError).
    """
    r_lo, r_hi = (float(x) for x in radius_range_m)
    if not 0.0 < r_lo <= r_hi:
        raise ConfigError(f"world.radius_range_m: need 0 < min <= max (got {radius_range_m})")
    lo_n, hi_n = (int(x) for x in poles_per_cluster)
    if not 0 <= lo_n <= hi_n:
        raise ConfigError(
            f"world.poles_per_cluster: need 0 <= min <= max (got {poles_per_cluster})"
        )
    if n_clusters < 0 or n_scattered < 0:
        raise ConfigError("world.n_clusters, n_scattered: must be >= 0")
    if not density_ratio > 0.0:
        raise ConfigError(f"world.density_ratio: must be > 0 (got {density_ratio:g})")
    if cluster_sigma_m < 0.0:
        raise ConfigError(f"world.cluster_sigma_m: must be >= 0 (got {cluster_sigma_m:g})")
    rng = np.random.default_rng(seed)
    poles: list[tuple[float, float, float]] = []
    keep = np.array([_START[:2], _GOAL[:2]])

    def fits(x: float, y: float, r: float) -> bool:
        if not (_X[0] + r <= x <= _X[1] - r and _Y[0] + r <= y <= _Y[1] - r):
            return False
        if np.min(np.hypot(keep[:, 0] - x, keep[:, 1] - y)) < clear_radius_m + r:
            return False
        if poles:
            arr = np.asarray(poles)
            gap = np.hypot(arr[:, 0] - x, arr[:, 1] - y) - arr[:, 2] - r
            if np.min(gap) < min_gap_m:
                return False
        return True

    for _ in range(n_clusters):
        cx, cy = rng.uniform(*_X), rng.uniform(*_Y)
        for _ in range(int(rng.integers(lo_n, hi_n + 1))):
            for _attempt in range(max_attempts):
                r = rng.uniform(r_lo, r_hi)
                x, y = cx + cluster_sigma_m * rng.normal(), cy + cluster_sigma_m * rng.normal()
                if fits(x, y, r):
                    poles.append((x, y, r))
                    break
    for k in range(n_scattered):
        for _attempt in range(max_attempts):
            # density growing linearly along x by density_ratio: inverse-CDF sampling
            u = rng.uniform()
            a = density_ratio - 1.0
            frac = u if abs(a) < 1e-9 else (np.sqrt(1.0 + a * (a + 2.0) * u) - 1.0) / a
            x = _X[0] + frac * (_X[1] - _X[0])
            y, r = rng.uniform(*_Y), rng.uniform(r_lo, r_hi)
            if fits(x, y, r):
                poles.append((x, y, r))
                break
        else:
            raise ConfigError(
                f"world.n_scattered: cannot place {n_scattered} scattered poles "
                f"(placed {k}) with a {min_gap_m:g} m gap"
            )
    arr = np.asarray(poles, dtype=float).reshape(-1, 3)
    return World(
        poles=np.column_stack([arr, np.full(len(arr), float(height_m))]),
        bounds_min=np.array([-5.0, -12.0, 0.0]),
        bounds_max=np.array([85.0, 12.0, float(height_m)]),
        start=np.array(_START),
        goal=np.array(_GOAL),
        sections=(Section("forest", _X[0], _X[1], _Y[0], _Y[1], len(arr)),),
        name="thicket",
        seed=seed,
    )
