"""Obstacle count N from the flight software's points alone (the input of Fig. 3b's law).

Lopez, Slotine, How, ICRA 2018, Sec. V and Fig. 3b: the boundary layer thickness Phi is
a function of "the number of obstacles" N currently seen. The paper does not say how N is
obtained; here it is the number of distinct clusters of points (world frame, built with
the estimated pose), never anything read from the world. Which points
(``ObstacleCountConfig.source``, not in the paper): by default the new cloud and the
planner's kept points within 6 m of the vehicle (the clutter it knows around it, wherever
its 60 degree view looks); ``view`` clusters the new cloud alone. Each time:

1. drop the ground: points with z below ``ground_z_m`` (0.3 m). The ground returns
   themselves scatter by about 1 cm in z (:mod:`tubefly.sensing.depth`), but the cloud is
   built with the *estimated* pose, so an altitude error shifts them all and an attitude
   error of 0.5 deg tilts them by 5 cm at 6 m; 0.3 m stays clear of both and only loses
   the foot of each (5 m tall) pole. N feeds the Phi law only; the planner checks
   collisions against the raw cloud, ground included;
2. cluster in the horizontal plane by fixed-radius connectivity: two points closer than
   ``link_m`` (0.35 m, a bit over a pole diameter, below the generators' 0.5 m gap)
   belong to the same obstacle (the connected components of that graph, i.e. DBSCAN
   with min_samples = 1);
3. count the clusters with at least ``min_points`` points (2: a pole at 6 m still covers
   about 3 columns of tens of rows; a single stray point is not an obstacle).

The clustering runs on a hash grid of cell side ``link_m / sqrt(2)``: all points of one
cell are linked (the cell diagonal is ``link_m``), so the components are found over cells,
testing point pairs only between distinct neighbouring cells not yet joined (union-find).

:func:`visible_poles` is the ground truth for tests and metrics only: which poles the
noise-free camera actually sees (at least one pixel ray ends on them).

The perception chain is timed by :mod:`tubefly.bench.perception` (``tubefly bench``).
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np
from numba import njit
from pydantic import Field

from tubefly.config import StrictModel
from tubefly.sensing.depth import DepthCamera
from tubefly.world.forest import World


class CountSource(StrEnum):
    """Which points the obstacle count N clusters."""

    MAP = "map"
    """The new cloud and the planner's kept obstacle points within ``map_radius_m`` of
    the vehicle (horizontally): the clutter the vehicle knows around it."""
    VIEW = "view"
    """The new cloud alone: the obstacles in the field of view now."""


class ObstacleCountConfig(StrictModel):
    """Parameters of the obstacle count (not in paper; all assumed).

    Attributes:
        ground_z_m: points below this height (world frame) are ground, m.
        link_m: points closer than this (horizontally) are the same obstacle, m.
        min_points: smallest cluster that counts as an obstacle.
        source: which points are clustered (:class:`CountSource`; assumed ``map``). The
            paper's words are "the number of observed obstacles" and, in world 2, Phi
            expanding "when no obstacles were in the sensor's FOV". Counted in the view
            alone, N falls whenever the 60 degree view looks into a gap, along a
            corridor or at the world's edge, Phi widens there and the wider buffer
            blocks the way on: in world 2 the count law's flights stopped and timed out
            more than the clear-path law's. Counted in the map around the vehicle, N is
            the clutter the vehicle is in, wherever it looks. Only the count law reads
            N; under the other laws the log's N is the view's (the map's clustering
            costs about 1 ms a frame).
        map_radius_m: the radius of the ``map`` count, m (assumed 6: the camera's range).
    """

    ground_z_m: float = Field(0.3, allow_inf_nan=False)
    link_m: float = Field(0.35, gt=0.0, allow_inf_nan=False)
    min_points: int = Field(2, ge=1)
    source: CountSource = CountSource.MAP
    map_radius_m: float = Field(6.0, gt=0.0, allow_inf_nan=False)


@njit(cache=True, inline="always")
def _find(parent: np.ndarray, i: int) -> int:
    """Root of ``i`` in the union-find forest ``parent``, with path halving."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def cluster_points_nb(
    points: np.ndarray, ground_z_m: float, link_m: float, min_points: int
) -> tuple[np.ndarray, int]:
    """Horizontal fixed-radius clusters of the non-ground points of ``points`` (n, 3), m.

    Returns:
        ``(labels (n,), n_clusters)``: the cluster of each point, 0..n_clusters-1 for
        clusters of at least ``min_points`` points, -1 for ground, non-finite points and
        smaller clusters.
    """
    n = points.shape[0]
    labels = np.full(n, -1, dtype=np.int64)
    keep = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        if z >= ground_z_m and math.isfinite(x) and math.isfinite(y):
            keep[m] = i
            m += 1
    if m == 0:
        return labels, 0
    side = link_m / math.sqrt(2.0)
    ix = np.empty(m, dtype=np.int64)
    iy = np.empty(m, dtype=np.int64)
    for k in range(m):
        ix[k] = math.floor(points[keep[k], 0] / side)
        iy[k] = math.floor(points[keep[k], 1] / side)
    ix_min, iy_min = ix.min(), iy.min()
    span_y = iy.max() - iy_min + 1
    key = (ix - ix_min) * span_y + (iy - iy_min)
    order = np.argsort(key)
    skey = key[order]
    # Cells: runs of equal keys in the sorted order.
    cell_key = np.empty(m, dtype=np.int64)
    cell_first = np.empty(m + 1, dtype=np.int64)
    n_cells = 0
    for k in range(m):
        if k == 0 or skey[k] != skey[k - 1]:
            cell_key[n_cells] = skey[k]
            cell_first[n_cells] = k
            n_cells += 1
    cell_first[n_cells] = m
    cell_key = cell_key[:n_cells]
    parent = np.arange(n_cells)
    link2 = link_m * link_m
    for c in range(n_cells):
        cx = cell_key[c] // span_y
        cy = cell_key[c] % span_y
        for ddx in range(-2, 3):
            for ddy in range(-2, 3):
                if abs(ddx) == 2 and abs(ddy) == 2:
                    continue  # nearest points of these cells are link_m apart
                ny_ = cy + ddy
                if ny_ < 0 or ny_ >= span_y:
                    continue
                nkey = (cx + ddx) * span_y + ny_
                if nkey <= cell_key[c]:
                    continue  # each pair of cells once
                d = np.searchsorted(cell_key, nkey)
                if d >= n_cells or cell_key[d] != nkey:
                    continue
                ra, rb = _find(parent, c), _find(parent, d)
                if ra == rb:
                    continue
                joined = False
                for a in range(cell_first[c], cell_first[c + 1]):
                    pa = keep[order[a]]
                    for b in range(cell_first[d], cell_first[d + 1]):
                        pb = keep[order[b]]
                        ex = points[pa, 0] - points[pb, 0]
                        ey = points[pa, 1] - points[pb, 1]
                        if ex * ex + ey * ey <= link2:
                            joined = True
                            break
                    if joined:
                        break
                if joined:
                    parent[ra] = rb
    # Sizes per root, then labels for the big enough clusters.
    size = np.zeros(n_cells, dtype=np.int64)
    for c in range(n_cells):
        size[_find(parent, c)] += cell_first[c + 1] - cell_first[c]
    label_of_root = np.full(n_cells, -1, dtype=np.int64)
    n_clusters = 0
    for c in range(n_cells):
        r = _find(parent, c)
        if size[r] >= min_points and label_of_root[r] < 0:
            label_of_root[r] = n_clusters
            n_clusters += 1
    for c in range(n_cells):
        lab = label_of_root[_find(parent, c)]
        for a in range(cell_first[c], cell_first[c + 1]):
            labels[keep[order[a]]] = lab
    return labels, n_clusters


