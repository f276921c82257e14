"""The planner's map: every obstacle point seen near the vehicle, and the space seen free.

Not in R-TIP, whose memory is the last four clouds (``RTIP.md``); this is the persistent
local map that ``SAFETY.md`` asks for, in the manner of FASTER (Tordesillas et al. 2019)
and EGO-Planner (Zhou et al. 2021), with the depth images themselves as the record of
free space instead of a voxel grid:

- **Occupied**: each cloud's points (world frame W, m, built with the estimated pose) are
  kept, one per ``voxel_m`` cube (the first point seen in it), in chunks of
  ``chunk_period_s``; the newest cloud is kept whole besides. A chunk is forgotten only
  once its whole box is farther than ``keep_radius_m`` from the camera (horizontally):
  it no longer matters to any path the planner can check from here (check length plus
  the longest stop). Distances are to the nearest kept point (exact, 1-Lipschitz: what
  the sphere tracing of :mod:`tubefly.planning.check` needs), from two compiled point
  grids (:mod:`tubefly.planning.pointgrid`): the kept points' (points enter it as they
  are seen, and it is rebuilt when chunks are forgotten) and the newest cloud's. A kept
  point that a later depth image saw through (every pixel round its projection returned
  well beyond it, :func:`seen_through`) is forgotten: it was depth noise in front of a
  surface, and kept for ever it would fatten the obstacle (as the clearing of the
  occupancy maps of FASTER and EGO-Planner does, on points instead of voxels).
- **Free**: each depth image is kept (as a :class:`DepthView`, with the estimated camera
  pose it was taken from) while the camera is within ``keep_radius_m`` of it, a new one
  once the camera moved ``view_min_motion_m`` or turned ``view_min_turn_rad``, at most
  ``max_views``. A point q is *observed free* (:meth:`PlannerMap.observed`) when some
  view saw through the disc of radius ``margin`` around it: q projects inside the image
  with ``margin`` of lateral room on either side, within range, and every pixel of that
  window (three rows around q's) returned nothing closer than ``depth(q) + margin``.
  That is ray casting: what lies in front of every return is free, what lies behind one
  is unknown, and so is what no view's frustum held. A pixel without a return (beyond
  range, or a dropout) counts as free to the range; a dropout inside an obstacle's image
  is caught by its neighbours in the window. Near the camera no single view holds a
  disc of the buffer; there the views are taken together, point by point of the disc,
  with the discs known free without a view (a path's start, whose disc the committed
  plan certified, and the take-off clearing, :attr:`PlannerMap.clearing`):
  :func:`observed_disc`.

Without views (the caller gave no depth images) the horizontal frustum of each cloud's
pose stands in for them, as :class:`~tubefly.planning.memory.CloudMemory` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from tubefly.planning.memory import StoredCloud, build_cloud
from tubefly.planning.pointgrid import (
    PointGrid,
    VoxelSet,
    capped_distance,
    grid_clear,
    grid_distances,
    grid_insert,
    nearest_sq,
    pack_cell,
    set_insert,
)


@dataclass(frozen=True)
class DepthView:
    """One depth image and the (estimated) camera pose it was taken from.

    Attributes:
        stamp_s: capture time, s.
        depth: (H, W) z-depth along the optical axis, m; NaN where there is no return.
        R_world_optical: (3, 3) optical (x right, y down, z forward) -> world rotation.
        origin_m: (3,) optical centre, m, W.
        focal_px: focal length, px (square pixels, principal point at the centre).
        max_range_m: the camera's maximum z-depth, m.
    """

    stamp_s: float
    depth: np.ndarray
    R_world_optical: np.ndarray
    origin_m: np.ndarray
    focal_px: float
    max_range_m: float


@njit(cache=True)
def _to_optical(
    x: float, y: float, z: float, R: np.ndarray, origin: np.ndarray
) -> tuple[float, float, float]:
    """World point (m) -> optical frame (x right, y down, z forward), m, of one view."""
    dx = x - origin[0]
    dy = y - origin[1]
    dz = z - origin[2]
    cx = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
    cy = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
    return cx, cy, R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz


@njit(cache=True)
def observed_point(
    qx: float,
    qy: float,
    qz: float,
    margin: float,
    depths: np.ndarray,
    rotations: np.ndarray,
    origins: np.ndarray,
    focal_px: float,
    max_range_m: float,
    n_views: int,
    newest: int,
) -> bool:
    """Whether some view saw the point q (m, W) free, with a disc of ``margin`` (m).

    ``depths`` (V, H, W), ``rotations`` (V, 3, 3) optical -> world, ``origins`` (V, 3):
    a ring of views of which the first ``n_views`` are valid, ``newest`` the index of the
    newest; views are tried newest first. See the module docstring for the test.
    """
    height, width = depths.shape[1], depths.shape[2]
    for step in range(n_views):
        v = (newest - step) % n_views
        cx, cy, z = _to_optical(qx, qy, qz, rotations[v], origins[v])
        if z <= 1e-3 or z + margin > max_range_m:
            continue
        u = focal_px * cx / z + 0.5 * width
        row = focal_px * cy / z + 0.5 * height
        half = focal_px * margin / z
        j0 = math.floor(u - half)
        j1 = math.floor(u + half)
        i = math.floor(row)
        if j0 < 0 or j1 > width - 1 or i < 0 or i > height - 1:
            continue
        limit = z + margin
        free = True
        for ii in range(max(i - 1, 0), min(i + 2, height)):
            for jj in range(j0, j1 + 1):
                d = depths[v, ii, jj]
                if d == d and d < limit:
                    free = False
                    break
            if not free:
                break
        if free:
            return True
    return False


@njit(cache=True)
def seen_through(
    points: np.ndarray,
    depth: np.ndarray,
    R: np.ndarray,
    origin: np.ndarray,
    focal_px: float,
    max_range_m: float,
    margin_m: float,
    noise_k_per_m: float,
) -> np.ndarray:
    """Which kept points ((n, 3) m, W) one depth image saw through, (n,) bool.

    A point is seen through when it projects at least one pixel inside the image, within
    range, and every pixel of the 3 x 3 window around its projection returned farther
    than its z-depth plus ``margin_m + 3 noise_k_per_m z^2`` (m: the voxel, the pixel's
    footprint and three standard deviations of the depth noise), or nothing: the ray
    passed where the point was, so what was kept there was noise (or has moved). A
    point on a surface the view holds is never seen through: some ray of its window
    meets that surface at or before it.
    """
    height, width = depth.shape
    out = np.zeros(points.shape[0], dtype=np.bool_)
    for r in range(points.shape[0]):
        cx, cy, z = _to_optical(points[r, 0], points[r, 1], points[r, 2], R, origin)
        limit = z + margin_m + 3.0 * noise_k_per_m * z * z
        if z <= 0.1 or limit >= max_range_m:
            continue
        j = math.floor(focal_px * cx / z + 0.5 * width)
        i = math.floor(focal_px * cy / z + 0.5 * height)
        if j < 1 or j > width - 2 or i < 1 or i > height - 2:
            continue
        through = True
        for ii in range(i - 1, i + 2):
            for jj in range(j - 1, j + 2):
                d = depth[ii, jj]
                if d == d and d <= limit:
                    through = False
        out[r] = through
    return out


_RING_OUTER = 12
"""Points on a disc's rim in :func:`observed_disc`'s union test (the inner ring has 8)."""


@njit(cache=True)
def observed_disc(
    qx: float, qy: float, qz: float, margin: float, known: np.ndarray, views: tuple
) -> bool:
    """Whether the views together saw the disc of ``margin`` (m) around q (m, W) free.

    One view that holds the whole disc (:func:`observed_point`) suffices. Near a camera
    no view does (at 60 degrees a disc of the buffer needs more than twice its radius of
    depth), so the disc is also observed when each of 21 points of it (the centre, 8 on
    a ring at half the radius, 12 on the rim), with a disc of half the rim points'
    spacing around each, was seen free by some view or lies in a disc known free:
    ``known`` (k, 3) rows ``(x, y, radius)`` m, W (a path's start, whose disc of the
    buffer the committed plan certified; the take-off clearing). That is the union of
    what the views saw, at that resolution (a pole thinner than the spacing, 0.37
    margin, could slip between). ``views``: :func:`observed_point`'s records, ``(depths,
    rotations, origins, focal px, range m, count, newest)``.
    """
    if _in_known(qx, qy, margin, known) or observed_point(qx, qy, qz, margin, *views):
        return True
    if margin <= 0.0:
        return False
    sub = margin * math.sin(math.pi / _RING_OUTER)
    for ring, count in ((margin, _RING_OUTER), (0.5 * margin, 8), (0.0, 1)):
        for k in range(count):
            a = 2.0 * math.pi * k / count
            x = qx + ring * math.cos(a)
            y = qy + ring * math.sin(a)
            if not (_in_known(x, y, sub, known) or observed_point(x, y, qz, sub, *views)):
                return False
    return True


@njit(cache=True)
def _in_known(x: float, y: float, margin: float, known: np.ndarray) -> bool:
    """Whether the disc of ``margin`` (m) around (x, y) lies in one of the discs ``known``."""
    for d in range(known.shape[0]):
        if math.hypot(x - known[d, 0], y - known[d, 1]) + margin <= known[d, 2]:
            return True
    return False


@njit(cache=True)
def observed_nb(q: np.ndarray, margin: float, known: np.ndarray, views: tuple) -> np.ndarray:
    """:func:`observed_disc` of each point of ``q`` ((m, 3) m, W), (m,) bool."""
    out = np.zeros(q.shape[0], dtype=np.bool_)
    for k in range(q.shape[0]):
        out[k] = observed_disc(q[k, 0], q[k, 1], q[k, 2], margin, known, views)
    return out


@njit(cache=True)
def in_frustum(
    qx: float,
    qy: float,
    origins: np.ndarray,
    cos_yaw: np.ndarray,
    sin_yaw: np.ndarray,
    range_m: float,
    cos_half: float,
) -> bool:
    """Whether q lies within ``range_m`` (m) and the half angle of some pose, horizontally.

    The frustum stand-in for views (:meth:`PlannerMap.observed` without depth images);
    ``cos_half`` the cosine of the half field of view.
    """
    for v in range(origins.shape[0]):
        dx = qx - origins[v, 0]
        dy = qy - origins[v, 1]
        dist = np.hypot(dx, dy)
        along = dx * cos_yaw[v] + dy * sin_yaw[v]
        if dist <= range_m and along >= cos_half * dist:
            return True
    return False


@njit(cache=True)
def seen_point(
    qx: float,
    qy: float,
    qz: float,
    mode: int,
    views: tuple,
    frustum: tuple,
    margin: float,
    near_m: float,
    known: np.ndarray,
) -> bool:
    """:meth:`PlannerMap.observed` of one point, from :meth:`PlannerMap.kernel_inputs`.

    ``mode`` 1: the views' test (:func:`observed_disc`, with the discs ``known`` free);
    2: the poses' frustum, and points within ``near_m`` (m) of the newest pose count as
    observed; 0: everything observed.
    """
    if mode == 0:
        return True
    if mode == 1:
        return observed_disc(qx, qy, qz, margin, known, views)
    origins, cos_yaw, sin_yaw, frange, cos_half = frustum
    seen = in_frustum(qx, qy, origins, cos_yaw, sin_yaw, frange, cos_half)
    if not seen and origins.shape[0] > 0:
        o = origins.shape[0] - 1
        seen = np.hypot(qx - origins[o, 0], qy - origins[o, 1]) <= near_m
    return seen


@njit(cache=True)
def _take_cloud(
    points: np.ndarray,
    voxel_m: float,
    table: np.ndarray,
    bits: int,
    newest: tuple,
    kept: tuple,
    inv_cell: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Take a cloud into the map's compiled structures; its finite and its new points.

    Each finite point's voxel (``floor(x / voxel_m)`` per axis) is inserted into the set
    ``table``; the first point of each new voxel is new. The finite points fill the
    ``newest`` grid (emptied first), the new ones join the ``kept`` grid (both with room
    already, until their tables are half full). Returns ``(finite (k, 3), new (m, 3),
    their voxel keys (m,), rows of finite in the newest grid, rows of new in the kept
    one)``, the new ones in the cloud's order (the distances the map answers do not
    depend on the order of its points).
    """
    n = points.shape[0]
    finite = np.empty((n, 3))
    new_idx = np.empty(n, dtype=np.int64)
    new_key = np.empty(n, dtype=np.int64)
    k = 0
    m = 0
    for r in range(n):
        x, y, z = points[r, 0], points[r, 1], points[r, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            continue
        finite[k, 0], finite[k, 1], finite[k, 2] = x, y, z
        key = pack_cell(math.floor(x / voxel_m), math.floor(y / voxel_m), math.floor(z / voxel_m))
        if set_insert(table, key, bits):
            new_idx[m] = k
            new_key[m] = key
            m += 1
        k += 1
    finite = finite[:k]
    new_pts = finite[new_idx[:m]]
    cells, cols, boxes, used, pts, nxt, meta = newest
    grid_clear(cells, cols, used, meta)
    zero = np.int64(0)  # (a literal 0 would compile grid_insert a second time)
    done_newest = grid_insert(cells, cols, boxes, used, pts, nxt, meta, finite, zero, inv_cell)
    done_kept = grid_insert(*kept, new_pts, zero, inv_cell)
    return finite, new_pts, new_key[:m].copy(), done_newest, done_kept


@njit(cache=True)
def _two_grid_distances(q: np.ndarray, ub: float, ga: tuple, gb: tuple, cell: float) -> np.ndarray:
    """Capped nearest-point distance of each row of ``q`` ((m, 3) m) over two grids, m."""
    out = np.empty(q.shape[0])
    ub2 = ub * ub
    for r in range(q.shape[0]):
        x, y, z = q[r, 0], q[r, 1], q[r, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            out[r] = ub
            continue
        best = nearest_sq(x, y, z, ub2, *ga, cell)
        best = nearest_sq(x, y, z, best, *gb, cell)
        out[r] = capped_distance(best, ub)
    return out


GRID_CELL_M = 0.5
"""Cell of the map's point grids, m (assumed; queries at 0.35-0.7 m cost about the same,
0.25 m and 1 m twice as much, on pole clouds with the check's bounds of about 1 m)."""

_EMPTY_GRID = PointGrid(GRID_CELL_M, capacity=16, bits=2)
"""A grid without points (the kept map of :class:`_NewestOnly`)."""


class _NewestOnly:
    """The map as seen by a re-check of a committed plan: only the newest cloud's points.

    Every point entered the map as part of a newest cloud, and every cloud is checked
    against the plan in force when it arrives, so a plan certified against the whole map
    stays certified unless a newest cloud says otherwise.
    """

    def __init__(self, owner: PlannerMap) -> None:
        self._owner = owner

    def clouds(self) -> list[StoredCloud]:
        """The newest cloud (or nothing)."""
        cloud = self._owner.newest
        return [] if cloud is None or cloud.tree is None else [cloud]

    def distance(self, query_world: np.ndarray, upper_bound_m: float = np.inf) -> np.ndarray:
        """Distance to the newest cloud's nearest point, m, capped (see PlannerMap)."""
        q = np.ascontiguousarray(query_world, dtype=np.float64).reshape(-1, 3)
        grid = self._owner.newest_grid
        return grid_distances(q, float(upper_bound_m), *grid.arrays, grid.cell_m)

    def observed(self, query_world: np.ndarray, **_: object) -> np.ndarray:
        """Everything (a re-check keeps no observed-space cut)."""
        return np.ones(len(np.asarray(query_world).reshape(-1, 3)), dtype=bool)

    def kernel_inputs(self, config: object) -> tuple:
        """What :func:`~tubefly.planning.check.check_primitives` compiles against."""
        grids, cell, views, frustum, _ = self._owner.kernel_inputs(config)
        return (_EMPTY_GRID.arrays, grids[1]), cell, views, frustum, 0


_COMBINE_EVERY = 4
"""Far chunks are forgotten every this many chunk periods."""


def points_within(points: np.ndarray, position: np.ndarray, radius_m: float) -> np.ndarray:
    """The points ((n, 3) m, W) within ``radius_m`` (m) of ``position`` horizontally."""
    d2 = (points[:, 0] - position[0]) ** 2 + (points[:, 1] - position[1]) ** 2
    return points[d2 <= float(radius_m) ** 2]


class PlannerMap:
    """Persistent local map: obstacle points kept while they matter, and views of free space.

    Args:
        voxel_m: one kept point per cube of this side, m (assumed 0.05: below the
            camera's pixel spacing beyond 3 m).
        chunk_period_s: points new for this long become a chunk, s (assumed 0.25; far
            chunks are forgotten every fourth period).
        keep_radius_m: chunks and views farther than this from the camera (horizontally)
            are forgotten, m (assumed 12: twice the sensor range).
        max_views: depth images kept (assumed 64).
        view_min_motion_m: a new view is kept once the camera moved this far since the
            last kept one, m (assumed 0.25) ...
        view_min_turn_rad: ... or turned this much, rad (assumed 0.1).
        clear_margin_m: forget kept points a later view saw through by this margin
            plus three standard deviations of the depth noise (:func:`seen_through`),
            m; None: never (checked each time a chunk is sealed, with that cloud's view).
        clear_noise_k_per_m: the depth noise's ``k`` (std ``k z^2``), 1/m.
    """

    def __init__(
        self,
        *,
        voxel_m: float = 0.05,
        chunk_period_s: float = 0.25,
        keep_radius_m: float = 12.0,
        max_views: int = 64,
        view_min_motion_m: float = 0.25,
        view_min_turn_rad: float = 0.1,
        clear_margin_m: float | None = None,
        clear_noise_k_per_m: float = 0.0,
    ) -> None:
        if voxel_m <= 0.0 or keep_radius_m <= 0.0 or max_views < 1:
            raise ValueError("voxel_m > 0, keep_radius_m > 0 and max_views >= 1 are required")
        self.voxel_m = float(voxel_m)
        self.chunk_period_s = float(chunk_period_s)
        self.keep_radius_m = float(keep_radius_m)
        self.max_views = int(max_views)
        self.view_min_motion_m = float(view_min_motion_m)
        self.view_min_turn_rad = float(view_min_turn_rad)
        self.clear_margin_m = None if clear_margin_m is None else float(clear_margin_m)
        self.clear_noise_k_per_m = float(clear_noise_k_per_m)
        self.n_cleared = 0
        """Kept points forgotten because a later view saw through them."""
        self.clearing: tuple[float, float, float] | None = None
        """``(x, y, radius)`` m, W: free space around the take-off point, known without a
        view (the vehicle is placed in a clearing; the planner sets it)."""
        # (points, their voxel keys, box lo, box hi) of each sealed chunk
        self._chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._fresh: list[np.ndarray] = []
        self._fresh_keys: list[np.ndarray] = []
        self._voxels = VoxelSet()
        self._grid = PointGrid(GRID_CELL_M)  # every kept point
        self.newest_grid = PointGrid(GRID_CELL_M)  # the newest cloud's points
        self._newest_pts: np.ndarray | None = None
        self._newest_pose: tuple[float, np.ndarray | None, float | None] = (0.0, None, None)
        self._newest_cloud: StoredCloud | None = None  # built on demand (tests, plots)
        self._kept_cloud: StoredCloud | None = None  # built on demand
        self._seals = 0  # chunk periods since far chunks were last forgotten
        self._origin: np.ndarray | None = None
        self._last_chunk_s = -math.inf
        self._poses: list[tuple[np.ndarray, float]] = []  # frustum fallback: cloud poses
        self._frustum: tuple | None = None  # the poses as kernel arrays, built on demand
        self._depths: np.ndarray | None = None
        self._rot = np.zeros((self.max_views, 3, 3))
        self._org = np.zeros((self.max_views, 3))
        self._n_views = 0
        self._newest_view = -1
        self._focal = 1.0
        self._range = 0.0
        self._last_view: tuple[np.ndarray, float] | None = None

    # ------------------------------------------------------------------ updates
    def add(
        self,
        stamp_s: float,
        points_world: np.ndarray,
        origin_m: np.ndarray | None = None,
        yaw_rad: float | None = None,
        view: DepthView | None = None,
    ) -> None:
        """Take a new cloud ((n, 3) m, W) at ``stamp_s`` (s), and its depth image if given.

        ``origin_m`` ((3,) m, W) and ``yaw_rad`` (rad) are the camera pose (estimated).
        Non-finite rows are dropped.
        """
        pts = np.ascontiguousarray(np.asarray(points_world, dtype=np.float64).reshape(-1, 3))
        n = len(pts)
        self._voxels.reserve(n)
        if n > self.newest_grid.capacity:  # (_take_cloud empties it)
            self.newest_grid.clear()
            self.newest_grid.reserve(n)
        self._grid.reserve(n)
        finite, new_pts, new_keys, done_newest, done_kept = _take_cloud(
            pts, self.voxel_m, self._voxels.table, self._voxels.bits, self.newest_grid.arrays,
            self._grid.arrays, 1.0 / GRID_CELL_M,
        )  # fmt: skip
        if done_newest < len(finite):  # the grids' tables filled up: grow them, go on
            self.newest_grid.insert(finite, done_newest)
        if done_kept < len(new_pts):
            self._grid.insert(new_pts, done_kept)
        self._voxels.size += len(new_keys)
        self._newest_pts = finite
        self._newest_pose = (float(stamp_s), origin_m, yaw_rad)
        self._newest_cloud = None
        if len(new_keys):
            self._fresh.append(new_pts)
            self._fresh_keys.append(new_keys)
            self._kept_cloud = None
        sealed = stamp_s - self._last_chunk_s >= self.chunk_period_s
        if sealed:
            self._seal_chunk(stamp_s)
        if origin_m is not None and yaw_rad is not None:
            self._poses.append((np.asarray(origin_m, dtype=float).copy(), float(yaw_rad)))
            del self._poses[: -self.max_views]
            self._frustum = None
        if view is not None:
            self._add_view(view, yaw_rad)
            if sealed and self.clear_margin_m is not None:
                self._clear_seen_through(view)
        if origin_m is not None:
            self._origin = np.asarray(origin_m, dtype=float)

    @property
    def newest(self) -> StoredCloud | None:
        """The newest cloud (its k-d tree built on first use: tests and plots)."""
        if self._newest_pts is None:
            return None
        if self._newest_cloud is None:
            stamp, origin, yaw = self._newest_pose
            self._newest_cloud = build_cloud(stamp, self._newest_pts, origin, yaw)
        return self._newest_cloud

    def _seal_chunk(self, stamp_s: float) -> None:
        """The points new for a chunk period become a chunk.

        Every ``_COMBINE_EVERY`` periods the chunks now far away are forgotten: their
        points leave the kept points' grid and their voxels the voxel set.
        """
        self._last_chunk_s = float(stamp_s)
        self._seals += 1
        if self._fresh:
            pts = np.concatenate(self._fresh)
            keys = np.concatenate(self._fresh_keys)
            self._chunks.append((pts, keys, pts.min(axis=0), pts.max(axis=0)))
            self._fresh, self._fresh_keys = [], []
        if self._seals >= _COMBINE_EVERY:
            self._seals = 0
            dropped = [] if self._origin is None else self._forget_far(self._origin)
            for pts, keys, _, _ in dropped:
                self._grid.remove(pts)
                self._voxels.remove(keys)
            if dropped:
                self._kept_cloud = None

    def _add_view(self, view: DepthView, yaw_rad: float | None) -> None:
        origin = np.asarray(view.origin_m, dtype=float)
        yaw = 0.0 if yaw_rad is None else float(yaw_rad)
        if self._depths is None:
            self._depths = np.full((self.max_views, *view.depth.shape), np.nan)
            self._focal, self._range = float(view.focal_px), float(view.max_range_m)
        if self._last_view is not None and self._n_views > 0:
            step = origin - self._last_view[0]
            moved = math.sqrt(float(step.dot(step)))  # np.linalg.norm's arithmetic
            turned = abs(math.remainder(yaw - self._last_view[1], 2.0 * math.pi))
            if moved < self.view_min_motion_m and turned < self.view_min_turn_rad:
                # too close to the last kept view: it replaces that one (the newest
                # image of the same place)
                slot = self._newest_view
            else:
                slot = (self._newest_view + 1) % self.max_views
                self._last_view = (origin, yaw)
        else:
            slot = 0
            self._last_view = (origin, yaw)
        self._depths[slot] = view.depth
        self._rot[slot] = view.R_world_optical
        self._org[slot] = origin
        self._newest_view = slot
        self._n_views = min(max(self._n_views, slot + 1), self.max_views)

    def _clear_seen_through(self, view: DepthView) -> None:
        """Forget the sealed chunks' points that ``view`` saw through (:func:`seen_through`).

        Each point is kept one per voxel from the first cloud that saw it, with that
        cloud's depth noise; points a later ray passed through were noise (in front of a
        surface, by up to three standard deviations: 16 cm at 6 m) and would fatten the
        obstacle for ever. Only obstacles are forgotten, so every plan certified stays
        certified.
        """
        origin = np.asarray(view.origin_m, dtype=float)
        r = float(view.max_range_m)
        changed = False
        for n, (pts, keys, lo, hi) in enumerate(self._chunks):
            gx = max(lo[0] - origin[0], origin[0] - hi[0], 0.0)
            gy = max(lo[1] - origin[1], origin[1] - hi[1], 0.0)
            if gx * gx + gy * gy > r * r:
                continue
            gone = seen_through(
                pts, view.depth, view.R_world_optical, origin, view.focal_px, r,
                self.clear_margin_m, self.clear_noise_k_per_m,
            )  # fmt: skip
            if not gone.any():
                continue
            self._grid.remove(pts[gone])
            self._voxels.remove(keys[gone])
            stay = ~gone
            self._chunks[n] = (pts[stay], keys[stay], lo, hi)  # the box still bounds them
            self.n_cleared += int(gone.sum())
            changed = True
        if changed:
            self._chunks = [c for c in self._chunks if len(c[0])]
            self._kept_cloud = None

    def _forget_far(self, origin: np.ndarray) -> list:
        """Drop the chunks whose box is farther than the keep radius; returns them."""
        r = self.keep_radius_m
        kept, dropped = [], []
        for chunk in self._chunks:
            lo, hi = chunk[2], chunk[3]
            gx = max(lo[0] - origin[0], origin[0] - hi[0], 0.0)
            gy = max(lo[1] - origin[1], origin[1] - hi[1], 0.0)
            (kept if gx * gx + gy * gy <= r * r else dropped).append(chunk)
        self._chunks = kept
        return dropped

    # ------------------------------------------------------------------ queries
    def clouds(self) -> list[StoredCloud]:
        """The kept points and the newest cloud as k-d trees (built on demand: tests, plots).

        The planner's own queries use the compiled grids; these hold the same points.
        """
        out = []
        if self._kept_cloud is None and (self._chunks or self._fresh):
            self._kept_cloud = build_cloud(self._last_chunk_s, self.points())
        if self._kept_cloud is not None:
            out.append(self._kept_cloud)
        if self.newest is not None:
            out.append(self.newest)
        return out

    def points(self) -> np.ndarray:
        """Every kept point, (n, 3) m, W (tests and plots; the newest cloud not repeated)."""
        parts = [c[0] for c in self._chunks] + self._fresh
        return np.concatenate(parts) if parts else np.zeros((0, 3))

    def points_near(self, position: np.ndarray, radius_m: float) -> np.ndarray:
        """The kept points within ``radius_m`` (m) of ``position`` horizontally, (n, 3) m.

        ``position`` (3,) m, W. The newest cloud is not included; chunks whose box lies
        farther are skipped whole.
        """
        p = np.asarray(position, dtype=float)[:2]
        r2 = float(radius_m) ** 2
        parts = [
            pts
            for pts, _, lo, hi in self._chunks
            if float(np.sum(np.maximum(np.maximum(lo[:2] - p, p - hi[:2]), 0.0) ** 2)) <= r2
        ] + self._fresh
        if not parts:
            return np.zeros((0, 3))
        return points_within(np.concatenate(parts), position, radius_m)

    @property
    def n_views(self) -> int:
        """Depth images kept."""
        return self._n_views

    def distance(self, query_world: np.ndarray, upper_bound_m: float = np.inf) -> np.ndarray:
        """Distance of each query point to the nearest kept point, m, capped at the bound.

        Args:
            query_world: (m, 3) points, m, W.
            upper_bound_m: cap of the result, m (> 0; only cells within it are visited).
        """
        q = np.ascontiguousarray(query_world, dtype=np.float64).reshape(-1, 3)
        return _two_grid_distances(
            q, float(upper_bound_m), self._grid.arrays, self.newest_grid.arrays, GRID_CELL_M
        )

    def newest_only(self) -> _NewestOnly:
        """The newest cloud alone, with this interface: for re-checking committed plans."""
        return _NewestOnly(self)

    def observed(
        self,
        query_world: np.ndarray,
        *,
        half_fov_rad: float,
        range_m: float,
        near_m: float,
        margin_m: float = 0.0,
        known: np.ndarray | None = None,
    ) -> np.ndarray:
        """Whether each query point ((m, 3) m, W) was observed free, (m,) bool.

        With depth views: the ray-cast test of the module docstring, with a disc of
        ``margin_m`` (m) around each point (:func:`observed_disc`), the discs ``known``
        free ((k, 3) rows ``(x, y, radius)``) and the take-off clearing counting as seen.
        Without: within ``range_m`` (m) and ``half_fov_rad`` (rad) of some cloud's pose,
        horizontally, or within ``near_m`` (m) of the newest camera position.
        """
        q = np.ascontiguousarray(np.asarray(query_world, dtype=float).reshape(-1, 3))
        if self._n_views > 0 and self._depths is not None:
            views = self._views(float(range_m))
            return observed_nb(q, float(margin_m), self.known_discs(known), views)
        if self._poses:
            origins = np.array([o for o, _ in self._poses])
            yaws = np.array([y for _, y in self._poses])
            dx = q[:, None, 0] - origins[None, :, 0]
            dy = q[:, None, 1] - origins[None, :, 1]
            dist = np.hypot(dx, dy)
            along = dx * np.cos(yaws)[None, :] + dy * np.sin(yaws)[None, :]
            seen = ((dist <= range_m) & (along >= math.cos(half_fov_rad) * dist)).any(axis=1)
        else:
            return np.ones(len(q), dtype=bool)
        if self._poses:
            origin = self._poses[-1][0]
            seen |= np.hypot(q[:, 0] - origin[0], q[:, 1] - origin[1]) <= near_m
        return seen

    def known_discs(self, extra: np.ndarray | None = None) -> np.ndarray:
        """Discs known free without a view: (k, 3) rows ``(x, y, radius)`` m, W.

        The take-off clearing (:attr:`clearing`) and ``extra``.
        """
        rows = [] if self.clearing is None else [np.asarray(self.clearing, dtype=float)]
        if extra is not None:
            rows.extend(np.asarray(extra, dtype=float).reshape(-1, 3))
        return np.array(rows, dtype=float).reshape(-1, 3)

    def _views(self, range_m: float) -> tuple:
        """The depth views as the kernels take them (:func:`observed_point`).

        The range is capped at ``range_m`` (m).
        """
        depths = _NO_DEPTHS if self._depths is None else self._depths
        return (
            depths,
            self._rot,
            self._org,
            self._focal,
            min(self._range, range_m),
            self._n_views,
            self._newest_view,
        )

    def kernel_inputs(self, config: object) -> tuple:
        """What :func:`~tubefly.planning.check.check_primitives` compiles against.

        ``(grids, cell, views, frustum, mode)``: the kept and newest point grids, their
        cell (m); the depth views ``(depths, rotations, origins, focal px, range m,
        count, newest)`` and the poses ``(origins (P, 3), cos yaw, sin yaw, range m,
        cos of the half field of view)`` that :meth:`observed` tests against, with the
        ``config``'s range and field of view; mode 1 with views, 2 with poses only, 0
        with neither (everything observed).
        """
        range_m = float(config.sensor_range_m)  # type: ignore[attr-defined]
        half = 0.5 * math.radians(config.hfov_deg)  # type: ignore[attr-defined]
        mode = 1 if (self._n_views > 0 and self._depths is not None) else (2 if self._poses else 0)
        if mode != 2:  # the poses are read in mode 2 only: not gathered every cycle
            poses = _NO_POSES
        else:
            if self._frustum is None:
                origins = np.array([o for o, _ in self._poses])
                yaws = np.array([y for _, y in self._poses])
                self._frustum = (origins, np.cos(yaws), np.sin(yaws))
            poses = self._frustum
        frustum = (*poses, range_m, math.cos(half))
        views = self._views(range_m)
        return (self._grid.arrays, self.newest_grid.arrays), GRID_CELL_M, views, frustum, mode


_NO_DEPTHS = np.full((1, 1, 1), np.nan)
"""The kernels' depth images before the first view."""
_NO_POSES = (np.zeros((0, 3)), np.zeros(0), np.zeros(0))
"""The kernels' cloud poses (origins, cos yaw, sin yaw) where they are not read."""
