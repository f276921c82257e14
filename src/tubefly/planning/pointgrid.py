"""Compiled spatial hashing: exact nearest-point distances and voxel sets without k-d trees.

The planner's map (:mod:`tubefly.planning.map`) asks, hundreds of times per cycle, for the
distance from a path sample to the nearest kept obstacle point, capped at a bound; and
for each new cloud, which of its voxels are new. Both used to cross into Python per call
(scipy's k-d trees, built twice a cycle, and a numba typed dict); here they are compiled
kernels over flat arrays that the collision check calls from inside its own kernel.

- :class:`PointGrid`: points hashed into cubic cells of side ``cell_m`` (open addressing,
  linear probing, one linked list of points per cell). Insertion is O(1) a point;
  a query visits the cells within its bound, nearest-distance pruned.
- :class:`VoxelSet`: a set of int64 voxel keys (open addressing), insert-if-absent.

Exactness: a capped query returns, like ``cKDTree.query(q, k=1,
distance_upper_bound=ub)`` followed by ``min(ub, d)``, ``min(ub, sqrt(d2))`` with d2 the
least squared distance below ``ub**2``, else ``ub``; the squared distance is summed in
scipy's order (x, then y, then z), so both give the same bits (``tests/unit`` checks it
against scipy on random clouds).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_EMPTY = -1
"""An unused slot of a hash table (every key is non-negative)."""
_OFFSET = 1 << 20
"""Cell indices are offset by this before packing (21 bits an axis: +-2^20 cells)."""
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
"""Fibonacci hashing's multiplier (2^64 / golden ratio)."""
_SLACK_M = 1e-9
"""Cells are searched and pruned this much beyond the bound (absorbs the rounding of
``floor(x / cell)``; a cell too many costs a probe, never a wrong answer)."""


@njit(cache=True)
def pack_cell(ix: int, iy: int, iz: int) -> int:
    """One non-negative int64 for the integer cell ``(ix, iy, iz)`` (21 bits an axis)."""
    return ((ix + _OFFSET) << 42) | ((iy + _OFFSET) << 21) | (iz + _OFFSET)


@njit(cache=True)
def _slot(key: int, bits: int) -> int:
    """Home slot of ``key`` in a table of ``2**bits`` slots (Fibonacci hashing)."""
    return np.int64((np.uint64(key) * _GOLDEN) >> np.uint64(64 - bits))


# ---------------------------------------------------------------------- voxel set
@njit(cache=True)
def set_insert(table: np.ndarray, key: int, bits: int) -> bool:
    """Insert ``key`` into the open-addressing ``table``; whether it was absent."""
    mask = (1 << bits) - 1
    s = _slot(key, bits)
    while True:
        k = table[s]
        if k == key:
            return False
        if k == _EMPTY:
            table[s] = key
            return True
        s = (s + 1) & mask


@njit(cache=True)
def set_remove(table: np.ndarray, keys: np.ndarray, bits: int) -> int:
    """Remove ``keys`` from the open-addressing ``table``; how many were there.

    Backward-shift deletion (linear probing): the keys after a removed one in its run
    move back into the hole when their home slot allows, so that no probe sequence ever
    meets a hole before its key; no tombstones.
    """
    mask = (1 << bits) - 1
    removed = 0
    for r in range(keys.shape[0]):
        key = keys[r]
        s = _slot(key, bits)
        while table[s] != key and table[s] != _EMPTY:
            s = (s + 1) & mask
        if table[s] == _EMPTY:
            continue
        removed += 1
        hole = s
        j = s
        while True:
            j = (j + 1) & mask
            k = table[j]
            if k == _EMPTY:
                break
            home = _slot(k, bits)
            # k may fill the hole unless its home lies cyclically in (hole, j]
            if (j > hole and (home <= hole or home > j)) or (j < hole and hole >= home > j):
                table[hole] = k
                hole = j
        table[hole] = _EMPTY
    return removed


