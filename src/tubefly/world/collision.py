"""Collision truth: the vehicle as a sphere against the poles, the ground and the bounds.

Used by the simulator (truth side only) every physics tick, so the core
:func:`check_collision_nb` is a ``numba`` kernel that visits only the pole-grid cells near
the vehicle (:class:`tubefly.world.forest.WorldGeometry`), ring by ring outward until no
farther cell can hold a nearer pole: the nearest pole is exact at any distance, and near
the forest only a handful of poles are looked at.

Distances (all m, world frame):

- pole clearance: Euclidean distance from the sphere's surface to the solid pole cylinder
  (radius r_p, from z = 0 to height h). Below the pole top this is the horizontal distance
  to the axis minus r_p minus the vehicle radius; above it, the distance to the top disc's
  rim or face. Negative when the sphere penetrates the pole.
- ground clearance: ``z - r`` (sphere bottom above the plane z = 0). Whether the ground
  counts is the simulator's decision (``ground_active``: false while landed).
- bounds: the sphere *centre* must stay inside ``[bounds_min, bounds_max]``; the lower z
  face is checked only with ``ground_active`` (a landed vehicle rests on it).

A collision is declared when a clearance is <= 0 (touching counts). When several things
are hit at once, the reported one is the first of pole, ground, bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from tubefly.world.forest import World, WorldGeometry


class Hit(IntEnum):
    """What the vehicle hit (an int so the compiled kernel can return it)."""

    NONE = 0
    """Nothing: all clearances positive."""
    POLE = 1
    """A pole: the sphere touches or penetrates a cylinder."""
    GROUND = 2
    """The ground plane z = 0 (only checked when the ground is active)."""
    BOUNDS = 3
    """The sphere centre left the world bounds."""


@njit(cache=True, inline="always")
def _distance_to_pole(px: float, py: float, pz: float, pole: np.ndarray) -> float:
    """Signed distance (m) from point p to the solid cylinder ``pole`` = [x, y, r, h]."""
    rho = math.sqrt((px - pole[0]) ** 2 + (py - pole[1]) ** 2)
    dr = rho - pole[2]
    h = pole[3]
    if pz > h:
        dz = pz - h
        if dr <= 0.0:
            return dz
        return math.sqrt(dr * dr + dz * dz)
    if dr > 0.0:
        return dr
    # Inside the cylinder (or under it): the pole is rooted in the ground.
    return max(dr, pz - h)


@njit(cache=True)
def nearest_pole_nb(
    position: np.ndarray,
    poles: np.ndarray,
    grid_f: np.ndarray,
    grid_i: np.ndarray,
    cell_start: np.ndarray,
    cell_items: np.ndarray,
) -> tuple[float, int]:
    """Nearest pole to ``position`` (3,), m: (signed distance to its surface, index).

    Exact: the grid cells are visited in square rings around the position's cell until
    the ring's lower bound on the distance exceeds the best distance found. Returns
    ``(inf, -1)`` for a world without poles.
    """
    n = poles.shape[0]
    if n == 0:
        return math.inf, -1
    if not (math.isfinite(position[0]) and math.isfinite(position[1])):
        return math.nan, -1
    x0, y0, cell, max_r = grid_f[0], grid_f[1], grid_f[2], grid_f[3]
    nx, ny = grid_i[0], grid_i[1]
    px, py, pz = position[0], position[1], position[2]
    cx = math.floor((px - x0) / cell)
    cy = math.floor((py - y0) / cell)
    # Farthest ring that can still hold a grid cell.
    k_max = max(abs(cx), abs(cx - (nx - 1)), abs(cy), abs(cy - (ny - 1)))
    # Rings before the first one that touches the grid hold nothing.
    k_min = max(0, -cx, cx - (nx - 1), -cy, cy - (ny - 1))
    best = math.inf
    best_i = -1
    for k in range(k_min, k_max + 1):
        # Any point of a ring-k cell is at least (k - 1) * cell away horizontally.
        if best < math.inf and (k - 1) * cell - max_r > best:
            break
        for ix in range(max(cx - k, 0), min(cx + k, nx - 1) + 1):
            edge_x = ix == cx - k or ix == cx + k
            step = 1 if edge_x else 2 * k
            iy = cy - k
            while iy <= cy + k:
                if 0 <= iy < ny:
                    c = ix * ny + iy
                    for m in range(cell_start[c], cell_start[c + 1]):
                        j = cell_items[m]
                        d = _distance_to_pole(px, py, pz, poles[j])
                        if d < best:
                            best = d
                            best_i = j
                if k == 0:
                    break
                iy += step
    return best, best_i


@njit(cache=True)
def pole_distances_nb(
    points: np.ndarray,
    poles: np.ndarray,
    grid_f: np.ndarray,
    grid_i: np.ndarray,
    cell_start: np.ndarray,
    cell_items: np.ndarray,
) -> np.ndarray:
    """:func:`nearest_pole_nb`'s surface distance of each of ``points`` (m, 3), m: (m,)."""
    out = np.empty(points.shape[0])
    for k in range(points.shape[0]):
        out[k] = nearest_pole_nb(points[k], poles, grid_f, grid_i, cell_start, cell_items)[0]
    return out


