"""Facts about the planner's compiled kernels: each gives the same bits as the array code
(or the scipy k-d trees) it replaced, on random inputs.

The reference implementations below are that code, kept here verbatim (numpy and
scipy, no numba beyond the kernels it already called); a planner decision depends on
every bit of a distance or a certified length, so equality is exact, not approximate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tubefly.bench.synthetic import random_forest, synthetic_view
from tubefly.planning.candidates import (
    build_candidates,
    direction_costs,
    direction_speeds,
    sample_directions,
    segment_positions_speeds,
)
from tubefly.planning.check import CheckResult, _pick_samples, _trace_round, check_primitives
from tubefly.planning.config import PlannerConfig
from tubefly.planning.guide import cheapest_near, free_cost
from tubefly.planning.map import PlannerMap
from tubefly.planning.memory import CloudMemory
from tubefly.planning.pointgrid import PointGrid, VoxelSet
from tubefly.planning.primitives import (
    AxisLimits,
    PathStop,
    Primitive,
    Segments,
    integrate_phases,
    linspace_np,
    solve_velocity_change,
    stop_distance_nb,
    stopping_distance_along,
    sum_np,
    velocity_change_segments,
)
from tubefly.planning.rtip import _plan_samples
from tubefly.planning.select import candidate_costs

CFG = PlannerConfig(takeoff_wait_s=0.0)


# ------------------------------------------------------------ reference implementations
def general_velocity_change(p0, v0, a0, vf, limits: AxisLimits) -> Segments:
    """R-TIP's velocity change by the general path: broadcast, solve, integrate."""
    p0, v0, a0, vf = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (p0, v0, a0, vf)))
    durations, jerks = solve_velocity_change(v0, a0, vf, limits=limits)
    return integrate_phases(p0, v0, a0, durations, jerks)


def reference_distance(points: np.ndarray, query: np.ndarray, ub: float) -> np.ndarray:
    """The map's former distance: a k-d tree's nearest point, capped at ``ub``."""
    best = np.full(len(query), ub)
    if len(points):
        tree = cKDTree(points, leafsize=16, balanced_tree=False, compact_nodes=False)
        d, _ = tree.query(query, k=1, distance_upper_bound=ub)
        np.minimum(best, d, out=best)
    return best


def reference_directions(yaw_rad: float, config: PlannerConfig) -> np.ndarray:
    th = np.linspace(-0.5, 0.5, config.n_azimuth) * math.radians(config.hfov_deg)
    ph = np.linspace(-0.5, 0.5, config.n_elevation) * math.radians(config.vfov_deg)
    if config.n_azimuth == 1:
        th = np.zeros(1)
    if config.n_elevation == 1:
        ph = np.zeros(1)
    TH, PH = np.meshgrid(th + yaw_rad, ph, indexing="ij")
    return np.stack(
        [np.cos(TH) * np.cos(PH), np.sin(TH) * np.cos(PH), np.sin(PH)], axis=-1
    ).reshape(-1, 3)


def reference_costs(dirs, goal_dir, last_dir, config):
    g = np.asarray(goal_dir, dtype=float)
    gxy = g[:2] / max(float(np.hypot(g[0], g[1])), 1e-12)
    dxy = dirs[:, :2] / np.maximum(np.hypot(dirs[:, 0], dirs[:, 1]), 1e-12)[:, None]
    horiz = np.arccos(np.clip(dxy @ gxy, -1.0, 1.0))
    el_d = np.arctan2(dirs[:, 2], np.hypot(dirs[:, 0], dirs[:, 1]))
    el_g = math.atan2(g[2], math.hypot(g[0], g[1]))
    cost = horiz**2 + (config.vertical_weight * (el_d - el_g)) ** 2
    if last_dir is not None:
        last = np.arccos(np.clip(dirs @ np.asarray(last_dir, dtype=float), -1.0, 1.0))
        cost = cost + config.last_weight * last**2
    return cost


def reference_arc_table(base: Primitive, sig0: float, span: float, dist: float):
    seg = base.segments
    one = Segments(*(x[None] for x in (seg.t, seg.p, seg.v, seg.a, seg.j)))
    cand = np.zeros(1025, dtype=np.int64)
    for _ in range(6):
        sig = sig0 + np.linspace(0.0, span, 1025)
        pts = segment_positions_speeds(one, cand, sig)[:, :3]
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        if arc[-1] >= dist:
            break
        span *= 2.0
    return arc, sig