@njit(cache=True)
def _set_rebuild(keys: np.ndarray, bits: int) -> np.ndarray:
    table = np.full(1 << bits, _EMPTY, dtype=np.int64)
    for i in range(keys.shape[0]):
        set_insert(table, keys[i], bits)
    return table


class VoxelSet:
    """A growable set of non-negative int64 keys (open addressing, load <= 1/2)."""

    def __init__(self, bits: int = 12) -> None:
        self.bits = int(bits)
        self.table = np.full(1 << self.bits, _EMPTY, dtype=np.int64)
        self.size = 0

    def reserve(self, extra: int) -> None:
        """Grow the table so that ``extra`` more keys keep the load at most 1/2."""
        need = 2 * (self.size + int(extra))
        if need <= self.table.shape[0]:
            return
        bits = self.bits
        while (1 << bits) < need:
            bits += 1
        keys = self.table[self.table != _EMPTY]
        self.bits = bits
        self.table = _set_rebuild(keys, bits)

    def remove(self, keys: np.ndarray) -> None:
        """Remove ``keys`` (int64; those absent are ignored)."""
        keys = np.ascontiguousarray(keys, dtype=np.int64)
        self.size -= int(set_remove(self.table, keys, self.bits))

    def reset(self, keys: np.ndarray) -> None:
        """Make the set hold exactly ``keys`` (distinct, int64)."""
        bits = 12
        while (1 << bits) < 2 * len(keys):
            bits += 1
        self.bits = bits
        self.table = _set_rebuild(np.ascontiguousarray(keys, dtype=np.int64), bits)
        self.size = len(keys)

    def __contains__(self, key: int) -> bool:
        mask = (1 << self.bits) - 1
        s = int(_slot(int(key), self.bits))
        while self.table[s] != _EMPTY:
            if self.table[s] == key:
                return True
            s = (s + 1) & mask
        return False


# ---------------------------------------------------------------------- point grid
@njit(cache=True)
def _find(table: np.ndarray, key: int, bits: int) -> int:
    """Slot of ``key`` in column 0 of ``table``, or the empty slot where it would go."""
    mask = (1 << bits) - 1
    s = _slot(key, bits)
    while table[s, 0] != key and table[s, 0] != _EMPTY:
        s = (s + 1) & mask
    return s


@njit(cache=True)
def _grow_box(
    boxes: np.ndarray, s: int, at: int, x: float, y: float, z: float, fresh: bool
) -> None:
    """Start (``fresh``) or grow the box ``boxes[s, at:at + 6]`` (lo xyz, hi xyz) by a point."""
    if fresh:
        boxes[s, at], boxes[s, at + 1], boxes[s, at + 2] = x, y, z
        boxes[s, at + 3], boxes[s, at + 4], boxes[s, at + 5] = x, y, z
    else:
        boxes[s, at] = min(boxes[s, at], x)
        boxes[s, at + 1] = min(boxes[s, at + 1], y)
        boxes[s, at + 2] = min(boxes[s, at + 2], z)
        boxes[s, at + 3] = max(boxes[s, at + 3], x)
        boxes[s, at + 4] = max(boxes[s, at + 4], y)
        boxes[s, at + 5] = max(boxes[s, at + 5], z)


@njit(cache=True)
def _box_sq(boxes: np.ndarray, s: int, at: int, qx: float, qy: float, qz: float) -> float:
    """Squared distance from q to the box ``boxes[s, at:at + 6]``, computed like a point's.

    Each term is rounded the way a point's in the box would be, and rounding is
    monotone, so no point of the box gets a smaller squared distance than this.
    """
    dx = max(boxes[s, at] - qx, qx - boxes[s, at + 3], 0.0)
    dy = max(boxes[s, at + 1] - qy, qy - boxes[s, at + 4], 0.0)
    dz = max(boxes[s, at + 2] - qz, qz - boxes[s, at + 5], 0.0)
    return dx * dx + dy * dy + dz * dz


