"""The planner's map: every obstacle point seen near the vehicle, and the space seen free.

Not in R-TIP, whose memory is the last four clouds (``RTIP.md``); this is the persistent
local map that ``SAFETY.md`` asks for, in the manner of FASTER (Tordesillas et al. 2019)
and EGO-Planner (Zhou et al. 2021), with the depth images themselves as the record of
free space instead of a voxel grid:

- **Occupied**: each cloud's points (world frame W, m, built with the estimated pose) are
  kept, one per ``voxel_m`` cube, in k-d trees: the newest cloud whole, the points new
  since the last chunk in a *fresh* tree, and older ones in chunks of ``chunk_period_s``.
  A chunk is forgotten only once its whole box is farther than ``keep_radius_m`` from the
  camera (horizontally): it no longer matters to any path the planner can check from
  here (check length plus the longest stop). Distances are to the nearest kept point
  (exact, 1-Lipschitz: what the sphere tracing of :mod:`tubefly.planning.check` needs).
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
  is caught by its neighbours in the window. Space within ``near_m`` of the newest
  camera position counts as observed: the vehicle is there (its own surroundings were
  seen on the way in), and the narrow vertical field of view never holds it.

Without views (the caller gave no depth images) the horizontal frustum of each cloud's
pose stands in for them, as :class:`~tubefly.planning.memory.CloudMemory` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, typed, types

from tubefly.planning.memory import StoredCloud, build_cloud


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
def observed_nb(
    q: np.ndarray,
    margin: float,
    depths: np.ndarray,
    rotations: np.ndarray,
    origins: np.ndarray,
    focal_px: float,
    max_range_m: float,
    n_views: int,
    newest: int,
) -> np.ndarray:
    """Whether some view saw each point of ``q`` ((m, 3) m, W) free, disc ``margin`` m.

    ``depths`` (V, H, W), ``rotations`` (V, 3, 3) optical -> world, ``origins`` (V, 3):
    a ring of views of which the first ``n_views`` are valid, ``newest`` the index of the
    newest; views are tried newest first. See the module docstring for the test.
    """
    m = q.shape[0]
    height, width = depths.shape[1], depths.shape[2]
    out = np.zeros(m, dtype=np.bool_)
    for k in range(m):
        for step in range(n_views):
            v = (newest - step) % n_views
            dx = q[k, 0] - origins[v, 0]
            dy = q[k, 1] - origins[v, 1]
            dz = q[k, 2] - origins[v, 2]
            R = rotations[v]
            cx = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
            cy = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
            z = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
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
                out[k] = True
                break
    return out


@njit(cache=True)
def _insert_new(keys: np.ndarray, seen: dict) -> np.ndarray:
    """Mark which of ``keys`` are not in ``seen`` yet, and insert them (a compiled set)."""
    new = np.zeros(keys.shape[0], dtype=np.bool_)
    for i in range(keys.shape[0]):
        k = keys[i]
        if k not in seen:
            seen[k] = True
            new[i] = True
    return new


@njit(cache=True)
def _remove(keys: np.ndarray, seen: dict) -> None:
    """Forget ``keys`` (those of a forgotten chunk)."""
    for i in range(keys.shape[0]):
        seen.pop(keys[i], False)


class _NewestOnly:
    """The map as seen by a re-check of a committed plan: only the newest cloud's points.

    Every point entered the map as part of a newest cloud, and every cloud is checked
    against the plan in force when it arrives, so a plan certified against the whole map
    stays certified unless a newest cloud says otherwise.
    """

    def __init__(self, cloud: StoredCloud | None) -> None:
        self._clouds = [] if cloud is None or cloud.tree is None else [cloud]

    def clouds(self) -> list[StoredCloud]:
        """The newest cloud (or nothing)."""
        return self._clouds

    def distance(self, query_world: np.ndarray, upper_bound_m: float = np.inf) -> np.ndarray:
        """Distance to the newest cloud's nearest point, m, capped (see PlannerMap)."""
        return _distance(self._clouds, query_world, upper_bound_m)

    def observed(self, query_world: np.ndarray, **_: object) -> np.ndarray:
        """Everything (a re-check keeps no observed-space cut)."""
        return np.ones(len(np.asarray(query_world).reshape(-1, 3)), dtype=bool)


