"""Guidance for R-TIP's costs: the way round what the map has seen, toward the goal.

Not in RTIP.md, whose costs compare each candidate with the straight line to the goal:
with a field of view of 60 degrees, a vehicle that meets a row of poles or a pocket
turns the way that costs least *now*, and a way round that first leads away from the
goal is never taken (in the safety sweep, vehicles flew along a world's wall away from
the goal for 20 s, or hopped inside pockets until the timeout). As FASTER (Tordesillas
et al. 2019) and EGO-Planner do with a global search on the map, a cost-to-go is
computed over a grid around the vehicle (:func:`cost_to_go`: Dijkstra, 8-connected)
with the kept obstacle points inflated by the buffer and unknown space free
(optimistic: certification stays the local planner's, exact); the candidates' costs
then compare them with the direction to a point ``guide_lookahead_m`` down that field
(:class:`Guide`), instead of with the straight line. In the open the two are the same.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_SQRT2 = math.sqrt(2.0)


@njit(cache=True)
def rasterize_blocked(
    points_xy: np.ndarray,
    lo_x: float,
    lo_y: float,
    cell_m: float,
    nx: int,
    ny: int,
    radius_m: float,
) -> np.ndarray:
    """Cells ((nx, ny) uint8, 1 = blocked) whose centre is within ``radius_m`` of a point.

    A cell is blocked when ``dx * dx + dy * dy <= radius_m**2`` for some point, ``dx`` and
    ``dy`` from its centre ``lo + (i + 0.5) cell_m`` to the point. The map's points crowd
    into few cells (a pole's column: a hundred points in one or two), so the points are
    grouped by cell, and a group decides a nearby cell at once where its points' box
    lies wholly within the radius or wholly beyond it (by a margin far above rounding);
    only the cells in between test the group's points one by one, and a blocked cell is
    never tested again. The same cells as testing every point against every cell.
    """
    out = np.zeros((nx, ny), dtype=np.uint8)
    reach = math.ceil(radius_m / cell_m)
    r2 = radius_m * radius_m
    sure_in, sure_out = r2 * (1.0 - 1e-9), r2 * (1.0 + 1e-9) + 1e-12
    n = points_xy.shape[0]
    rows = np.empty(n, dtype=np.int64)  # the points within reach of the grid ...
    key = np.empty(n, dtype=np.int64)  # ... and their cell's key
    kept = 0
    for k in range(n):
        i = math.floor((points_xy[k, 0] - lo_x) / cell_m)
        j = math.floor((points_xy[k, 1] - lo_y) / cell_m)
        if -reach <= i < nx + reach and -reach <= j < ny + reach:  # others block nothing
            rows[kept] = k
            key[kept] = (i + reach) * (ny + 2 * reach) + (j + reach)
            kept += 1
    width = ny + 2 * reach
    # group by key: a counting sort (keys below (nx + 2 reach) * width)
    start = np.zeros((nx + 2 * reach) * width + 1, dtype=np.int64)
    for m in range(kept):
        start[key[m] + 1] += 1
    for c in range(1, start.shape[0]):
        start[c] += start[c - 1]
    order = np.empty(kept, dtype=np.int64)
    fill = start[:-1].copy()
    for m in range(kept):
        order[fill[key[m]]] = m
        fill[key[m]] += 1
    g = 0
    while g < kept:  # one group: the points of one cell
        group_key = key[order[g]]
        e = g
        min_x, min_y, max_x, max_y = np.inf, np.inf, -np.inf, -np.inf
        while e < kept and key[order[e]] == group_key:
            k = rows[order[e]]
            px, py = points_xy[k, 0], points_xy[k, 1]
            min_x, max_x = min(min_x, px), max(max_x, px)
            min_y, max_y = min(min_y, py), max(max_y, py)
            e += 1
        gi, gj = group_key // width - reach, group_key % width - reach
        for i in range(max(gi - reach, 0), min(gi + reach + 1, nx)):
            cx = lo_x + (i + 0.5) * cell_m
            near_x = 0.0 if min_x <= cx <= max_x else min(abs(cx - min_x), abs(cx - max_x))
            far_x = max(abs(cx - min_x), abs(cx - max_x))
            for j in range(max(gj - reach, 0), min(gj + reach + 1, ny)):
                if out[i, j]:
                    continue
                cy = lo_y + (j + 0.5) * cell_m
                near_y = 0.0 if min_y <= cy <= max_y else min(abs(cy - min_y), abs(cy - max_y))
                if near_x * near_x + near_y * near_y > sure_out:
                    continue  # every point of the group is beyond the radius
                far_y = max(abs(cy - min_y), abs(cy - max_y))
                if far_x * far_x + far_y * far_y < sure_in:
                    out[i, j] = 1  # every point of the group is within it
                    continue
                for m in range(g, e):
                    k = rows[order[m]]
                    dx = lo_x + (i + 0.5) * cell_m - points_xy[k, 0]
                    dy = lo_y + (j + 0.5) * cell_m - points_xy[k, 1]
                    if dx * dx + dy * dy <= r2:
                        out[i, j] = 1
                        break
        g = e
    return out


@njit(cache=True)
def cost_to_go(blocked: np.ndarray, seed: np.ndarray, cell_m: float) -> np.ndarray:
    """Least path length (m) from each free cell to the cheapest seed, (nx, ny).

    Dijkstra on the 8-connected grid of free cells (a diagonal step costs sqrt 2 cells,
    and may not cut the corner of a blocked cell); ``seed`` holds each source cell's
    starting cost (inf elsewhere): the goal's cell 0, the window's edge its straight
    distance to the goal. inf where no seed is reachable. Hand-written: scipy's csgraph
    would need the grid's graph built for every call.

    The queue is a bucket queue (Dial's, :func:`_bucket_dijkstra`); its pool of entries
    is sized for four per cell and doubled in the rare grid that needs more.
    """
    capacity = 4 * blocked.size + 16
    while True:
        cost, done = _bucket_dijkstra(blocked, seed, cell_m, capacity)
        if done:
            return cost
        capacity *= 2


@njit(cache=True)
def _bucket_dijkstra(
    blocked: np.ndarray, seed: np.ndarray, cell_m: float, capacity: int
) -> tuple[np.ndarray, bool]:
    """:func:`cost_to_go` with at most ``capacity`` queue entries: ``(cost, done)``.

    Buckets one cell step wide, each a stack of (cell, cost) entries in a pool: a cell
    leaves its bucket before any cell that could lower its cost leaves a later one. A
    cell whose cost falls again (rounding at a bucket's edge) is queued again, so in any
    order each cost ends as the least of ``cost + step`` over its neighbours: the least
    path sum, the same bits as a binary heap and the heapq version
    (``tests/unit/test_guide.py``): 0.3 ms for the guide's 112 x 112 window where the
    heap took 1 ms. Each queued cost is that of a path through each cell at most once
    (costs only fall), at most ``sqrt 2`` cells a cell, so the buckets never run out;
    ``done`` is False when the pool does (no array grows inside the loop: that made it
    ten times slower).
    """
    nx, ny = blocked.shape
    n = nx * ny
    cost = np.full((nx, ny), np.inf)
    low, high = np.inf, -np.inf
    for i in range(nx):
        for j in range(ny):
            if blocked[i, j] == 0 and seed[i, j] < np.inf:
                low = min(low, seed[i, j])
                high = max(high, seed[i, j])
    if low == np.inf:
        return cost, True
    inv = 1.0 / cell_m
    head = np.full(int((high - low) * inv) + int(1.5 * n) + 4, -1, dtype=np.int64)
    pool_cell = np.empty(capacity, dtype=np.int64)
    pool_key = np.empty(capacity)
    pool_next = np.empty(capacity, dtype=np.int64)  # the entry below in its bucket
    used = 0
    for i in range(nx):
        for j in range(ny):
            if blocked[i, j] == 0 and seed[i, j] < np.inf:
                if used == capacity:
                    return cost, False
                cost[i, j] = seed[i, j]
                k = int((seed[i, j] - low) * inv)
                pool_cell[used], pool_key[used], pool_next[used] = i * ny + j, seed[i, j], head[k]
                head[k] = used
                used += 1
    pending = used
    k = 0
    while pending > 0:
        e = head[k]
        if e < 0:
            k += 1
            continue
        head[k] = pool_next[e]
        pending -= 1
        idx, c = pool_cell[e], pool_key[e]
        i, j = idx // ny, idx % ny
        if c != cost[i, j]:
            continue  # a lower cost was queued since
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
                    if used == capacity:
                        return cost, False
                    new = c + step
                    cost[a, b] = new
                    kb = max(int((new - low) * inv), k)
                    pool_cell[used], pool_key[used], pool_next[used] = a * ny + b, new, head[kb]
                    head[kb] = used
                    used += 1
                    pending += 1
    return cost, True


@njit(cache=True)
def descend(cost: np.ndarray, i: int, j: int, n_steps: int) -> tuple[int, int]:
    """The cell reached from ``(i, j)`` by ``n_steps`` steps to the cheapest neighbour."""
    nx, ny = cost.shape
    for _ in range(n_steps):
        best, bi, bj = cost[i, j], i, j
        for di in range(-1, 2):
            for dj in range(-1, 2):
                a, b = i + di, j + dj
                if 0 <= a < nx and 0 <= b < ny and cost[a, b] < best:
                    best, bi, bj = cost[a, b], a, b
        if bi == i and bj == j:
            break
        i, j = bi, bj
    return i, j


@njit(cache=True)
def cheapest_near(cost: np.ndarray, i: int, j: int, reach: int) -> tuple[float, int, int]:
    """The least cost within ``reach`` cells of ``(i, j)`` (clipped to the grid), and its cell.

    The first cell of least cost in row-major order; ``(inf, -1, -1)`` when every cell
    there is inf (or none lies on the grid).
    """
    nx, ny = cost.shape
    best, bi, bj = math.inf, -1, -1
    for a in range(max(i - reach, 0), min(i + reach + 1, nx)):
        for b in range(max(j - reach, 0), min(j + reach + 1, ny)):
            if cost[a, b] < best:
                best, bi, bj = cost[a, b], a, b
    return best, bi, bj


@njit(cache=True)
def free_cost(
    seed_i: np.ndarray, seed_j: np.ndarray, seed_cost: np.ndarray, i: int, j: int, cell_m: float
) -> float:
    """The least ``seed_cost + cell_m * octile distance`` from cell ``(i, j)`` to a seed, m.

    :meth:`Guide.free_cost_at` over the sources ``(seed_i, seed_j)`` (int64, at least
    one): the numpy code's arithmetic, element by element.
    """
    best = math.inf
    for k in range(seed_cost.shape[0]):
        di, dj = abs(seed_i[k] - i), abs(seed_j[k] - j)
        octile = max(di, dj) + (_SQRT2 - 1.0) * min(di, dj)
        best = min(best, seed_cost[k] + cell_m * octile)
    return best


class Guide:
    """The guidance direction of one planner (:mod:`tubefly.planning.guide`).

    Args:
        goal: (3,) goal, m, W.
        box: ``(lo, hi)`` (3,) geofence corners, m, W (infinite: no walls).
        cell_m: grid cell, m.
        half_window_m: the grid spans this on each side of the vehicle, m.
        lookahead_m: the guide point's path length down the field, m.
        period_s: the field is recomputed at most this often, s (between, it is reused).
    """

    def __init__(
        self,
        goal: np.ndarray,
        box: tuple[np.ndarray, np.ndarray],
        *,
        cell_m: float,
        half_window_m: float,
        lookahead_m: float,
        period_s: float,
    ) -> None:
        self.goal = np.asarray(goal, dtype=float).reshape(3)
        self.box = box
        self.cell_m = float(cell_m)
        self.half_window_m = float(half_window_m)
        self.lookahead_m = float(lookahead_m)
        self.period_s = float(period_s)
        self._t_field = -math.inf
        self._field: np.ndarray | None = None
        self._seeds = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
        self._origin = np.zeros(2)

    def _update(self, position: np.ndarray, points: np.ndarray, buffer_m: float) -> None:
        """Recompute the cost-to-go over the window around ``position``."""
        c, w = self.cell_m, self.half_window_m
        lo, hi = self.box
        x0 = max(position[0] - w, lo[0] + buffer_m) if np.isfinite(lo[0]) else position[0] - w
        y0 = max(position[1] - w, lo[1] + buffer_m) if np.isfinite(lo[1]) else position[1] - w
        x1 = min(position[0] + w, hi[0] - buffer_m) if np.isfinite(hi[0]) else position[0] + w
        y1 = min(position[1] + w, hi[1] - buffer_m) if np.isfinite(hi[1]) else position[1] + w
        nx, ny = max(int((x1 - x0) / c), 1), max(int((y1 - y0) / c), 1)
        # slightly optimistic (half a cell): the grid guides, the certification is exact
        radius = max(buffer_m - 0.5 * c, 0.0)
        xy = np.ascontiguousarray(points[:, :2], dtype=float)
        blocked = rasterize_blocked(xy, x0, y0, c, nx, ny, radius)
        cx = x0 + (np.arange(nx) + 0.5) * c
        cy = y0 + (np.arange(ny) + 0.5) * c
        seed = np.full((nx, ny), np.inf)
        ring = np.zeros((nx, ny), dtype=bool)
        # the window's edges where it is not the fence: beyond is unknown, hence free
        if x0 - c < position[0] - w + 1e-9:
            ring[0, :] = True
        if x1 + c > position[0] + w - 1e-9:
            ring[-1, :] = True
        if y0 - c < position[1] - w + 1e-9:
            ring[:, 0] = True
        if y1 + c > position[1] + w - 1e-9:
            ring[:, -1] = True
        dist = np.hypot(cx[:, None] - self.goal[0], cy[None, :] - self.goal[1])
        seed[ring] = dist[ring]
        gi = int((self.goal[0] - x0) // c)
        gj = int((self.goal[1] - y0) // c)
        if 0 <= gi < nx and 0 <= gj < ny:
            # the goal's own neighbourhood (it may lie within the buffer of a pole)
            near = dist <= max(c, 0.5)
            seed[near] = dist[near]
        self._field = cost_to_go(blocked, seed, c)
        # the sources, for the cost without obstacles (free_cost_at)
        si, sj = np.nonzero(np.isfinite(seed))
        self._seeds = (si, sj, seed[si, sj])
        self._origin = np.array([x0, y0])

    def free_cost_at(self, i: int, j: int) -> float:
        """The cost-to-go of cell ``(i, j)`` on the grid without obstacles, m.

        In closed form (the octile distance to each source plus its cost; a Dijkstra
        on the empty grid gives the same up to rounding, at several ms a field).
        """
        si, sj, sval = self._seeds
        if sval.size == 0:
            return math.inf
        return free_cost(si, sj, sval, i, j, self.cell_m)

    def due(self, t_s: float) -> bool:
        """Whether the next :meth:`direction` at ``t_s`` recomputes the field."""
        return self._field is None or t_s - self._t_field >= self.period_s - 1e-9

    def direction(
        self, t_s: float, position: np.ndarray, points: np.ndarray | None, buffer_m: float
    ) -> np.ndarray | None:
        """Unit (3,) direction from ``position`` toward the guide point, or None.

        ``points`` ((n, 3) m, W: the map's obstacle points) are needed only when the
        field is :meth:`due`. None where the map does not lengthen the way to the
        goal, or the field gives none (the vehicle's neighbourhood unreachable, or the
        guide point on the vehicle): the caller then uses the straight line.
        """
        p = np.asarray(position, dtype=float)
        if self.due(t_s):
            assert points is not None
            self._update(p, points, buffer_m)
            self._t_field = float(t_s)
        field = self._field
        assert field is not None
        c = self.cell_m
        nx, ny = field.shape
        i = int((p[0] - self._origin[0]) // c)
        j = int((p[1] - self._origin[1]) // c)
        # the vehicle's cell may be blocked on the grid (within a cell of the buffer):
        # start from the cheapest reachable cell next to it
        best, bi, bj = cheapest_near(field, i, j, 2)
        if not math.isfinite(best):
            return None
        if 0 <= i < nx and 0 <= j < ny and field[i, j] <= self.free_cost_at(i, j) + 1e-6:
            return None  # the map does not lengthen the way: the straight line
        si, sj = descend(field, bi, bj, max(round(self.lookahead_m / c), 1))
        target = self._origin + (np.array([si, sj]) + 0.5) * c
        d_xy = target - p[:2]
        # the norms as np.linalg.norm computes them (sqrt of the dot product)
        n_xy = math.sqrt(float(d_xy.dot(d_xy)))
        if n_xy < 0.5 * c:
            return None
        to_goal = self.goal - p
        d_goal = math.sqrt(float(to_goal.dot(to_goal)))
        dz = float(to_goal[2]) * min(1.0, n_xy / max(d_goal, 1e-9))
        v = np.array([d_xy[0], d_xy[1], dz])
        return v / math.sqrt(float(v.dot(v)))
