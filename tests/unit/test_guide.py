"""The planner's guidance (planning/guide.py): the cost-to-go and the guide direction."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from numba import njit

from tubefly.planning.guide import (
    _SQRT2,
    Guide,
    _bucket_dijkstra,
    cost_to_go,
    descend,
    rasterize_blocked,
)

BOX = (np.array([-5.0, -10.0, 0.0]), np.array([60.0, 10.0, 5.0]))


def guide(goal=(30.0, 0.0, 1.5)) -> Guide:
    return Guide(
        np.array(goal), BOX, cell_m=0.25, half_window_m=14.0, lookahead_m=4.0, period_s=0.0
    )


def test_cost_to_go_on_a_free_grid_is_the_octile_distance() -> None:
    blocked = np.zeros((20, 30), dtype=np.uint8)
    seed = np.full(blocked.shape, np.inf)
    seed[3, 4] = 0.0
    cost = cost_to_go(blocked, seed, 0.5)
    di, dj = np.abs(np.arange(20)[:, None] - 3), np.abs(np.arange(30)[None, :] - 4)
    octile = 0.5 * (np.maximum(di, dj) + (math.sqrt(2.0) - 1.0) * np.minimum(di, dj))
    np.testing.assert_allclose(cost, octile, rtol=0, atol=1e-12)


def test_cost_to_go_goes_round_a_wall_and_never_through_it() -> None:
    blocked = np.zeros((21, 21), dtype=np.uint8)
    blocked[10, 0:18] = 1  # a wall along j with a gap at j = 18..20
    seed = np.full(blocked.shape, np.inf)
    seed[20, 0] = 0.0
    cost = cost_to_go(blocked, seed, 1.0)
    assert np.all(np.isinf(cost[blocked == 1]))
    # from (0, 0) the way runs through the gap: at least down to j = 18 and back
    assert cost[0, 0] >= 18 + 18 - 1e-9
    i, j = descend(cost, 0, 0, 200)
    assert (i, j) == (20, 0)


def test_rasterize_marks_the_disc_of_each_point() -> None:
    pts = np.array([[1.0, 1.0]])
    b = rasterize_blocked(pts, 0.0, 0.0, 0.1, 20, 20, 0.3)
    cx = (np.arange(20) + 0.5) * 0.1
    inside = np.hypot(cx[:, None] - 1.0, cx[None, :] - 1.0) <= 0.3
    np.testing.assert_array_equal(b.astype(bool), inside)


def test_in_the_open_the_guide_is_the_straight_line() -> None:
    assert guide().direction(0.0, np.array([0.0, 0.0, 1.5]), np.zeros((0, 3)), 0.5) is None


def test_a_wall_across_the_way_turns_the_guide_toward_its_end() -> None:
    """A wall at x = 5 from y = -8 to y = 2: the way to the goal at (30, 0) runs round its
    end at y = 2, so the guide from (0, 0) points left (+y), not straight on."""
    ys = np.arange(-8.0, 2.0, 0.05)
    wall = np.column_stack([np.full(len(ys), 5.0), ys, np.full(len(ys), 1.0)])
    d = guide().direction(0.0, np.array([0.0, 0.0, 1.5]), wall, 0.5)
    assert d is not None
    assert d[1] > 0.3 and d[0] > 0.0
    assert np.linalg.norm(d) == pytest.approx(1.0)
    # mirrored, the guide turns the other way
    mirrored = wall * np.array([1.0, -1.0, 1.0])
    d2 = guide().direction(0.0, np.array([0.0, 0.0, 1.5]), mirrored, 0.5)
    assert d2 is not None and d2[1] < -0.3


def test_walled_in_the_guide_gives_way_to_the_straight_line() -> None:
    """No way out of the window's grid: None (the caller flies R-TIP's costs)."""
    th = np.linspace(0.0, 2.0 * math.pi, 400)
    ring = np.column_stack([2.0 * np.cos(th), 2.0 * np.sin(th), np.ones(len(th))])
    assert guide().direction(0.0, np.array([0.0, 0.0, 1.5]), ring, 0.5) is None


def test_the_closed_form_free_cost_is_the_dijkstra_on_the_empty_grid() -> None:
    """free_cost_at (octile distance to each source) equals cost_to_go without obstacles
    (up to rounding) on every cell of a field the guide built."""
    g = guide()
    ys = np.arange(-8.0, 2.0, 0.05)
    wall = np.column_stack([np.full(len(ys), 5.0), ys, np.full(len(ys), 1.0)])
    g.direction(0.0, np.array([0.0, 0.0, 1.5]), wall, 0.5)
    si, sj, sval = g._seeds
    assert g._field is not None
    seed = np.full(g._field.shape, np.inf)
    seed[si, sj] = sval
    free = cost_to_go(np.zeros(g._field.shape, dtype=np.uint8), seed, g.cell_m)
    rng = np.random.default_rng(1)
    for i, j in zip(
        rng.integers(0, free.shape[0], 60), rng.integers(0, free.shape[1], 60), strict=True
    ):
        assert g.free_cost_at(int(i), int(j)) == pytest.approx(free[i, j], rel=1e-12, abs=1e-12)


@njit(cache=True)
def cost_to_go_heapq(blocked: np.ndarray, seed: np.ndarray, cell_m: float) -> np.ndarray:
    """cost_to_go as it was: a heapq of (cost, cell) tuples, stale entries skipped.

    Dijkstra on the 8-connected grid of free cells (a diagonal step costs sqrt 2 cells,
    and may not cut the corner of a blocked cell); ``seed`` holds each source cell's
    starting cost (inf elsewhere): the goal's cell 0, the window's edge its straight
    distance to the goal. inf where no seed is reachable. Hand-written: scipy's csgraph
    would need the grid's graph built for every call.
    """
    nx, ny = blocked.shape
    cost = np.full((nx, ny), np.inf)
    heap = [(0.0, 0)]
    heap.pop()
    for i in range(nx):
        for j in range(ny):
            if blocked[i, j] == 0 and seed[i, j] < np.inf:
                cost[i, j] = seed[i, j]
                heapq.heappush(heap, (seed[i, j], i * ny + j))
    while len(heap) > 0:
        c, idx = heapq.heappop(heap)
        i, j = idx // ny, idx % ny
        if c > cost[i, j]:
            continue
        for di in range(-1, 2):
            for dj in range(-1, 2):
                if di == 0 and dj == 0:
                    continue
                a, b = i + di, j + dj
                if a < 0 or b < 0 or a >= nx or b >= ny or blocked[a, b] != 0:
                    continue
                if di != 0 and dj != 0 and (blocked[i + di, j] != 0 or blocked[i, j + dj] != 0):
                    continue
                step = cell_m * (_SQRT2 if di != 0 and dj != 0 else 1.0)
                if c + step < cost[a, b]:
                    cost[a, b] = c + step
                    heapq.heappush(heap, (c + step, a * ny + b))
    return cost


@pytest.mark.parametrize("seed", range(4))
def test_cost_to_go_is_the_heapq_version_bit_for_bit(seed: int) -> None:
    """The indexed heap settles cells of equal cost in another order: the same costs."""
    rng = np.random.default_rng(seed)
    reached = 0
    for trial in range(30):
        nx, ny = rng.integers(5, 60, size=2)
        blocked = (rng.random((nx, ny)) < rng.uniform(0.0, 0.45)).astype(np.uint8)
        sources = np.full((nx, ny), np.inf)
        for _ in range(rng.integers(1, 12)):  # ties: equal seeds, a grid of equal steps
            sources[rng.integers(nx), rng.integers(ny)] = rng.choice([0.0, 1.5, rng.uniform(0, 9)])
        if trial % 3 == 0:  # the window's edge, as the guide seeds it
            sources[0, :] = np.round(rng.uniform(0, 20, size=ny), 1)
        cell = rng.choice([0.25, 0.5, 0.3])
        want = cost_to_go_heapq(blocked, sources, cell)
        got = cost_to_go(blocked, sources, cell)
        assert np.array_equal(want, got), (seed, trial)
        reached += int(np.isfinite(got).sum() > 10)
    assert reached >= 20  # the grids were mostly reachable: the comparison meant something


@njit(cache=True)
def rasterize_blocked_every_pair(
    points_xy: np.ndarray,
    lo_x: float,
    lo_y: float,
    cell_m: float,
    nx: int,
    ny: int,
    radius_m: float,
) -> np.ndarray:
    """rasterize_blocked as it was: every point against every cell within its reach."""
    out = np.zeros((nx, ny), dtype=np.uint8)
    reach = math.ceil(radius_m / cell_m)
    r2 = radius_m * radius_m
    for k in range(points_xy.shape[0]):
        px, py = points_xy[k, 0], points_xy[k, 1]
        ci = math.floor((px - lo_x) / cell_m)
        cj = math.floor((py - lo_y) / cell_m)
        for i in range(max(ci - reach, 0), min(ci + reach + 1, nx)):
            dx = lo_x + (i + 0.5) * cell_m - px
            for j in range(max(cj - reach, 0), min(cj + reach + 1, ny)):
                dy = lo_y + (j + 0.5) * cell_m - py
                if dx * dx + dy * dy <= r2:
                    out[i, j] = 1
    return out


@pytest.mark.parametrize("seed", range(4))
def test_rasterize_blocked_is_every_point_against_every_cell(seed: int) -> None:
    """Grouped by cell with its box shortcuts: the same cells as the plain double loop."""
    rng = np.random.default_rng(seed)
    mixed = 0
    for trial in range(40):
        nx, ny = rng.integers(3, 80, size=2)
        cell = float(rng.choice([0.25, 0.3, 0.5]))
        lo = rng.uniform(-5, 5, size=2)
        # poles: a hundred noisy points around a few centres, some beyond the grid's edge
        centres = lo + rng.uniform(-2.0, 1.0, size=(rng.integers(0, 12), 2)) * [nx, ny] * cell
        pts = [c + rng.normal(scale=rng.choice([0.01, 0.1, 0.3]), size=(100, 2)) for c in centres]
        pts.append(lo + rng.uniform(0, 1, size=(rng.integers(0, 60), 2)) * [nx, ny] * cell)
        xy = np.ascontiguousarray(np.vstack(pts))
        radius = float(rng.choice([0.0, cell, 2 * cell, rng.uniform(0.05, 1.2)]))
        want = rasterize_blocked_every_pair(xy, lo[0], lo[1], cell, nx, ny, radius)
        got = rasterize_blocked(xy, lo[0], lo[1], cell, nx, ny, radius)
        assert np.array_equal(want, got), (seed, trial)
        mixed += int(want.any() and not want.all())
    assert mixed >= 20  # most grids were partly blocked: the comparison meant something


def test_cost_to_go_follows_a_serpentine_far_beyond_its_first_buckets() -> None:
    """A single source and a way round of hundreds of cells (the bucket queue grows):
    the heapq version's costs, and the length of the way in closed form at its end."""
    nx, ny = 41, 30
    blocked = np.zeros((nx, ny), dtype=np.uint8)
    for w in range(1, nx - 1, 2):  # walls across, open at alternate ends
        blocked[w, 1:] = 1 if (w // 2) % 2 == 0 else 0
        blocked[w, :-1] = 1 if (w // 2) % 2 == 1 else blocked[w, :-1]
    sources = np.full((nx, ny), np.inf)
    sources[0, 0] = 0.0
    got = cost_to_go(blocked, sources, 0.25)
    assert np.array_equal(got, cost_to_go_heapq(blocked, sources, 0.25))
    assert np.isfinite(got[nx - 1, 0]) and got[nx - 1, 0] > 0.25 * 20 * (ny - 2)


def test_the_bucket_queue_reports_a_pool_too_small_and_is_exact_with_room() -> None:
    rng = np.random.default_rng(11)
    blocked = (rng.random((30, 25)) < 0.2).astype(np.uint8)
    sources = np.full((30, 25), np.inf)
    sources[0, :] = rng.uniform(3.0, 9.0, size=25)
    blocked[0, :] = 0
    _, done = _bucket_dijkstra(blocked, sources, 0.25, 40)
    assert not done
    cost, done = _bucket_dijkstra(blocked, sources, 0.25, 4 * blocked.size)
    assert done
    assert np.array_equal(cost, cost_to_go_heapq(blocked, sources, 0.25))
