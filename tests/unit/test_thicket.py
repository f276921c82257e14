"""Facts about the out-of-distribution forest generator (``thicket``)."""

from __future__ import annotations

import numpy as np
import pytest

from tubefly.errors import ConfigError
from tubefly.world import PRESETS
from tubefly.world.forest import preset, resolve_world


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_radii_gaps_and_keep_outs_hold(seed: int) -> None:
    w = preset("thicket", seed)
    x, y, r = w.poles[:, 0], w.poles[:, 1], w.poles[:, 2]
    assert 0.08 <= r.min() and r.max() <= 0.40 and np.ptp(r) > 0.2  # mixed radii
    assert (x - r >= 10.0).all() and (x + r <= 70.0).all()
    assert (np.abs(y) + r <= 10.0).all()
    gap = np.hypot(x[:, None] - x, y[:, None] - y) - r[:, None] - r
    np.fill_diagonal(gap, np.inf)
    assert gap.min() >= 0.5 - 1e-9
    for p in (w.start, w.goal):
        assert (np.hypot(x - p[0], y - p[1]) - r).min() >= 2.0 - 1e-9


def test_thickets_are_clustered_and_density_grows_toward_the_goal() -> None:
    w = preset("thicket", 3, n_clusters=0, n_scattered=200, density_ratio=3.0)
    x = w.poles[:, 0]
    first, last = np.sum(x < 30.0), np.sum(x > 50.0)
    assert last > 1.8 * first  # linear density 1 -> 3: expected ratio 2.33
    clustered = preset("thicket", 3, n_clusters=6, n_scattered=0, cluster_sigma_m=1.0)
    xy = clustered.poles[:, :2]
    d = np.hypot(*(xy[:, None] - xy).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    uniform = preset("thicket", 3, n_clusters=0, n_scattered=len(xy))
    du = np.hypot(*(uniform.poles[:, None, :2] - uniform.poles[:, :2]).transpose(2, 0, 1))
    np.fill_diagonal(du, np.inf)
    assert np.median(d.min(axis=1)) < 0.6 * np.median(du.min(axis=1))


def test_same_seed_same_forest_and_registered_as_a_preset() -> None:
    assert "thicket" in PRESETS
    a, b = resolve_world("thicket", 5), resolve_world("thicket", 5)
    np.testing.assert_array_equal(a.poles, b.poles)
    assert not np.array_equal(a.poles, resolve_world("thicket", 6).poles)


def test_bad_parameters_are_refused_naming_the_field() -> None:
    with pytest.raises(ConfigError, match=r"world\.radius_range_m"):
        preset("thicket", 0, radius_range_m=(0.3, 0.1))
    with pytest.raises(ConfigError, match=r"world\.density_ratio"):
        preset("thicket", 0, density_ratio=0.0)
    with pytest.raises(ConfigError, match=r"world\.n_scattered"):
        preset("thicket", 0, n_scattered=5000)