@njit(cache=True)
def grid_insert(
    cells: np.ndarray,
    cols: np.ndarray,
    boxes: np.ndarray,
    used: np.ndarray,
    pts: np.ndarray,
    nxt: np.ndarray,
    meta: np.ndarray,
    new: np.ndarray,
    start: int,
    inv_cell: float,
) -> int:
    """Append the rows of ``new`` (m, 3) from ``start`` on to the grid (capacity fits).

    ``cells`` (T, 2): cell key and first point; ``cols`` (T, 3): column (x, y) key and
    the lowest and highest occupied z index; ``boxes`` (T, 12): the tight box of the
    points of the cell in that slot (0-5) and of the column in that slot (6-11); ``used``
    (T, 2): the occupied slots of each; ``meta`` = (points, cells, table bits, columns).
    Stops before a row once the tables are half full (the caller doubles them, then
    goes on); returns the first row not inserted (m when all were).
    """
    bits = meta[2]
    half = 1 << (bits - 1)
    n = meta[0]
    key = ckey = _EMPTY
    s = c = 0
    for r in range(start, new.shape[0]):
        if meta[1] >= half or meta[3] >= half:
            meta[0] = n
            return r
        x, y, z = new[r, 0], new[r, 1], new[r, 2]
        ix = math.floor(x * inv_cell)
        iy = math.floor(y * inv_cell)
        iz = math.floor(z * inv_cell)
        k = pack_cell(ix, iy, iz)
        fresh = False
        if k != key:  # consecutive points (pixels of a cloud) often share a cell
            key = k
            s = _find(cells, key, bits)
            fresh = cells[s, 0] == _EMPTY
            if fresh:
                cells[s, 0] = key
                cells[s, 1] = -1
                used[meta[1], 0] = s
                meta[1] += 1
        _grow_box(boxes, s, 0, x, y, z, fresh)
        pts[n, 0], pts[n, 1], pts[n, 2] = x, y, z
        nxt[n] = cells[s, 1]
        cells[s, 1] = n
        n += 1
        k = pack_cell(ix, iy, 0)
        fresh = False
        if k != ckey:
            ckey = k
            c = _find(cols, ckey, bits)
            fresh = cols[c, 0] == _EMPTY
            if fresh:
                cols[c, 0] = ckey
                cols[c, 1] = iz
                cols[c, 2] = iz
                used[meta[3], 1] = c
                meta[3] += 1
        if not fresh:
            cols[c, 1] = min(cols[c, 1], iz)
            cols[c, 2] = max(cols[c, 2], iz)
        _grow_box(boxes, c, 6, x, y, z, fresh)
    meta[0] = n
    return new.shape[0]


@njit(cache=True)
def grid_remove(
    cells: np.ndarray,
    pts: np.ndarray,
    nxt: np.ndarray,
    meta: np.ndarray,
    gone: np.ndarray,
    inv_cell: float,
) -> int:
    """Unlink the grid's points equal to the rows of ``gone`` (m, 3); how many were.

    Each row is looked for in its own cell's list and the first point with the same
    coordinates (to the bit) is unlinked; its storage stays until the next rehash, and
    the boxes stay as they were (still bounds of the points left). The grid must not
    hold two points with the same coordinates that are not both to go.
    """
    bits = meta[2]
    removed = 0
    for r in range(gone.shape[0]):
        x, y, z = gone[r, 0], gone[r, 1], gone[r, 2]
        key = pack_cell(
            math.floor(x * inv_cell), math.floor(y * inv_cell), math.floor(z * inv_cell)
        )
        s = _find(cells, key, bits)
        if cells[s, 0] == _EMPTY:
            continue
        prev = -1
        i = cells[s, 1]
        while i >= 0:
            if pts[i, 0] == x and pts[i, 1] == y and pts[i, 2] == z:
                if prev < 0:
                    cells[s, 1] = nxt[i]
                else:
                    nxt[prev] = nxt[i]
                removed += 1
                break
            prev = i
            i = nxt[i]
    return removed