def reference_backup_times(fine, tf, sf, clear, t_end, config, n_eval: int = 40):
    n, M = fine.shape[:2]
    stride = max(1, -(-M // n_eval))
    idx = np.arange(0, M, stride)
    speed = fine[:, :, 3]
    dt = np.maximum(np.diff(tf, axis=1), 1e-9)
    du = np.zeros_like(speed)
    if M > 2:
        du[:, 1:-1] = (speed[:, 2:] - speed[:, :-2]) / (dt[:, 1:] + dt[:, :-1])
        du[:, -1] = du[:, -2]
    du[:, 0] = (speed[:, 1] - speed[:, 0]) / dt[:, 0]
    u_k, a_k = speed[:, idx], du[:, idx]
    limits = AxisLimits(j_max=config.j_stop_mps3, a_max=config.a_stop_mps2)
    d_stop = general_velocity_change(
        np.zeros(u_k.size), u_k.reshape(-1), a_k.reshape(-1), np.zeros(u_k.size), limits
    ).p[:, -1]
    d_stop = np.maximum(d_stop.reshape(u_k.shape), 0.0)
    t_k = tf[:, idx]
    fits = (sf[:, idx] + d_stop + config.backup_margin_m <= clear[:, None] + 1e-9) & (
        t_k <= t_end[:, None] + 1e-9
    )
    # the latest fitting point before the first one that does not fit
    first_bad = np.where(fits.all(axis=1), fits.shape[1], np.argmin(fits, axis=1))
    out = np.full(n, np.nan)
    ok = first_bad > 0
    out[ok] = t_k[np.flatnonzero(ok), first_bad[ok] - 1]
    # a branch sooner than min_commit_s after the start commits to nothing but a twitch
    out[out - tf[:, 0] < config.min_commit_s - 1e-9] = np.nan
    return out


def reference_check(
    seg: Segments,
    tau0: np.ndarray,
    memory,
    *,
    buffer_m: float,
    length_m: float,
    config: PlannerConfig,
    observe: np.ndarray | None = None,
    fence: tuple[np.ndarray, np.ndarray] | None = None,
) -> CheckResult:
    """The collision check as array code with a query per round (its former body)."""
    b = float(buffer_m)
    n = seg.t.shape[0]
    tau0 = np.asarray(tau0, dtype=float).reshape(n)
    h, finest = config.trace_sample_step_m, config.trace_min_step_m
    vb = np.sqrt(np.sum(seg.speed_bound() ** 2, axis=-1))
    ab = np.sqrt(np.sum(seg.accel_bound() ** 2, axis=-1))
    v_end = np.sqrt(np.sum(seg.v[..., -1] ** 2, axis=-1))
    # a time that surely covers length_m: the phases left, then the coast at |v_f|
    phases_left = np.maximum(seg.t[..., -1].max(axis=1) - tau0, 0.0)
    horizon = phases_left + length_m / np.maximum(v_end, 1e-9)
    horizon = np.where((vb > 1e-9) & (v_end > 1e-9), horizon, 0.0)
    m_f = np.clip(np.ceil(horizon * vb / finest).astype(np.int64) + 1, 2, config.trace_max_grid)
    M = int(m_f.max())
    grid = np.arange(M)
    dt = horizon / (m_f - 1)
    tf = tau0[:, None] + np.minimum(grid[None, :], (m_f - 1)[:, None]) * dt[:, None]
    fine = segment_positions_speeds(seg, np.repeat(np.arange(n), M), tf.reshape(-1)).reshape(
        n, M, 4
    )
    sf = np.zeros((n, M))
    np.cumsum(np.linalg.norm(np.diff(fine[:, :, :3], axis=1), axis=2), axis=1, out=sf[:, 1:])
    step = np.where(grid[None, 1:] < m_f[:, None], 1.0, 0.0) * np.minimum(
        (vb * dt)[:, None],
        0.5 * dt[:, None] * (fine[:, :-1, 3] + fine[:, 1:, 3]) + 0.5 * (ab * dt * dt)[:, None],
    )
    bf = np.zeros((n, M))
    np.cumsum(step, axis=1, out=bf[:, 1:])
    sel, n_s = _pick_samples(sf, m_f, h, float(length_m))
    rows = np.arange(n)[:, None]
    # space no view has observed is unknown, not free: cut each path at its first
    # unobserved sample (not in RTIP.md; see the module docstring)
    unknown = np.full((n, 2), np.inf)
    samples = fine[rows, sel, :3]
    obs = np.ones(sel.shape, dtype=bool)
    if config.observed_only:
        obs = memory.observed(
            samples.reshape(-1, 3),
            half_fov_rad=0.5 * math.radians(config.hfov_deg),
            range_m=config.sensor_range_m,
            near_m=config.observed_near_m,
            margin_m=config.observed_margin_fraction * b,
        ).reshape(sel.shape)
        obs[:, 0] = True
        obs |= sf[rows, sel] >= length_m  # the end sample past the check length
        if observe is not None:
            obs[~np.asarray(observe, dtype=bool)] = True
    if fence is not None:
        lo, hi = (np.asarray(x, dtype=float).reshape(1, 1, 3) for x in fence)
        out = np.maximum(np.maximum(lo - samples, samples - hi), 0.0)
        obs &= np.all(out <= out[:, :1, :] + 1e-9, axis=2)
    if config.observed_only or fence is not None:
        blind = ~obs & (np.arange(sel.shape[1])[None, :] < n_s[:, None])
        cut = np.flatnonzero(blind.any(axis=1))
        first = np.argmax(blind[cut], axis=1)
        n_s = n_s.copy()
        n_s[cut] = first
        last = sel[cut, first - 1]
        unknown[cut, 0], unknown[cut, 1] = sf[cut, last], tf[cut, last]
    gaps = np.diff(bf[rows, sel], axis=1)
    ub = b + max(float(gaps.max(initial=0.0)), finest)
    ff = np.full((n, M), np.nan)
    fail = np.full((n, 4), np.inf)  # first collision (m, s), first point inside (m, s)
    cap = 4 * n * sel.shape[1] + 16
    pieces = np.zeros((cap, 3), dtype=np.int64)
    spare = np.zeros((cap, 3), dtype=np.int64)
    qc = np.zeros(n * sel.shape[1] + cap, dtype=np.int64)
    qi = np.zeros_like(qc)
    win = np.array([0, config.trace_window_samples, 0, 0], dtype=np.int64)
    fq = np.zeros(0)
    m, n_pieces, rounds, n_queries = 0, 0, 0, 0
    while True:
        n_pieces, m = _trace_round(
            qc, qi, fq, m, ff, sf, bf, tf, sel, n_s, fail, pieces, n_pieces, spare, win,
            b, finest,
        )  # fmt: skip
        if m == 0:
            break
        fq = memory.distance(fine[qc[:m], qi[:m], :3], ub)
        rounds += 1
        n_queries += m
    # the piece ending at a point inside the buffer always fails at the finest level;
    # should rounding leave one without, the point itself bounds the collision
    late = fail[:, 2] < fail[:, 0]
    fail[late, 0], fail[late, 1] = fail[late, 2], fail[late, 3]
    obstacle_t = np.where(np.isfinite(fail[:, 0]), fail[:, 1], np.inf)
    blind = unknown[:, 0] < fail[:, 0]
    fail[blind, 0], fail[blind, 1] = unknown[blind, 0], unknown[blind, 1]
    fail_s, fail_t = fail[:, 0], fail[:, 1]
    free = ~np.isfinite(fail_s)
    t_end = np.where(free, tf[np.arange(n), sel[np.arange(n), n_s - 1]], fail_t)
    clear = np.where(free, length_m, np.minimum(fail_s, length_m))
    backup = reference_backup_times(fine, tf, sf, clear, t_end, config)
    return CheckResult(free, fail_s, clear, t_end, rounds, n_queries, backup, obstacle_t)


# ------------------------------------------------------------------ helpers and data
def pole_cloud(rng: np.random.Generator, n_poles: int = 40, ground: bool = True) -> np.ndarray:
    """Points on vertical poles (and, maybe, a patch of ground), noisy, m."""
    xy = rng.uniform([0.0, -5.0], [12.0, 5.0], size=(n_poles, 2))
    k = rng.integers(0, n_poles, 6000)
    th = rng.uniform(0.0, 2.0 * math.pi, 6000)
    r = rng.uniform(0.08, 0.4, n_poles)[k]
    pts = np.column_stack(
        [xy[k, 0] + r * np.cos(th), xy[k, 1] + r * np.sin(th), rng.uniform(0.0, 3.0, 6000)]
    )
    if ground:
        g = rng.uniform([0.0, -5.0], [12.0, 5.0], size=(3000, 2))
        pts = np.vstack([pts, np.column_stack([g, np.zeros(len(g))])])
    return pts + rng.normal(scale=0.005, size=pts.shape)


def random_batch(rng: np.random.Generator, n: int, p0=(0.0, 0.0, 1.5)) -> Segments:
    v0 = rng.uniform(-1.0, 5.0, 3) * np.array([1.0, 0.5, 0.2])
    a0 = rng.uniform(-3.0, 3.0, 3)
    dirs = sample_directions(float(rng.uniform(-0.5, 0.5)), CFG)[rng.choice(25, n, False)]
    speed = float(rng.choice([0.5, 2.0, 5.0]))
    return general_velocity_change(np.array(p0), v0, a0, speed * dirs, CFG.limits)


def flown_map(seed: int, *, views: bool = True, seconds: float = 1.5) -> PlannerMap:
    """A map filled by a synthetic camera flying straight through a random forest."""
    rng = np.random.default_rng(seed)
    poles = random_forest(rng, n_poles=60, x_range_m=(3.0, 30.0), y_range_m=(-6.0, 6.0))
    m = PlannerMap(chunk_period_s=0.1, keep_radius_m=6.0)
    for k in range(int(seconds * 60)):
        t = k / 60.0
        p = np.array([-4.0 + 5.0 * t, 0.2 * math.sin(t), 1.5])
        yaw = 0.3 * math.sin(2.0 * t)
        cloud, view = synthetic_view(p, yaw, poles, stamp_s=t)
        m.add(t, cloud, p, yaw, view=view if views else None)
    return m


def assert_same(a: CheckResult, b: CheckResult) -> None:
    for name in ("free", "collision_m", "clear_m", "t_end_rel", "backup_t_rel", "obstacle_t_rel"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.rounds, a.n_queries) == (b.rounds, b.n_queries)


# ---------------------------------------------------------------------- point grids
@pytest.mark.parametrize("cell", [0.25, 0.5, 1.0])
def test_grid_distance_is_the_k_d_trees_to_the_bit(cell: float) -> None:
    rng = np.random.default_rng(int(cell * 100))
    pts = pole_cloud(rng)
    grid = PointGrid(cell, capacity=16, bits=4)  # small: grows and rehashes on the way
    for part in np.array_split(pts, 7):
        grid.insert(part)
    q = np.column_stack(
        [rng.uniform(-2, 14, 4000), rng.uniform(-7, 7, 4000), rng.uniform(-0.5, 3.5, 4000)]
    )
    for ub in (0.3, 1.0, 2.5, 40.0, np.inf):
        np.testing.assert_array_equal(grid.distance(q, ub), reference_distance(pts, q, ub))
    grid.clear()
    np.testing.assert_array_equal(grid.distance(q[:10], 1.0), np.full(10, 1.0))
    grid.insert(pts[:50])
    np.testing.assert_array_equal(grid.distance(q, 1.0), reference_distance(pts[:50], q, 1.0))


def test_grid_points_on_cell_boundaries_and_exact_hits() -> None:
    cell = 0.5
    lattice = np.array(
        [
            [i * cell, j * cell, k * cell]
            for i in range(-3, 4)
            for j in range(-3, 4)
            for k in range(3)
        ]
    )
    grid = PointGrid(cell)
    grid.insert(lattice)
    q = np.vstack([lattice[::5], lattice[::7] + 1e-17, np.array([[0.25, 0.25, 0.25]])])
    for ub in (1e-9, 0.25, 0.5, 0.75):
        np.testing.assert_array_equal(grid.distance(q, ub), reference_distance(lattice, q, ub))


def test_grid_after_removals_is_the_k_d_tree_of_what_is_left() -> None:
    rng = np.random.default_rng(9)
    pts = pole_cloud(rng)
    chunks = np.array_split(pts[rng.permutation(len(pts))], 12)
    grid = PointGrid(0.5, capacity=16, bits=2)
    left = list(range(12))
    q = np.column_stack(
        [rng.uniform(-2, 14, 2000), rng.uniform(-7, 7, 2000), rng.uniform(-0.5, 3.5, 2000)]
    )
    for c in chunks:
        grid.insert(c)
    for gone in rng.permutation(12)[:9]:  # chunks forgotten one by one, some re-added
        grid.remove(chunks[gone])
        left.remove(int(gone))
        if gone % 3 == 0:
            grid.insert(chunks[gone])
            left.append(int(gone))
        kept = np.vstack([chunks[k] for k in left])
        assert grid.size == len(kept)
        np.testing.assert_array_equal(grid.distance(q, 1.2), reference_distance(kept, q, 1.2))


def test_voxel_set_after_removals_is_the_set_of_what_is_left() -> None:
    rng = np.random.default_rng(10)
    keys = np.unique(rng.integers(0, 1 << 62, 6000))
    s = VoxelSet(bits=4)
    s.reserve(len(keys))
    from tubefly.planning.pointgrid import set_insert

    for k in keys:
        set_insert(s.table, int(k), s.bits)
    s.size = len(keys)
    gone = rng.choice(keys, 3000, replace=False)
    s.remove(np.concatenate([gone, gone[:10]]))  # twice: the second time absent
    assert s.size == len(keys) - 3000
    left = set(keys.tolist()) - set(gone.tolist())
    assert all(int(k) in s for k in left) and not any(int(k) in s for k in gone)


def test_voxel_set_holds_what_was_inserted() -> None:
    rng = np.random.default_rng(3)
    keys = rng.integers(0, 1 << 62, 5000)
    s = VoxelSet(bits=4)
    s.reserve(len(keys))
    from tubefly.planning.pointgrid import set_insert

    fresh = [set_insert(s.table, int(k), s.bits) for k in keys[:2500]]
    assert all(fresh)
    assert not any(set_insert(s.table, int(k), s.bits) for k in keys[:100])
    assert all(int(k) in s for k in keys[:2500]) and not any(int(k) in s for k in keys[2500:2600])
    s.reset(keys[2500:])
    assert all(int(k) in s for k in keys[2500:2600]) and not any(int(k) in s for k in keys[:100])


# ---------------------------------------------------------------------- the map
@pytest.mark.parametrize("seed", range(3))
def test_map_distance_is_the_trees_over_kept_points_and_newest_cloud(seed: int) -> None:
    m = flown_map(seed)
    kept = m.points()
    newest = m.newest
    assert newest is not None and newest.tree is not None
    both = np.vstack([kept, newest.tree.data])
    rng = np.random.default_rng(seed)
    q = np.column_stack(
        [rng.uniform(-5, 10, 3000), rng.uniform(-6, 6, 3000), rng.uniform(0, 3, 3000)]
    )
    for ub in (0.5, 1.5, 5.0):
        np.testing.assert_array_equal(m.distance(q, ub), reference_distance(both, q, ub))
        np.testing.assert_array_equal(
            m.newest_only().distance(q, ub), reference_distance(newest.tree.data, q, ub)
        )


def test_map_keeps_the_first_point_of_each_voxel_in_cloud_order() -> None:
    """The voxel filter: np.unique over the voxel keys, first index, in the cloud's order."""
    rng = np.random.default_rng(5)
    m = PlannerMap(voxel_m=0.05, chunk_period_s=10.0)
    seen: set[int] = set()
    expected = []
    for k in range(5):
        cloud = rng.uniform(0.0, 0.6, size=(800, 3))
        cloud[::97] = np.nan
        m.add(0.01 * k, cloud)
        pts = cloud[np.isfinite(cloud).all(axis=1)]
        cells = np.floor(pts / 0.05).astype(np.int64) + (1 << 20)
        keys = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]
        keys, first = np.unique(keys, return_index=True)
        new = np.array([int(key) not in seen for key in keys], dtype=bool)
        seen.update(int(key) for key in keys)
        expected.append(pts[np.sort(first[new])])
    np.testing.assert_array_equal(m.points(), np.concatenate(expected))


# ------------------------------------------------------------------ the collision check
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("kind", ["views", "poses", "newest", "clouds"])
def test_compiled_check_is_the_array_code_to_the_bit(seed: int, kind: str) -> None:
    rng = np.random.default_rng(100 + seed)
    if kind == "clouds":
        memory = CloudMemory(k=int(rng.choice([1, 10])))
        cloud = pole_cloud(rng, n_poles=10, ground=False)
        memory.add(0.0, cloud, np.array([-3.0, 0.0, 1.5]), 0.0)
    else:
        memory = flown_map(seed, views=kind != "poses")
        if kind == "newest":
            memory = memory.newest_only()
    n = int(rng.integers(1, 26))
    p0 = (float(rng.uniform(-1, 3)) - 3.0 * (kind == "clouds"), float(rng.uniform(-1, 1)), 1.5)
    seg = random_batch(rng, n, p0)
    tau0 = np.zeros(n) if seed % 2 else rng.uniform(0.0, 0.3, n)
    fence = None
    if seed % 3:
        fence = (np.array([-10.0, -4.0, 0.6]), np.array([40.0, 4.0, 2.2]))
    observe = None if seed % 2 else rng.random(n) < 0.5
    for cfg in (CFG, CFG.model_copy(update={"observed_only": False, "trace_max_grid": 64})):
        kw = dict(buffer_m=float(rng.uniform(0.3, 0.7)), length_m=5.5, config=cfg)
        kw.update(observe=observe, fence=fence)
        assert_same(
            check_primitives(seg, tau0, memory, **kw), reference_check(seg, tau0, memory, **kw)
        )


@pytest.mark.parametrize("seed", range(8))
def test_the_check_reads_its_fine_grid_only_as_far_as_it_evaluates_it(seed: int) -> None:
    """Short check lengths: most of each grid lies past them, never evaluated (_prepare)."""
    rng = np.random.default_rng(300 + seed)
    memory = flown_map(seed, views=seed % 2 == 0)
    n = int(rng.integers(1, 26))
    seg = random_batch(rng, n, (float(rng.uniform(-1, 3)), float(rng.uniform(-1, 1)), 1.5))
    tau0 = rng.uniform(0.0, 0.3, n) if seed % 3 else np.zeros(n)
    for cfg in (CFG, CFG.model_copy(update={"trace_max_grid": 64})):
        kw = dict(buffer_m=float(rng.uniform(0.3, 0.7)), length_m=float(rng.uniform(0.3, 4.0)))
        kw.update(config=cfg)
        assert_same(
            check_primitives(seg, tau0, memory, **kw), reference_check(seg, tau0, memory, **kw)
        )


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("kind", ["views", "clouds"])
def test_checking_rows_of_a_batch_is_checking_that_subset(seed: int, kind: str) -> None:
    """``rows`` (the search's batches, gathered in the kernel) = the smaller batch itself."""
    rng = np.random.default_rng(500 + seed)
    if kind == "clouds":
        memory = CloudMemory(k=10)
        cloud = pole_cloud(np.random.default_rng(100 + seed), n_poles=10, ground=False)
        memory.add(0.0, cloud, np.array([-3.0, 0.0, 1.5]), 0.0)
    else:
        memory = flown_map(seed)
    n = int(rng.integers(2, 26))
    seg = random_batch(rng, n, (float(rng.uniform(-1, 3)), float(rng.uniform(-1, 1)), 1.5))
    rows = rng.permutation(n)[: int(rng.integers(1, n + 1))].astype(np.int64)
    tau0 = rng.uniform(0.0, 0.3, len(rows))
    kw = dict(buffer_m=float(rng.uniform(0.3, 0.7)), length_m=5.5, config=CFG)
    subset = Segments(seg.t[rows], seg.p[rows], seg.v[rows], seg.a[rows], seg.j[rows])
    assert_same(
        check_primitives(seg, tau0, memory, rows=rows, **kw),
        check_primitives(subset, tau0, memory, **kw),
    )


# -------------------------------------------------------------------------- primitives
def test_velocity_change_fast_path_is_the_general_one() -> None:
    rng = np.random.default_rng(11)
    lim = CFG.limits
    for _ in range(200):
        n = int(rng.integers(1, 30))
        p0, v0, a0 = rng.normal(size=3), rng.normal(size=3) * 3, rng.normal(size=3) * 4
        vf = rng.normal(size=(n, 3)) * 3
        vf[::4] = v0 + rng.normal(size=3) * 0.3  # small changes: the softer jerk
        fast = velocity_change_segments(p0, v0, a0, vf, limits=lim)
        ref = general_velocity_change(p0, v0, a0, vf, lim)
        for a, b in zip(
            (fast.t, fast.p, fast.v, fast.a, fast.j),
            (ref.t, ref.p, ref.v, ref.a, ref.j),
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)
        state = np.array([p0, v0, a0, np.zeros(3)])
        dirs = vf / np.linalg.norm(vf, axis=1)[:, None]
        cand = build_candidates(state, dirs, CFG, speed_mps=3.0)
        ref = general_velocity_change(p0, v0, a0, 3.0 * dirs, lim)
        np.testing.assert_array_equal(cand.p, ref.p)
        np.testing.assert_array_equal(cand.t, ref.t)
        # one speed per direction (the planner's batch kernel)
        speeds = rng.uniform(0.0, 6.0, size=n)
        cand = build_candidates(state, dirs, CFG, speed_mps=speeds)
        ref = general_velocity_change(p0, v0, a0, speeds[:, None] * dirs, lim)
        for a, b in zip(
            (cand.t, cand.p, cand.v, cand.a, cand.j),
            (ref.t, ref.p, ref.v, ref.a, ref.j),
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)
        u, acc = float(rng.uniform(0, 6)), float(rng.normal() * 5)
        stop = AxisLimits(j_max=CFG.j_stop_mps3, a_max=CFG.a_stop_mps2)
        d = general_velocity_change(0.0, u, acc, 0.0, stop).p[-1]
        assert stop_distance_nb(u, acc, CFG.j_stop_mps3, CFG.a_stop_mps2) == d
        assert stopping_distance_along(u, acc, a_stop=CFG.a_stop_mps2, j_max=CFG.j_stop_mps3) == d


def test_linspace_is_numpys() -> None:
    rng = np.random.default_rng(2)
    for _ in range(3000):
        a = float(rng.normal() * rng.choice([1e-3, 1.0, 100.0]))
        b = a + float(rng.exponential() * rng.choice([0.0, 1e-12, 1e-3, 1.0, 10.0]))
        n = int(rng.choice([1, 2, 3, 33, 1025]))
        np.testing.assert_array_equal(linspace_np(a, b, n), np.linspace(a, b, n))


def test_path_stop_arc_table_is_the_array_code() -> None:
    rng = np.random.default_rng(4)
    for _ in range(40):
        prim = Primitive.velocity_change(
            0.0, rng.normal(size=3), rng.normal(size=3) * 3, rng.normal(size=3) * 3,
            rng.normal(size=3) * 3, limits=CFG.limits,
        )  # fmt: skip
        t0 = float(rng.uniform(0.0, 1.0))
        stop = PathStop.along(prim, t0, a_stop=CFG.a_stop_mps2, j_max=CFG.j_stop_mps3)
        u0 = float(np.linalg.norm(prim.state(t0)[1]))
        dist = float(stop.speed.p[0, -1])
        arc, sig = reference_arc_table(prim, t0, 2.0 * dist / max(u0, 0.5) + 0.1, dist)
        # the table ends at its first point past the stopping distance, or is whole
        k = len(stop.arc_m)
        assert k == len(arc) or stop.arc_m[-2] <= dist * (1 + 1e-9) + 1e-9 < stop.arc_m[-1]
        np.testing.assert_array_equal(stop.arc_m, arc[:k])
        np.testing.assert_array_equal(stop.sigma_s, sig[:k])
        # and interpolates as the whole table over the stop's travel
        s = np.linspace(0.0, dist, 101)
        np.testing.assert_array_equal(
            np.interp(s, stop.arc_m, stop.sigma_s), np.interp(s, arc, sig)
        )
        for t_s in np.linspace(t0, stop.end_s + 0.1, 23):
            assert stop.sigma_at(t_s) == float(np.interp(stop._speed(t_s)[0], arc, sig))


def test_directions_and_costs_are_the_array_code() -> None:
    rng = np.random.default_rng(8)
    for cfg in (CFG, CFG.model_copy(update={"n_azimuth": 1, "n_elevation": 7})):
        for _ in range(200):
            yaw = float(rng.uniform(-4, 4))
            dirs = sample_directions(yaw, cfg)
            np.testing.assert_array_equal(dirs, reference_directions(yaw, cfg))
            g = rng.normal(size=3)
            g /= np.linalg.norm(g)
            last = dirs[int(rng.integers(len(dirs)))]
            for lst in (None, last):
                np.testing.assert_array_equal(
                    direction_costs(dirs, g, lst, cfg), reference_costs(dirs, g, lst, cfg)
                )


def test_sum_is_numpys() -> None:
    rng = np.random.default_rng(3)
    for trial in range(5000):
        n = int(rng.integers(0, 129))
        x = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 3, size=n)
        if trial % 5 == 0:
            x[rng.random(n) < 0.5] = rng.choice([0.0, -0.0])
        assert np.float64(sum_np(x)).tobytes() == np.sum(x).tobytes()
    with pytest.raises(ValueError):
        sum_np(np.zeros(129))


