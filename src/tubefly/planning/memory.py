"""Short point-cloud memory of k-d trees, and R-TIP's distance to the obstacles.

``RTIP.md`` ("Collision check against the point cloud"): the world is known only through
the depth camera's point clouds (world frame W, m). A k-d tree is built per cloud; the
memory keeps the last ``n_stored`` (4) stored clouds, a new one stored at most once every
``store_period_s`` (1 s) and only once the camera has moved (see :class:`CloudMemory`),
plus the newest cloud.

Distance
--------
The distance from a point to the obstacles is ``sqrt(mean of the K = 10 squared
nearest-neighbour distances)``, minimum over the trees. It is robust to isolated
outliers but never below the distance to the nearest stored point: for a point at
distance D from a densely sampled surface it exceeds D by about ``r^2 / (4 D)``, r the
radius of the patch holding the K neighbours (a few mm for this camera at 3 m, about
1-2 cm at 6 m, and up to 5 cm or so where a pole's flank is seen at a grazing angle).
``k = 1`` gives the exact nearest-point distance.

Both the RMS distance and the nearest-point distance are 1-Lipschitz in the query point
(each k-th nearest distance is, and so are their RMS and their minimum over trees); the
batched sphere tracing of :mod:`tubefly.planning.rtip` relies on that.

Views (not in RTIP.md)
----------------------
Each cloud also keeps the camera pose it was taken from (its *view*; an empty cloud is a
view too: nothing within range). :meth:`CloudMemory.observed` tells whether a point lies
in some view's horizontal field of view and range: space never observed is unknown, not
free (see :mod:`tubefly.planning.rtip`). The test is in the horizontal plane because the
obstacles are vertical poles: a pole in the view's azimuth span and range shows up in it
at some height, whatever the camera's pitch.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class StoredCloud:
    """One cloud in the memory: its k-d tree, bounding box and view.

    Attributes:
        stamp_s: time of the cloud, s.
        tree: k-d tree of the points, m, W (None for an empty cloud).
        lo: (3,) minimum corner of the points' box, m, W.
        hi: (3,) maximum corner of the points' box, m, W.
        n_points: number of points.
        origin_m: (3,) camera position the cloud was taken from, m, W (None: unknown).
        yaw_rad: camera heading, rad (None: unknown).
    """

    stamp_s: float
    tree: cKDTree | None
    lo: np.ndarray
    hi: np.ndarray
    n_points: int
    origin_m: np.ndarray | None = None
    yaw_rad: float | None = None

    @property
    def box(self) -> tuple[list[float], list[float]]:
        """The bounding box as two lists of floats (fast scalar tests)."""
        return self._box

    def __post_init__(self) -> None:
        object.__setattr__(self, "_box", (self.lo.tolist(), self.hi.tolist()))


def build_cloud(
    stamp_s: float,
    points_world: np.ndarray,
    origin_m: np.ndarray | None = None,
    yaw_rad: float | None = None,
) -> StoredCloud:
    """A :class:`StoredCloud` of ``points_world`` ((n, 3) m, W), taken from a view.

    Non-finite rows are dropped. The tree is built unbalanced and uncompacted (about
    twice as fast to build as scipy's default for a 64 x 48 cloud, and as fast to query).
    """
    pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    origin = None if origin_m is None else np.asarray(origin_m, dtype=float).reshape(3).copy()
    yaw = None if yaw_rad is None else float(yaw_rad)
    if len(pts) == 0:
        empty = np.full(3, np.nan)
        return StoredCloud(float(stamp_s), None, empty, empty, 0, origin, yaw)
    tree = cKDTree(pts, leafsize=16, balanced_tree=False, compact_nodes=False)
    return StoredCloud(
        float(stamp_s), tree, pts.min(axis=0), pts.max(axis=0), len(pts), origin, yaw
    )


class CloudMemory:
    """The last ``n_stored`` stored clouds (at most one per ``store_period_s``) + newest.

    RTIP.md stores a cloud "at most once a second". Here a cloud is stored when the
    period has passed **and** the camera has moved ``min_motion_m`` or turned
    ``min_turn_rad`` since the last stored cloud (when the caller gives the camera
    pose). Not in RTIP.md; without it a vehicle hovering (say, after an emergency stop)
    for 4 s fills the memory with copies of its current view and forgets the poles
    beside it, which it then hits when it moves on.

    Args:
        n_stored: clouds kept in the memory (RTIP.md: 4).
        store_period_s: a new cloud is stored only this long after the last stored one,
            s (RTIP.md: 1).
        k: nearest neighbours in the distance (RTIP.md: K = 10).
        min_motion_m: camera displacement since the last stored cloud that allows a new
            one, m (assumed 0.5).
        min_turn_rad: camera heading change that allows a new one, rad (assumed 0.26,
            15 deg).
    """

    def __init__(
        self,
        *,
        n_stored: int = 4,
        store_period_s: float = 1.0,
        k: int = 10,
        min_motion_m: float = 0.5,
        min_turn_rad: float = 0.26,
    ) -> None:
        if n_stored < 0 or store_period_s < 0.0 or k < 1:
            raise ValueError("n_stored >= 0, store_period_s >= 0 and k >= 1 are required")
        self.k = int(k)
        self.store_period_s = float(store_period_s)
        self.min_motion_m = float(min_motion_m)
        self.min_turn_rad = float(min_turn_rad)
        self.stored: deque[StoredCloud] = deque(maxlen=int(n_stored))
        self.newest: StoredCloud | None = None
        self._last_store_s = -np.inf
        self._last_pose: tuple[np.ndarray, float] | None = None

    def add(
        self,
        stamp_s: float,
        points_world: np.ndarray,
        origin_m: np.ndarray | None = None,
        yaw_rad: float | None = None,
    ) -> None:
        """Take a new cloud ((n, 3) m, W) at ``stamp_s`` (s): newest, maybe also stored.

        ``origin_m`` ((3,) m, W) and ``yaw_rad`` (rad) are the camera pose the cloud was
        taken from (optional: without them only the period counts, and the cloud is no
        view for :meth:`observed`).
        """
        cloud = build_cloud(stamp_s, points_world, origin_m, yaw_rad)
        self.newest = cloud
        if stamp_s - self._last_store_s < self.store_period_s:
            return
        if cloud.origin_m is not None and cloud.yaw_rad is not None and self._last_pose:
            moved = float(np.linalg.norm(cloud.origin_m - self._last_pose[0]))
            turned = abs(math.remainder(cloud.yaw_rad - self._last_pose[1], 2.0 * math.pi))
            if moved < self.min_motion_m and turned < self.min_turn_rad:
                return
        if self.stored.maxlen:
            self.stored.append(cloud)
        self._last_store_s = float(stamp_s)
        if cloud.origin_m is not None and cloud.yaw_rad is not None:
            self._last_pose = (cloud.origin_m, cloud.yaw_rad)

    def clouds(self) -> list[StoredCloud]:
        """Every distinct cloud in the memory (the newest may also be the last stored)."""
        out = list(self.stored)
        if self.newest is not None and all(c is not self.newest for c in out):
            out.append(self.newest)
        return out

    def points(self) -> np.ndarray:
        """All points of the memory, (n, 3) m, W (for tests and plots)."""
        trees = [c.tree.data for c in self.clouds() if c.tree is not None]
        return np.concatenate(trees) if trees else np.zeros((0, 3))

    def distance(self, query_world: np.ndarray, upper_bound_m: float = np.inf) -> np.ndarray:
        """R-TIP distance to the obstacles of each query point, m, capped at the bound.

        ``sqrt(mean_k d_k^2)`` over the k nearest points of a tree, minimum over the trees
        (inf with an empty memory). With a finite ``upper_bound_m`` the result is a
        lower bound of ``min(distance, upper_bound_m)``, exact wherever every tree's K
        nearest points lie within the bound: neighbours beyond it count as at the
        bound (a lower bound of their distance, so a capped value is never too large:
        what the collision check needs), and trees whose box is farther than the bound
        from every query point are skipped.

        Args:
            query_world: (m, 3) points, m, W.
            upper_bound_m: cap of the result, m (> 0).
        """
        q = np.asarray(query_world, dtype=float).reshape(-1, 3)
        ub = float(upper_bound_m)
        best = np.full(len(q), ub)
        if len(q) == 0:
            return best
        qlo, qhi = q.min(axis=0).tolist(), q.max(axis=0).tolist()
        for cloud in self.clouds():
            if cloud.tree is None:
                continue
            gap2 = 0.0
            for lo, hi, a, b in zip(cloud.box[0], cloud.box[1], qlo, qhi, strict=True):
                g = max(lo - b, a - hi, 0.0)
                gap2 += g * g
            if gap2 > ub * ub:
                continue
            k = min(self.k, cloud.n_points)
            d, _ = cloud.tree.query(q, k=k, distance_upper_bound=ub)
            if k == 1:
                np.minimum(best, d, out=best)
                continue
            np.minimum(d, ub, out=d)
            rms = np.sqrt(np.einsum("ij,ij->i", d, d) * (1.0 / k))
            np.minimum(best, rms, out=best)
        return best

    def observed(
        self,
        query_world: np.ndarray,
        *,
        half_fov_rad: float,
        range_m: float,
        near_m: float,
        margin_m: float = 0.0,
    ) -> np.ndarray:
        """Whether each query point lies in the view of some cloud of the memory, (m,).

        In the horizontal plane (module docstring): within ``range_m`` (m) of a view's
        origin and within ``half_fov_rad`` (rad) of its heading, or within ``near_m``
        (m) of the newest view's origin (the vehicle's own surroundings, seen while
        approaching). Without any view with a pose, everything counts as observed (the
        caller gave no poses: R-TIP's behaviour). ``margin_m`` is accepted for the
        interface of :meth:`~tubefly.planning.map.PlannerMap.observed` and ignored: a
        frustum test knows no occlusion to keep a margin from.
        """
        q = np.asarray(query_world, dtype=float).reshape(-1, 3)
        views = [c for c in self.clouds() if c.origin_m is not None and c.yaw_rad is not None]
        if not views:
            return np.ones(len(q), dtype=bool)
        seen = np.zeros(len(q), dtype=bool)
        cos_half = math.cos(half_fov_rad)
        for v in views:
            assert v.origin_m is not None and v.yaw_rad is not None
            dx = q[:, 0] - v.origin_m[0]
            dy = q[:, 1] - v.origin_m[1]
            dist = np.hypot(dx, dy)
            along = dx * math.cos(v.yaw_rad) + dy * math.sin(v.yaw_rad)
            seen |= (dist <= range_m) & (along >= cos_half * dist)
        newest = self.newest
        if newest is not None and newest.origin_m is not None:
            near = np.hypot(q[:, 0] - newest.origin_m[0], q[:, 1] - newest.origin_m[1])
            seen |= near <= near_m
        return seen


def brute_force_distance(
    query_world: np.ndarray, clouds: list[np.ndarray], k: int = 10
) -> np.ndarray:
    """Reference implementation of :meth:`CloudMemory.distance` without trees (tests).

    ``clouds`` are (n_i, 3) point arrays, m, W; returns (m,) m.
    """
    q = np.asarray(query_world, dtype=float).reshape(-1, 3)
    best = np.full(len(q), np.inf)
    for pts in clouds:
        if len(pts) == 0:
            continue
        d2 = np.sum((q[:, None, :] - pts[None, :, :]) ** 2, axis=-1)
        kk = min(k, pts.shape[0])
        part = np.sort(d2, axis=1)[:, :kk]
        best = np.minimum(best, np.sqrt(part.mean(axis=1)))
    return best