@njit(cache=True)
def _live_points(
    cells: np.ndarray, used: np.ndarray, pts: np.ndarray, nxt: np.ndarray, meta: np.ndarray
) -> np.ndarray:
    """The points still linked, (n, 3), cell by cell."""
    out = np.empty((meta[0], 3))
    n = 0
    for k in range(meta[1]):
        i = cells[used[k, 0], 1]
        while i >= 0:
            out[n, 0], out[n, 1], out[n, 2] = pts[i, 0], pts[i, 1], pts[i, 2]
            n += 1
            i = nxt[i]
    return out[:n].copy()


@njit(cache=True)
def grid_clear(cells: np.ndarray, cols: np.ndarray, used: np.ndarray, meta: np.ndarray) -> None:
    """Empty the grid (only the occupied slots are reset)."""
    for k in range(meta[1]):
        cells[used[k, 0], 0] = _EMPTY
    for k in range(meta[3]):
        cols[used[k, 1], 0] = _EMPTY
    meta[0] = 0
    meta[1] = 0
    meta[3] = 0


@njit(cache=True)
def _scan(
    i: int, qx: float, qy: float, qz: float, best2: float, pts: np.ndarray, nxt: np.ndarray
) -> float:
    """The least squared distance below ``best2`` over one cell's list from point ``i``."""
    while i >= 0:
        # scipy's order of the squared distance (x, y, z), for the same bits
        dx = pts[i, 0] - qx
        dy = pts[i, 1] - qy
        dz = pts[i, 2] - qz
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < best2:
            best2 = d2
        i = nxt[i]
    return best2


@njit(cache=True)
def _scan_column(
    ix: int,
    iy: int,
    zlo: int,
    zhi: int,
    izq: int,
    qx: float,
    qy: float,
    qz: float,
    best2: float,
    cells: np.ndarray,
    boxes: np.ndarray,
    pts: np.ndarray,
    nxt: np.ndarray,
    bits: int,
) -> float:
    """:func:`nearest_sq` over the cells ``zlo..zhi`` of column (ix, iy), outward from izq."""
    zs = min(max(izq, zlo), zhi)
    for k in range(2 * (zhi - zlo) + 1):
        # outward from q's height: zs, zs - 1, zs + 1, zs - 2, ...
        iz = zs - (k + 1) // 2 if k % 2 else zs + k // 2
        if iz < zlo or iz > zhi:
            continue
        s = _find(cells, pack_cell(ix, iy, iz), bits)
        if cells[s, 0] == _EMPTY or _box_sq(boxes, s, 0, qx, qy, qz) >= best2:
            continue
        best2 = _scan(cells[s, 1], qx, qy, qz, best2, pts, nxt)
    return best2