@njit(cache=True)
def check_collision_nb(
    position: np.ndarray,
    vehicle_radius_m: float,
    ground_active: bool,
    poles: np.ndarray,
    grid_f: np.ndarray,
    grid_i: np.ndarray,
    cell_start: np.ndarray,
    cell_items: np.ndarray,
    bounds_min: np.ndarray,
    bounds_max: np.ndarray,
) -> tuple[float, int, bool, int, float]:
    """Collision truth for a sphere of ``vehicle_radius_m`` (m) centred at ``position``.

    Args:
        position: (3,) sphere centre, m, world frame (true state).
        vehicle_radius_m: sphere radius r, m.
        ground_active: whether the ground counts (false while the vehicle is landed).
        poles: (n, 4) poles ``[x, y, r, h]``, m (:attr:`WorldGeometry.poles`).
        grid_f: pole grid floats (:attr:`WorldGeometry.grid_f`).
        grid_i: pole grid sizes (:attr:`WorldGeometry.grid_i`).
        cell_start: pole grid cell offsets (:attr:`WorldGeometry.cell_start`).
        cell_items: pole grid items (:attr:`WorldGeometry.cell_items`).
        bounds_min: (3,) lower corner of the world bounds, m.
        bounds_max: (3,) upper corner of the world bounds, m.

    Returns:
        ``(pole_clearance_m, nearest_pole, collided, hit, ground_clearance_m)``:
        clearance from the sphere surface to the nearest pole (inf without poles), that
        pole's index (-1 without poles), whether anything is hit, what (:class:`Hit`
        value), and the sphere bottom's height above z = 0. A non-finite position
        gives a NaN clearance and no hit (numerical failure is the loop's to report).
    """
    d, i = nearest_pole_nb(position, poles, grid_f, grid_i, cell_start, cell_items)
    clearance = d - vehicle_radius_m
    ground = position[2] - vehicle_radius_m
    hit = 0
    if clearance <= 0.0:
        hit = 1
    elif ground_active and ground <= 0.0:
        hit = 2
    else:
        for k in range(3):
            if position[k] > bounds_max[k] or (
                position[k] < bounds_min[k] and (k < 2 or ground_active)
            ):
                hit = 3
                break
    return clearance, i, hit != 0, hit, ground


@dataclass(frozen=True)
class CollisionResult:
    """One collision check (all m, world frame).

    Attributes:
        pole_clearance_m: distance from the sphere surface to the nearest pole (negative
            when penetrating; inf without poles).
        nearest_pole: index into ``World.poles`` of the nearest pole (-1 without poles).
        collided: whether anything is hit.
        hit: what was hit.
        ground_clearance_m: height of the sphere bottom above z = 0.
    """

    pole_clearance_m: float
    nearest_pole: int
    collided: bool
    hit: Hit
    ground_clearance_m: float


class CollisionChecker:
    """Collision truth for one world and one vehicle radius.

    The pole grid is built once (:attr:`World.geometry`). :meth:`check` is the
    convenient Python call (a few microseconds, mostly call overhead); compiled loops
    can call :func:`check_collision_nb` with :meth:`kernel_args` directly.
    """

    def __init__(self, world: World, vehicle_radius_m: float) -> None:
        """Prepare the checks of ``world`` for a sphere of ``vehicle_radius_m`` (m, > 0)."""
        if not vehicle_radius_m > 0.0:
            raise ValueError(f"vehicle_radius_m must be > 0 (got {vehicle_radius_m})")
        self.world = world
        self.vehicle_radius_m = float(vehicle_radius_m)
        self.geometry: WorldGeometry = world.geometry
        g = self.geometry
        self._args = (*g.args, g.bounds_min, g.bounds_max)

    def kernel_args(self) -> tuple[np.ndarray, ...]:
        """Trailing arguments of :func:`check_collision_nb` (geometry, then bounds)."""
        return self._args

    def check(self, position: np.ndarray, ground_active: bool = True) -> CollisionResult:
        """Check the sphere centred at ``position`` (3,), m, world frame."""
        p = np.ascontiguousarray(position, dtype=np.float64)
        if not p.flags.writeable:  # e.g. World.start: avoid a read-only specialisation
            p = p.copy()
        c, i, col, hit, g = check_collision_nb(
            p, self.vehicle_radius_m, bool(ground_active), *self._args
        )
        return CollisionResult(float(c), int(i), bool(col), Hit(hit), float(g))