def reference_plan_samples(seg: Segments, offset, tau, end_rel, n, lo, hi):
    """The array code of RtipPlanner.plan_clear that _plan_samples replaced."""
    seg = seg.translated(offset)
    one = Segments(*(x[None] for x in (seg.t, seg.p, seg.v, seg.a, seg.j)))
    rel = np.linspace(tau, end_rel, n)
    pts = segment_positions_speeds(one, np.zeros(len(rel), dtype=np.int64), rel)[:, :3]
    length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    gap = float(np.max(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    out = np.maximum(np.maximum(lo - pts, pts - hi), 0.0)
    return pts, length, gap, bool(np.all(out <= out[:1] + 1e-9))


def test_plan_samples_are_the_array_code() -> None:
    rng = np.random.default_rng(11)
    for trial in range(300):
        prim = Primitive.velocity_change(
            0.0, rng.normal(size=3) * 20, rng.normal(size=3) * 3, rng.normal(size=3) * 3,
            rng.normal(size=3) * 3, limits=CFG.limits,
        )  # fmt: skip
        s = prim.segments
        offset = rng.normal(size=3) * (0.0 if trial % 3 == 0 else 1.0)
        tau = float(rng.uniform(0.0, 1.0))
        end_rel = tau + float(rng.choice([0.0, 1e-4, rng.uniform(0.0, 3.0)]))
        lo = rng.normal(size=3) * 20 - np.array([0.0, 0.0, np.inf if trial % 4 == 0 else 0.0])
        hi = lo + rng.uniform(0.0, 40.0, size=3)
        got = _plan_samples(
            s.t[None], s.p[None], s.v[None], s.a[None], s.j[None], offset, tau, end_rel, 33,
            lo, hi,
        )  # fmt: skip
        want = reference_plan_samples(s, offset, tau, end_rel, 33, lo, hi)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1:] == want[1:]


def reference_direction_speeds(dirs, goal_dir, cruise_mps, config):
    """The array code of direction_speeds that _away_speeds replaced."""
    d_xy = dirs[:, :2]
    g_xy = np.asarray(goal_dir, dtype=float)[:2]
    norms = np.linalg.norm(d_xy, axis=1) * float(np.linalg.norm(g_xy))
    cos = np.where(norms > 1e-9, (d_xy @ g_xy) / np.maximum(norms, 1e-12), 1.0)
    full, away = (math.cos(math.radians(a)) for a in config.away_angles_deg)
    frac = np.clip((cos - away) / (full - away), 0.0, 1.0)
    slow = min(config.away_speed_mps, cruise_mps)
    return slow + frac * (cruise_mps - slow)


def test_direction_speeds_are_the_array_code() -> None:
    rng = np.random.default_rng(12)
    for trial in range(500):
        dirs = sample_directions(float(rng.uniform(-4, 4)), CFG)
        if trial % 7 == 0:
            dirs[int(rng.integers(len(dirs)))] = [0.0, 0.0, 1.0]  # vertical
        g = rng.normal(size=3)
        if trial % 11 == 0:
            g[:2] = 0.0
        g /= np.linalg.norm(g)
        cruise = float(rng.choice([0.3, 1.0, rng.uniform(0.0, 5.0), CFG.v_max_mps]))
        np.testing.assert_array_equal(
            direction_speeds(dirs, g, cruise, CFG), reference_direction_speeds(dirs, g, cruise, CFG)
        )


def reference_candidate_costs(dir_cost, check, config):
    """The array code of candidate_costs that _total_costs replaced."""
    late = config.late_collision_weight * (config.sensor_range_m - check.clear_m) ** 2
    cost = np.where(check.free, dir_cost, dir_cost + late)
    return np.where(np.isfinite(check.backup_t_rel), cost, np.inf)


def test_candidate_costs_are_the_array_code() -> None:
    rng = np.random.default_rng(13)
    for _ in range(500):
        n = int(rng.integers(1, 40))
        backup = rng.uniform(0.0, 2.0, size=n)
        backup[rng.random(n) < 0.3] = np.nan
        inf = np.full(n, np.inf)
        res = CheckResult(
            rng.random(n) < 0.5, inf, rng.uniform(0.0, 6.0, size=n), inf, 1, 1, backup, inf
        )
        dir_cost = rng.exponential(size=n)
        np.testing.assert_array_equal(
            candidate_costs(dir_cost, res, config=CFG),
            reference_candidate_costs(dir_cost, res, CFG),
        )


def reference_cheapest_near(field, i, j):
    """The loop of Guide.direction that cheapest_near replaced."""
    nx, ny = field.shape
    best, bi, bj = math.inf, -1, -1
    for a in range(max(i - 2, 0), min(i + 3, nx)):
        for b in range(max(j - 2, 0), min(j + 3, ny)):
            if field[a, b] < best:
                best, bi, bj = float(field[a, b]), a, b
    return best, bi, bj


def reference_free_cost(si, sj, sval, i, j, cell_m):
    """The array code of Guide.free_cost_at that free_cost replaced."""
    di, dj = np.abs(si - i), np.abs(sj - j)
    octile = np.maximum(di, dj) + (math.sqrt(2.0) - 1.0) * np.minimum(di, dj)
    return float(np.min(sval + cell_m * octile))


def test_guide_kernels_are_the_python_code() -> None:
    rng = np.random.default_rng(14)
    for _ in range(500):
        nx, ny = (int(x) for x in rng.integers(1, 30, size=2))
        field = rng.exponential(size=(nx, ny)) * 10.0
        field[rng.random((nx, ny)) < 0.4] = np.inf
        field[rng.random((nx, ny)) < 0.1] = 1.0  # ties: the first in row-major order
        i, j = (int(x) for x in rng.integers(-4, 34, size=2))
        assert cheapest_near(field, i, j, 2) == reference_cheapest_near(field, i, j)
        m = int(rng.integers(1, 200))
        si, sj = rng.integers(0, nx, size=m), rng.integers(0, ny, size=m)
        sval = rng.uniform(0.0, 80.0, size=m)
        cell = float(rng.choice([0.25, 0.3, 0.5]))
        assert free_cost(si, sj, sval, i, j, cell) == reference_free_cost(si, sj, sval, i, j, cell)