@njit(cache=True)
def nearest_sq(
    qx: float,
    qy: float,
    qz: float,
    best2: float,
    cells: np.ndarray,
    cols: np.ndarray,
    boxes: np.ndarray,
    used: np.ndarray,
    pts: np.ndarray,
    nxt: np.ndarray,
    meta: np.ndarray,
    cell: float,
) -> float:
    """Least squared distance from q to a grid point that is below ``best2`` (m^2).

    Returns ``best2`` when no point is closer. Visits the columns that meet the ball of
    radius ``sqrt(best2)`` around q in rings around q's own (every occupied column when
    the ball spans many more columns than are occupied), and in each the cells outward from
    q's height, skipping every column and cell whose points' box is no closer than the
    best so far: so a near point found first prunes the rest.
    """
    if meta[0] == 0:
        return best2
    bits = meta[2]
    inv = 1.0 / cell
    r = math.sqrt(best2) + _SLACK_M
    ix0 = np.floor((qx - r) * inv)
    ix1 = np.floor((qx + r) * inv)
    iy0 = np.floor((qy - r) * inv)
    iy1 = np.floor((qy + r) * inv)
    z0f = np.floor((qz - r) * inv)
    z1f = np.floor((qz + r) * inv)
    if not (ix1 - ix0 + 1.0) * (iy1 - iy0 + 1.0) <= 16 * meta[3] + 256:
        # a ball so wide (or unbounded) that most of its columns would be empty probes:
        # every occupied column instead (rings visit the nearest first, so prune more)
        for k in range(meta[3]):
            c = used[k, 1]
            if _box_sq(boxes, c, 6, qx, qy, qz) >= best2:
                continue
            key = cols[c, 0]
            ix = (key >> 42) - _OFFSET
            iy = ((key >> 21) & ((1 << 21) - 1)) - _OFFSET
            zlo, zhi = cols[c, 1], cols[c, 2]
            if z0f > zlo:  # a finite ball: only the cells it meets
                zlo = int(z0f)
            if z1f < zhi:
                zhi = int(z1f)
            izq = min(max(math.floor(qz * inv), zlo), zhi) if zlo <= zhi else zlo
            best2 = _scan_column(
                ix, iy, zlo, zhi, izq, qx, qy, qz, best2, cells, boxes, pts, nxt, bits
            )
        return best2
    iz0, iz1 = int(z0f), int(z1f)
    jx0, jx1, jy0, jy1 = int(ix0), int(ix1), int(iy0), int(iy1)
    ixq = min(max(math.floor(qx * inv), jx0), jx1)
    iyq = min(max(math.floor(qy * inv), jy0), jy1)
    izq = math.floor(qz * inv)
    rings = max(ixq - jx0, jx1 - ixq, iyq - jy0, jy1 - iyq)
    for ring in range(rings + 1):
        # every column of this ring is at least (ring - 1) cells from q horizontally
        if ring >= 2 and (ring - 1) * cell > math.sqrt(best2) + _SLACK_M:
            break
        for dxi in range(-ring, ring + 1):
            ix = ixq + dxi
            if ix < jx0 or ix > jx1:
                continue
            # the ring's perimeter: whole columns of cells at its two x edges, two elsewhere
            step = 1 if (dxi == -ring or dxi == ring) else 2 * ring
            for dyi in range(-ring, ring + 1, step):
                iy = iyq + dyi
                if iy < jy0 or iy > jy1:
                    continue
                c = _find(cols, pack_cell(ix, iy, 0), bits)
                if cols[c, 0] == _EMPTY or _box_sq(boxes, c, 6, qx, qy, qz) >= best2:
                    continue
                zlo, zhi = max(iz0, cols[c, 1]), min(iz1, cols[c, 2])
                best2 = _scan_column(
                    ix, iy, zlo, zhi, izq, qx, qy, qz, best2, cells, boxes, pts, nxt, bits
                )
    return best2


@njit(cache=True)
def capped_distance(best2: float, ub: float) -> float:
    """The capped distance from a least squared distance found below ``ub**2``, m."""
    if best2 < ub * ub:
        return min(ub, math.sqrt(best2))
    return ub


@njit(cache=True)
def grid_distances(
    q: np.ndarray,
    ub: float,
    cells: np.ndarray,
    cols: np.ndarray,
    boxes: np.ndarray,
    used: np.ndarray,
    pts: np.ndarray,
    nxt: np.ndarray,
    meta: np.ndarray,
    cell: float,
) -> np.ndarray:
    """Capped nearest-point distance of each row of ``q`` ((m, 3) m) to one grid, (m,) m."""
    out = np.empty(q.shape[0])
    ub2 = ub * ub
    for r in range(q.shape[0]):
        qx, qy, qz = q[r, 0], q[r, 1], q[r, 2]
        if not (math.isfinite(qx) and math.isfinite(qy) and math.isfinite(qz)):
            out[r] = ub
            continue
        b2 = nearest_sq(qx, qy, qz, ub2, cells, cols, boxes, used, pts, nxt, meta, cell)
        out[r] = capped_distance(b2, ub)
    return out