def cluster_obstacles(
    points_world: np.ndarray, config: ObstacleCountConfig | None = None
) -> tuple[np.ndarray, int]:
    """Cluster labels (n,) (-1: ground or too small) and cluster count of a cloud (n, 3), m."""
    c = config if config is not None else ObstacleCountConfig()
    pts = np.ascontiguousarray(points_world, dtype=np.float64).reshape(-1, 3)
    labels, n = cluster_points_nb(pts, c.ground_z_m, c.link_m, c.min_points)
    return labels, int(n)


def count_obstacles(points_world: np.ndarray, config: ObstacleCountConfig | None = None) -> int:
    """Number N of distinct obstacles in a point cloud (n, 3), m, world frame."""
    return cluster_obstacles(points_world, config)[1]


def visible_poles(
    world: World,
    position: np.ndarray,
    quat: np.ndarray,
    camera: DepthCamera,
    *,
    min_pixels: int = 1,
) -> np.ndarray:
    """Ground truth for tests: indices of the poles the camera truly sees from a pose.

    A pole is visible when at least ``min_pixels`` pixel rays of the noise-free cast
    (:meth:`DepthCamera.cast`, true pose) end on it within the camera's range limits,
    i.e. in view, in range and not fully occluded.

    Args:
        world: the world.
        position: (3,) true body position, m, world frame.
        quat: (4,) true attitude ``[w, x, y, z]``, body -> world.
        camera: the depth camera.
        min_pixels: pixels a pole must cover to count.

    Returns:
        Sorted unique pole indices (int64).
    """
    _, hit = camera.cast(world, position, quat)
    ids, counts = np.unique(hit[hit >= 0], return_counts=True)
    return ids[counts >= min_pixels].astype(np.int64)