def _distance(
    clouds: list[StoredCloud], query_world: np.ndarray, upper_bound_m: float
) -> np.ndarray:
    """Nearest-point distance over several trees, capped; trees beyond the cap skipped."""
    q = np.asarray(query_world, dtype=float).reshape(-1, 3)
    ub = float(upper_bound_m)
    best = np.full(len(q), ub)
    if len(q) == 0:
        return best
    qlo, qhi = q.min(axis=0).tolist(), q.max(axis=0).tolist()
    for cloud in clouds:
        if cloud.tree is None:
            continue
        gap2 = 0.0
        for lo, hi, a, b in zip(cloud.box[0], cloud.box[1], qlo, qhi, strict=True):
            g = max(lo - b, a - hi, 0.0)
            gap2 += g * g
        if gap2 > ub * ub:
            continue
        d, _ = cloud.tree.query(q, k=1, distance_upper_bound=ub)
        np.minimum(best, d, out=best)
    return best


_COMBINE_EVERY = 4
"""The chunks are combined into one tree (and far ones forgotten) every this many periods."""


class PlannerMap:
    """Persistent local map: obstacle points kept while they matter, and views of free space.

    Args:
        voxel_m: one kept point per cube of this side, m (assumed 0.05: below the
            camera's pixel spacing beyond 3 m).
        chunk_period_s: points new for this long become a chunk, s (assumed 0.25: the
            fresh points' tree, rebuilt every frame, stays small; the chunks' combined
            tree, a few ms for the 10-20 thousand points kept in a forest, is rebuilt
            every fourth period).
        keep_radius_m: chunks and views farther than this from the camera (horizontally)
            are forgotten, m (assumed 12: twice the sensor range).
        max_views: depth images kept (assumed 64).
        view_min_motion_m: a new view is kept once the camera moved this far since the
            last kept one, m (assumed 0.25) ...
        view_min_turn_rad: ... or turned this much, rad (assumed 0.1).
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
    ) -> None:
        if voxel_m <= 0.0 or keep_radius_m <= 0.0 or max_views < 1:
            raise ValueError("voxel_m > 0, keep_radius_m > 0 and max_views >= 1 are required")
        self.voxel_m = float(voxel_m)
        self.chunk_period_s = float(chunk_period_s)
        self.keep_radius_m = float(keep_radius_m)
        self.max_views = int(max_views)
        self.view_min_motion_m = float(view_min_motion_m)
        self.view_min_turn_rad = float(view_min_turn_rad)
        self.newest: StoredCloud | None = None
        self._chunks: list[tuple[np.ndarray, np.ndarray]] = []  # (points, their voxel keys)
        self._fresh: list[np.ndarray] = []
        self._fresh_keys: list[np.ndarray] = []
        self._fresh_cloud: StoredCloud | None = None
        self._keys = typed.Dict.empty(types.int64, types.boolean)
        self._combined: StoredCloud | None = None  # one tree over the combined chunks
        self._pending: list[StoredCloud] = []  # trees of the chunks sealed since
        self._seals = 0  # chunk periods since the last combination
        self._origin: np.ndarray | None = None
        self._last_chunk_s = -math.inf
        self._poses: list[tuple[np.ndarray, float]] = []  # frustum fallback: cloud poses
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
        """
        cloud = build_cloud(stamp_s, points_world, origin_m, yaw_rad)
        self.newest = cloud
        if cloud.tree is not None:
            pts = cloud.tree.data
            keys = self._voxel_keys(pts)
            keys, first = np.unique(keys, return_index=True)
            new = _insert_new(keys, self._keys)
            if new.any():
                self._fresh.append(pts[first[new]])
                self._fresh_keys.append(keys[new])
                self._fresh_cloud = None
        if stamp_s - self._last_chunk_s >= self.chunk_period_s:
            self._seal_chunk(stamp_s)
        if origin_m is not None and yaw_rad is not None:
            self._poses.append((np.asarray(origin_m, dtype=float).copy(), float(yaw_rad)))
            del self._poses[: -self.max_views]
        if view is not None:
            self._add_view(view, yaw_rad)
        if origin_m is not None:
            self._origin = np.asarray(origin_m, dtype=float)

    def _voxel_keys(self, pts: np.ndarray) -> np.ndarray:
        """One int64 per voxel (21 bits an axis, offset so that +-50 km fits)."""
        cell = np.floor(pts / self.voxel_m).astype(np.int64) + (1 << 20)
        return (cell[:, 0] << 42) | (cell[:, 1] << 21) | cell[:, 2]

    def _seal_chunk(self, stamp_s: float) -> None:
        """The points new for a chunk period become a chunk, with a tree of its own.

        Every ``_COMBINE_EVERY`` periods the chunks are combined into one tree (and those
        now far away forgotten), so a query visits the combined tree, the few chunks
        sealed since, the fresh points' tree and the newest cloud's.
        """
        self._last_chunk_s = float(stamp_s)
        self._seals += 1
        if self._fresh:
            pts = np.concatenate(self._fresh)
            keys = np.concatenate(self._fresh_keys)
            self._chunks.append((pts, keys))
            self._pending.append(build_cloud(stamp_s, pts))
            self._fresh, self._fresh_keys, self._fresh_cloud = [], [], None
        if self._seals >= _COMBINE_EVERY:
            self._seals = 0
            changed = bool(self._pending)
            if self._origin is not None:
                changed |= self._forget_far(self._origin)
            self._pending = []
            if changed:
                parts = [pts for pts, _ in self._chunks]
                self._combined = build_cloud(stamp_s, np.concatenate(parts)) if parts else None

    def _add_view(self, view: DepthView, yaw_rad: float | None) -> None:
        origin = np.asarray(view.origin_m, dtype=float)
        yaw = 0.0 if yaw_rad is None else float(yaw_rad)
        if self._depths is None:
            self._depths = np.full((self.max_views, *view.depth.shape), np.nan)
            self._focal, self._range = float(view.focal_px), float(view.max_range_m)
        if self._last_view is not None and self._n_views > 0:
            moved = float(np.linalg.norm(origin - self._last_view[0]))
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

    def _forget_far(self, origin: np.ndarray) -> bool:
        """Drop the chunks whose box is farther than the keep radius; whether any was."""
        r = self.keep_radius_m
        kept = []
        for pts, keys in self._chunks:
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            gx = max(lo[0] - origin[0], origin[0] - hi[0], 0.0)
            gy = max(lo[1] - origin[1], origin[1] - hi[1], 0.0)
            if gx * gx + gy * gy > r * r:
                _remove(keys, self._keys)
            else:
                kept.append((pts, keys))
        dropped = len(kept) < len(self._chunks)
        self._chunks = kept
        return dropped

    # ------------------------------------------------------------------ queries
    def clouds(self) -> list[StoredCloud]:
        """Every tree of the map: the chunks' (combined), the fresh points', the newest."""
        out = ([] if self._combined is None else [self._combined]) + self._pending
        if self._fresh:
            if self._fresh_cloud is None:
                self._fresh_cloud = build_cloud(self._last_chunk_s, np.concatenate(self._fresh))
            out.append(self._fresh_cloud)
        if self.newest is not None:
            out.append(self.newest)
        return out

    def points(self) -> np.ndarray:
        """Every kept point, (n, 3) m, W (tests and plots; the newest cloud not repeated)."""
        parts = [pts for pts, _ in self._chunks] + self._fresh
        return np.concatenate(parts) if parts else np.zeros((0, 3))

    @property
    def n_views(self) -> int:
        """Depth images kept."""
        return self._n_views

    def distance(self, query_world: np.ndarray, upper_bound_m: float = np.inf) -> np.ndarray:
        """Distance of each query point to the nearest kept point, m, capped at the bound.

        Args:
            query_world: (m, 3) points, m, W.
            upper_bound_m: cap of the result, m (> 0); trees whose box is farther than
                it from every query point are skipped.
        """
        return _distance(self.clouds(), query_world, upper_bound_m)

    def newest_only(self) -> _NewestOnly:
        """The newest cloud alone, with this interface: for re-checking committed plans."""
        return _NewestOnly(self.newest)

    def observed(
        self,
        query_world: np.ndarray,
        *,
        half_fov_rad: float,
        range_m: float,
        near_m: float,
        margin_m: float = 0.0,
    ) -> np.ndarray:
        """Whether each query point ((m, 3) m, W) was observed free, (m,) bool.

        With depth views: the ray-cast test of the module docstring, with a disc of
        ``margin_m`` (m) around each point. Without: within ``range_m`` (m) and
        ``half_fov_rad`` (rad) of some cloud's pose, horizontally. Either way, points
        within ``near_m`` (m) of the newest camera position count as observed.
        """
        q = np.ascontiguousarray(np.asarray(query_world, dtype=float).reshape(-1, 3))
        if self._n_views > 0 and self._depths is not None:
            seen = observed_nb(
                q,
                float(margin_m),
                self._depths,
                self._rot,
                self._org,
                self._focal,
                min(self._range, float(range_m)),
                self._n_views,
                self._newest_view,
            )
        elif self._poses:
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