class PointGrid:
    """Points hashed into cubic cells of side ``cell_m`` (m), for nearest-point queries.

    The arrays (:attr:`arrays`) are what the compiled kernels take; they are replaced,
    not resized in place, when the grid grows. Coordinates must stay within
    ``2**20 * cell_m`` of the origin (524 km for 0.5 m cells).
    """

    def __init__(self, cell_m: float = 0.5, capacity: int = 4096, bits: int = 8) -> None:
        if not cell_m > 0.0:
            raise ValueError("cell_m > 0 is required")
        self.cell_m = float(cell_m)
        self._inv = 1.0 / self.cell_m
        self._pts = np.zeros((max(int(capacity), 16), 3))
        self._nxt = np.zeros(self._pts.shape[0], dtype=np.int64)
        self._alloc_tables(max(int(bits), 2))

    def _alloc_tables(self, bits: int) -> None:
        self._removed = 0  # points unlinked since the last rehash (storage not yet freed)
        self._cells = np.full((1 << bits, 2), _EMPTY, dtype=np.int64)
        self._cols = np.full((1 << bits, 3), _EMPTY, dtype=np.int64)
        self._boxes = np.zeros((1 << bits, 12))
        self._used = np.zeros((1 << bits, 2), dtype=np.int64)
        self._meta = np.array([0, 0, bits, 0], dtype=np.int64)

    @property
    def size(self) -> int:
        """Points held."""
        return int(self._meta[0]) - self._removed

    @property
    def arrays(self) -> tuple[np.ndarray, ...]:
        """``(cells, cols, boxes, used, pts, nxt, meta)``: the grid for the kernels."""
        return self._cells, self._cols, self._boxes, self._used, self._pts, self._nxt, self._meta

    def points(self) -> np.ndarray:
        """The points, (n, 3) m, cell by cell."""
        cells, _, _, used, pts, nxt, meta = self.arrays
        return _live_points(cells, used, pts, nxt, meta)

    def clear(self) -> None:
        """Remove every point (the tables keep their size)."""
        grid_clear(self._cells, self._cols, self._used, self._meta)

    def insert(self, points: np.ndarray, start: int = 0) -> None:
        """Add the rows of ``points`` ((m, 3) m, finite) from ``start`` on.

        The tables grow fourfold whenever they are half full: their size follows the
        cells occupied (so that they stay in the processor's caches), in few rehashes.
        """
        new = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        self.reserve(new.shape[0] - start)
        while start < new.shape[0]:
            start = grid_insert(*self.arrays, new, start, self._inv)
            if start < new.shape[0]:
                self._rehash(int(self._meta[2]) + 2)

    def remove(self, points: np.ndarray) -> None:
        """Remove the points equal to the rows of ``points`` ((m, 3) m; :func:`grid_remove`).

        The storage is compacted (a rehash) once three quarters of it are removed points.
        """
        gone = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        self._removed += int(
            grid_remove(self._cells, self._pts, self._nxt, self._meta, gone, self._inv)
        )
        if self._removed > 3 * self.size + 4096:
            self._rehash(int(self._meta[2]))

    @property
    def capacity(self) -> int:
        """Points the storage holds before it grows."""
        return self._pts.shape[0]

    def reserve(self, m: int) -> None:
        """Make room for ``m`` more points."""
        if int(self._meta[0]) + m > self._pts.shape[0]:
            self._rehash(int(self._meta[2]), extra=m)

    def _rehash(self, bits: int, extra: int = 0) -> None:
        """Rebuild with ``2**bits`` slots, the storage compacted, room for ``extra`` more."""
        old = self.points()
        cap = self._pts.shape[0]
        while cap < 2 * (len(old) + extra):  # room to grow as much again before the next
            cap *= 2
        if cap > self._pts.shape[0]:
            self._pts = np.zeros((cap, 3))
            self._nxt = np.zeros(cap, dtype=np.int64)
        self._alloc_tables(bits)
        if len(old):
            self.insert(old)

    def distance(self, query: np.ndarray, upper_bound_m: float = np.inf) -> np.ndarray:
        """Capped distance of each query point ((m, 3) m) to the nearest point, (m,) m."""
        q = np.ascontiguousarray(query, dtype=np.float64).reshape(-1, 3)
        return grid_distances(q, float(upper_bound_m), *self.arrays, self.cell_m)
