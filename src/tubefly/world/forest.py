"""Pole forests: the worlds of the paper, seedable generators, and world files.

Lopez, Slotine, How, "Robust Collision Avoidance via Sliding Control", ICRA 2018,
Sec. VII-A: world 1 (Fig. 4) has 150 obstacles placed at random in a 60 x 20 m area, the
goal 80 m from the start; world 2 (Fig. 5) has three consecutive 40 x 20 m sections with
150, 0 and 75 obstacles, the goal 120 m away.

Geometry
--------
All lengths are in metres, in the world frame (x forward toward the goal, y left, z up).
An obstacle ("pole") is a solid vertical cylinder standing on the ground plane z = 0, from
z = 0 to its height. The ground is the plane z = 0 (always present). The world has
axis-aligned bounds ``[bounds_min, bounds_max]``; the vehicle is meant to stay inside them.
Named *sections* are x-intervals (with a y extent) used for reporting, each with the pole
count it was generated with (its intended count).

Preset layouts (choices, not in the paper beyond the numbers above)
------------------------------------------------------------------
- ``world1``: start (0, 0, 0) on the ground, goal (80, 0, 1.5); one section ``forest``
  x in [10, 70], y in [-10, 10] (60 x 20 m) holding 150 poles; 10 m of open ground before
  and after it. Bounds x in [-5, 85], y in [-12, 12], z in [0, 5].
- ``world2``: start (0, 0, 0), goal (120, 0, 1.5); sections ``dense`` x in [0, 40] (150
  poles), ``open`` x in [40, 80] (0 poles), ``sparse`` x in [80, 120] (75 poles), all with
  y in [-10, 10]. The sections fill the 120 m from start to goal, so the clear zones around
  start and goal are what keeps them free. Bounds x in [-5, 125], y in [-12, 12],
  z in [0, 5].

Poles have radius :data:`POLE_RADIUS_M` (0.15 m, a 30 cm trunk: a mature tree, or a
utility pole) and height :data:`POLE_HEIGHT_M` (5 m: above anything the camera sees from
the planner's 0.2-2 m altitude band; the bounds stop at the pole tops, so flying over the
forest counts as leaving the world). The generators keep every pole surface at least
``clear_radius_m`` (2 m) from the start and the goal (horizontally), and at least
``min_gap_m`` (0.5 m) from every other pole surface; the gap keeps neighbouring trunks
distinct (two touching poles would read as one obstacle) and is well below the 1.4 m mean
nearest-neighbour spacing of 150 poles in 1200 m^2, so the layout stays random.

World files
-----------
A world file is TOML (``.toml``) or JSON (``.json``, the same keys). Keys, all lengths m::

    name = "my_forest"            # optional, default "custom"
    seed = 0                      # optional: the generator seed, for the record
    pole_radius_m = 0.15          # optional: default radius of poles that give none
    pole_height_m = 5.0           # optional: default height of poles that give none
    start = [0.0, 0.0, 0.0]       # required: start point, world frame
    goal = [30.0, 0.0, 1.5]       # required: goal point, world frame

    [bounds]                      # required: axis-aligned world bounds
    x_min_m = -5.0
    x_max_m = 35.0
    y_min_m = -10.0
    y_max_m = 10.0
    z_min_m = 0.0                 # optional, default 0 (must be <= 0: the ground)
    z_max_m = 5.0

    [[sections]]                  # optional, any number; default: one "all" = bounds
    name = "forest"
    x_min_m = 5.0
    x_max_m = 25.0
    y_min_m = -10.0               # optional, default the bounds
    y_max_m = 10.0                # optional, default the bounds
    n_poles = 3                   # optional: intended count (default the actual count)

    poles = [                     # optional; radius_m and height_m optional per pole
      { x_m = 10.0, y_m = 1.0 },
      { x_m = 15.0, y_m = -2.0, radius_m = 0.3 },
      { x_m = 20.0, y_m = 0.5, radius_m = 0.1, height_m = 3.0 },
    ]

Unknown keys are refused. Loading validates the values (see :class:`World`): a pole with
radius <= 0 or height <= 0, a pole centre outside the bounds, a start or goal outside the
bounds or inside a pole are refused with one line naming the field, e.g.
``world.poles[3].radius_m: must be > 0 (got -0.1)`` or ``world.goal: inside pole 12``.
:func:`save_world` writes this format, so ``load_world(save_world(w, path))`` gives back
``w`` exactly.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import Field, FiniteFloat, ValidationError

from tubefly.config import StrictModel, check_plain, one_line
from tubefly.errors import ConfigError

POLE_RADIUS_M = 0.15
"""Default pole radius, m (assumed: a 30 cm trunk or utility pole; not in the paper)."""
POLE_HEIGHT_M = 5.0
"""Default pole height, m (assumed: above the camera's view from the 0.2-2 m band)."""
CLEAR_RADIUS_M = 2.0
"""Default horizontal clearance of every pole surface from start and goal, m (assumed)."""
MIN_GAP_M = 0.5
"""Default minimum surface-to-surface gap between generated poles, m (assumed)."""
GRID_CELL_M = 2.0
"""Cell side of the uniform grid over pole centres (:class:`WorldGeometry`), m."""

# Columns of World.poles.
POLE_X, POLE_Y, POLE_R, POLE_H = 0, 1, 2, 3


@dataclass(frozen=True)
class Section:
    """A named x-interval of the world (with a y extent), used for reporting.

    Attributes:
        name: label, e.g. ``"forest"``.
        x_min: lower x limit, m, world frame (inclusive).
        x_max: upper x limit, m, world frame (exclusive, so consecutive sections
            never count a pole twice).
        y_min: lower y limit, m, world frame (inclusive).
        y_max: upper y limit, m, world frame (inclusive).
        n_poles: the pole count the section was generated with (its intended count);
            ``None`` when unknown (a user file that does not state it).
    """

    name: str
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    n_poles: int | None = None

    @property
    def area_m2(self) -> float:
        """Area of the section, m^2."""
        return (self.x_max - self.x_min) * (self.y_max - self.y_min)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Mask of the points (x, y) (m, world frame) inside the section."""
        return (x >= self.x_min) & (x < self.x_max) & (y >= self.y_min) & (y <= self.y_max)


@dataclass(frozen=True)
class WorldGeometry:
    """The world's poles in the form the compiled kernels take, plus a uniform grid.

    Built once per world (:attr:`World.geometry`). The grid buckets pole *centres* into
    square cells of side ``grid_f[2]`` so that a query near a point visits only nearby
    poles. The arrays are passed to the ``numba`` kernels as the tuple :attr:`args`,
    in this order:

    Attributes:
        poles: (n, 4) float64, rows ``[x_m, y_m, radius_m, height_m]``, world frame.
        grid_f: (4,) float64 ``[x0_m, y0_m, cell_m, max_radius_m]``: the grid's lower
            corner, cell side, and the largest pole radius.
        grid_i: (2,) int64 ``[nx, ny]``: number of cells along x and y.
        cell_start: (nx * ny + 1,) int64: poles of cell ``c = ix * ny + iy`` are
            ``cell_items[cell_start[c]:cell_start[c + 1]]``.
        cell_items: (n,) int64 pole indices, grouped by cell.
        bounds_min: (3,) float64 lower corner of the world bounds, m.
        bounds_max: (3,) float64 upper corner of the world bounds, m.
    """

    poles: np.ndarray
    grid_f: np.ndarray
    grid_i: np.ndarray
    cell_start: np.ndarray
    cell_items: np.ndarray
    bounds_min: np.ndarray
    bounds_max: np.ndarray

    @property
    def args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(poles, grid_f, grid_i, cell_start, cell_items)`` for the kernels."""
        return (self.poles, self.grid_f, self.grid_i, self.cell_start, self.cell_items)

    @staticmethod
    def build(
        poles: np.ndarray,
        bounds_min: np.ndarray,
        bounds_max: np.ndarray,
        cell_m: float = GRID_CELL_M,
    ) -> WorldGeometry:
        """Bucket the pole centres of ``poles`` (n, 4) into a uniform grid of side ``cell_m``."""
        p = np.ascontiguousarray(poles, dtype=np.float64).copy()
        n = p.shape[0]
        if n:
            x0, y0 = float(p[:, POLE_X].min()), float(p[:, POLE_Y].min())
            nx = math.floor((p[:, POLE_X].max() - x0) / cell_m) + 1
            ny = math.floor((p[:, POLE_Y].max() - y0) / cell_m) + 1
            ix = np.floor((p[:, POLE_X] - x0) / cell_m).astype(np.int64)
            iy = np.floor((p[:, POLE_Y] - y0) / cell_m).astype(np.int64)
            cell = np.minimum(ix, nx - 1) * ny + np.minimum(iy, ny - 1)
            items = np.argsort(cell, kind="stable").astype(np.int64)
            counts = np.bincount(cell, minlength=nx * ny)
            max_r = float(p[:, POLE_R].max())
        else:
            x0 = y0 = 0.0
            nx = ny = 1
            items = np.zeros(0, dtype=np.int64)
            counts = np.zeros(1, dtype=np.int64)
            max_r = 0.0
        start = np.zeros(nx * ny + 1, dtype=np.int64)
        np.cumsum(counts, out=start[1:])
        return WorldGeometry(
            poles=p,
            grid_f=np.array([x0, y0, cell_m, max_r]),
            grid_i=np.array([nx, ny], dtype=np.int64),
            cell_start=start,
            cell_items=items,
            bounds_min=np.array(bounds_min, dtype=np.float64),
            bounds_max=np.array(bounds_max, dtype=np.float64),
        )


def _vec3(value: Any, field: str) -> np.ndarray:
    """``value`` as a finite read-only (3,) float64 array, or ConfigError naming ``field``."""
    arr = np.array(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{field}: must be 3 finite numbers (got {value!r})")
    arr.setflags(write=False)
    return arr


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:g}" for x in v) + ")"


@dataclass(frozen=True, eq=False)
class World:
    """A pole forest: poles, ground plane z = 0, bounds, start, goal, sections.

    Validated at construction; every problem raises :class:`ConfigError` with one line
    naming the field (prefix ``world``). The arrays are stored read-only.

    Attributes:
        poles: (n, 4) float64, one row per pole ``[x_m, y_m, radius_m, height_m]``: centre
            (x, y) in the world frame, radius > 0 and height > 0 of the vertical cylinder
            standing on z = 0. Centres must lie inside the bounds (x, y).
        bounds_min: (3,) lower corner ``[x, y, z]`` of the axis-aligned bounds, m, world
            frame; ``bounds_min[2] <= 0`` (the ground is inside or at the bottom).
        bounds_max: (3,) upper corner, m, world frame, strictly above ``bounds_min``.
        start: (3,) start point, m, world frame; inside the bounds, not inside a pole.
        goal: (3,) goal point, m, world frame; inside the bounds, not inside a pole.
        sections: named x-intervals for reporting (may be empty).
        name: label of the world (``"world1"``, a file's ``name``...).
        seed: seed of the generator that made it, if any.
    """

    poles: np.ndarray
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    sections: tuple[Section, ...] = ()
    name: str = "custom"
    seed: int | None = None

    def __post_init__(self) -> None:
        """Coerce the arrays to read-only float64 and validate (see the class docs)."""
        poles = np.array(self.poles, dtype=np.float64)
        if poles.size == 0:
            poles = np.zeros((0, 4))
        if poles.ndim != 2 or poles.shape[1] != 4:
            raise ConfigError(
                f"world.poles: must be an (n, 4) array [x, y, radius, height] "
                f"(got shape {poles.shape})"
            )
        poles.setflags(write=False)
        lo = _vec3(self.bounds_min, "world.bounds_min")
        hi = _vec3(self.bounds_max, "world.bounds_max")
        start = _vec3(self.start, "world.start")
        goal = _vec3(self.goal, "world.goal")
        for name, value in (
            ("poles", poles),
            ("bounds_min", lo),
            ("bounds_max", hi),
            ("start", start),
            ("goal", goal),
            ("sections", tuple(self.sections)),
        ):
            object.__setattr__(self, name, value)
        self._validate()

    def _validate(self) -> None:
        lo, hi, poles = self.bounds_min, self.bounds_max, self.poles
        for k, axis in enumerate("xyz"):
            if not hi[k] > lo[k]:
                raise ConfigError(
                    f"world.bounds.{axis}_max_m: must be > {axis}_min_m = {lo[k]:g} (got {hi[k]:g})"
                )
        if lo[2] > 0.0:
            raise ConfigError(f"world.bounds.z_min_m: must be <= 0, the ground (got {lo[2]:g})")
        for i in range(poles.shape[0]):
            x, y, r, h = poles[i]
            for col, value in (("x_m", x), ("y_m", y), ("radius_m", r), ("height_m", h)):
                if not math.isfinite(value):
                    raise ConfigError(f"world.poles[{i}].{col}: must be finite (got {value})")
            if not r > 0.0:
                raise ConfigError(f"world.poles[{i}].radius_m: must be > 0 (got {r:g})")
            if not h > 0.0:
                raise ConfigError(f"world.poles[{i}].height_m: must be > 0 (got {h:g})")
            if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]):
                raise ConfigError(
                    f"world.poles[{i}]: centre ({x:g}, {y:g}) outside the bounds "
                    f"x [{lo[0]:g}, {hi[0]:g}], y [{lo[1]:g}, {hi[1]:g}]"
                )
        for label in ("start", "goal"):
            p = getattr(self, label)
            if np.any(p < lo) or np.any(p > hi):
                raise ConfigError(
                    f"world.{label}: {_fmt(p)} outside the bounds {_fmt(lo)} - {_fmt(hi)}"
                )
            if p[2] < 0.0:
                raise ConfigError(f"world.{label}: {_fmt(p)} is below the ground (z >= 0)")
            inside = self.poles_containing(p)
            if inside.size:
                raise ConfigError(f"world.{label}: inside pole {int(inside[0])}")
        if np.array_equal(self.start, self.goal):
            raise ConfigError(f"world.goal: {_fmt(self.goal)} is the start: nothing to fly")
        for k, s in enumerate(self.sections):
            if not isinstance(s, Section):
                raise ConfigError(f"world.sections[{k}]: must be a Section (got {s!r})")
            if not (s.x_max > s.x_min and s.y_max > s.y_min):
                raise ConfigError(
                    f"world.sections[{k}]: empty interval x [{s.x_min:g}, {s.x_max:g}], "
                    f"y [{s.y_min:g}, {s.y_max:g}]"
                )
            if s.n_poles is not None and s.n_poles < 0:
                raise ConfigError(f"world.sections[{k}].n_poles: must be >= 0 (got {s.n_poles})")

    # ----------------------------------------------------------------- queries
    @property
    def n_poles(self) -> int:
        """Number of poles."""
        return int(self.poles.shape[0])

    @property
    def pole_xy(self) -> np.ndarray:
        """(n, 2) pole centres, m, world frame (view)."""
        return self.poles[:, POLE_X : POLE_Y + 1]

    @property
    def pole_radius(self) -> np.ndarray:
        """(n,) pole radii, m (view)."""
        return self.poles[:, POLE_R]

    @property
    def pole_height(self) -> np.ndarray:
        """(n,) pole heights, m (view)."""
        return self.poles[:, POLE_H]

    @property
    def goal_distance_m(self) -> float:
        """Horizontal (x-y) distance from start to goal, m (the paper's "80 m away")."""
        return float(np.hypot(*(self.goal[:2] - self.start[:2])))

    def poles_containing(self, point: np.ndarray) -> np.ndarray:
        """Indices of the poles whose solid cylinder contains ``point`` (3,), m, world."""
        p = np.asarray(point, dtype=np.float64)
        d = np.hypot(self.poles[:, POLE_X] - p[0], self.poles[:, POLE_Y] - p[1])
        mask = (d < self.poles[:, POLE_R]) & (p[2] <= self.poles[:, POLE_H])
        return np.flatnonzero(mask)

    def section_pole_counts(self) -> list[int]:
        """Actual number of pole centres inside each section (same order as sections)."""
        x, y = self.poles[:, POLE_X], self.poles[:, POLE_Y]
        return [int(np.count_nonzero(s.contains(x, y))) for s in self.sections]

    @cached_property
    def geometry(self) -> WorldGeometry:
        """Arrays and pole grid for the compiled kernels (built once, then cached)."""
        return WorldGeometry.build(self.poles, self.bounds_min, self.bounds_max)

    def summary(self) -> dict[str, Any]:
        """A JSON-ready description: pole count, sections, start, goal, bounds.

        Keys: ``name``, ``seed``, ``n_poles``, ``sections`` (list of ``name, x_min,
        x_max, y_min, y_max, area_m2, n_poles`` (actual), ``n_poles_intended``),
        ``start``, ``goal`` (m, world frame), ``goal_distance_m`` (horizontal, m),
        ``bounds`` (``x_min, x_max, y_min, y_max, z_min, z_max``, m),
        ``pole_radius_m`` and ``pole_height_m`` (``min``/``max``, m).
        """
        counts = self.section_pole_counts()
        lo, hi = self.bounds_min, self.bounds_max

        def _minmax(col: int) -> dict[str, float] | None:
            if not self.n_poles:
                return None
            return {"min": float(self.poles[:, col].min()), "max": float(self.poles[:, col].max())}

        return {
            "name": self.name,
            "seed": self.seed,
            "n_poles": self.n_poles,
            "sections": [
                {
                    "name": s.name,
                    "x_min": s.x_min,
                    "x_max": s.x_max,
                    "y_min": s.y_min,
                    "y_max": s.y_max,
                    "area_m2": s.area_m2,
                    "n_poles": c,
                    "n_poles_intended": s.n_poles,
                }
                for s, c in zip(self.sections, counts, strict=True)
            ],
            "start": [float(v) for v in self.start],
            "goal": [float(v) for v in self.goal],
            "goal_distance_m": self.goal_distance_m,
            "bounds": {
                "x_min": float(lo[0]),
                "x_max": float(hi[0]),
                "y_min": float(lo[1]),
                "y_max": float(hi[1]),
                "z_min": float(lo[2]),
                "z_max": float(hi[2]),
            },
            "pole_radius_m": _minmax(POLE_R),
            "pole_height_m": _minmax(POLE_H),
        }


# --------------------------------------------------------------------- generators
def generate_forest(
    *,
    sections: Sequence[Section],
    start: Sequence[float],
    goal: Sequence[float],
    bounds_min: Sequence[float],
    bounds_max: Sequence[float],
    rng: np.random.Generator,
    radius_m: float = POLE_RADIUS_M,
    height_m: float = POLE_HEIGHT_M,
    clear_radius_m: float = CLEAR_RADIUS_M,
    min_gap_m: float = MIN_GAP_M,
    name: str = "custom",
    seed: int | None = None,
    max_attempts_per_pole: int = 1000,
) -> World:
    """Place ``section.n_poles`` poles uniformly at random in each section.

    Rejection sampling: a candidate centre is drawn uniformly with the whole pole inside
    its section, and refused if its surface is within ``clear_radius_m`` (horizontally)
    of the start or the goal, or within ``min_gap_m`` of another pole's surface.

    Args:
        sections: where to put poles; ``n_poles`` of each is the number placed.
        start: start point (3,), m, world frame.
        goal: goal point (3,), m, world frame.
        bounds_min: lower corner of the bounds (3,), m.
        bounds_max: upper corner of the bounds (3,), m.
        rng: the random generator (seeded by the caller).
        radius_m: radius of every pole, m.
        height_m: height of every pole, m.
        clear_radius_m: horizontal clearance of pole surfaces from start and goal, m.
        min_gap_m: minimum surface-to-surface gap between poles, m (>= 0: no overlap).
        name: the world's name.
        seed: the seed, recorded in the world.
        max_attempts_per_pole: give up (ConfigError) after this many refused draws.

    Returns:
        The validated :class:`World`.
    """
    if not radius_m > 0.0:
        raise ConfigError(f"world.radius_m: must be > 0 (got {radius_m:g})")
    if min_gap_m < 0.0:
        raise ConfigError(f"world.min_gap_m: must be >= 0 (got {min_gap_m:g})")
    start_xy = np.asarray(start, dtype=np.float64)[:2]
    goal_xy = np.asarray(goal, dtype=np.float64)[:2]
    total = sum(int(s.n_poles or 0) for s in sections)
    xy = np.empty((total, 2))
    n = 0
    min_centre = 2.0 * radius_m + min_gap_m
    keep_out = clear_radius_m + radius_m
    for s in sections:
        x_lo, x_hi = s.x_min + radius_m, s.x_max - radius_m
        y_lo, y_hi = s.y_min + radius_m, s.y_max - radius_m
        if x_hi <= x_lo or y_hi <= y_lo:
            raise ConfigError(f"world.sections.{s.name}: too small for poles of {radius_m:g} m")
        for _ in range(int(s.n_poles or 0)):
            for _attempt in range(max_attempts_per_pole):
                c = np.array([rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)])
                if np.hypot(*(c - start_xy)) < keep_out or np.hypot(*(c - goal_xy)) < keep_out:
                    continue
                if n and np.min(np.hypot(*(xy[:n] - c).T)) < min_centre:
                    continue
                xy[n] = c
                n += 1
                break
            else:
                raise ConfigError(
                    f"world.sections.{s.name}.n_poles: cannot place {s.n_poles} poles "
                    f"with a {min_gap_m:g} m gap (placed {n} in all)"
                )
    poles = np.column_stack([xy, np.full(total, radius_m), np.full(total, height_m)])
    return World(
        poles=poles,
        bounds_min=np.asarray(bounds_min, dtype=np.float64),
        bounds_max=np.asarray(bounds_max, dtype=np.float64),
        start=np.asarray(start, dtype=np.float64),
        goal=np.asarray(goal, dtype=np.float64),
        sections=tuple(sections),
        name=name,
        seed=seed,
    )


def world1(
    seed: int = 0,
    *,
    n_poles: int = 150,
    radius_m: float = POLE_RADIUS_M,
    height_m: float = POLE_HEIGHT_M,
    clear_radius_m: float = CLEAR_RADIUS_M,
    min_gap_m: float = MIN_GAP_M,
) -> World:
    """World 1 of the paper (Fig. 4): 150 poles at random in a 60 x 20 m area.

    Start (0, 0, 0) on the ground, goal (80, 0, 1.5) (80 m away horizontally); section
    ``forest`` x in [10, 70] m, y in [-10, 10] m. Bounds x [-5, 85], y [-12, 12],
    z [0, 5] m. ``seed`` seeds :func:`numpy.random.default_rng`.
    """
    return generate_forest(
        sections=[Section("forest", 10.0, 70.0, -10.0, 10.0, n_poles)],
        start=(0.0, 0.0, 0.0),
        goal=(80.0, 0.0, 1.5),
        bounds_min=(-5.0, -12.0, 0.0),
        bounds_max=(85.0, 12.0, height_m),
        rng=np.random.default_rng(seed),
        radius_m=radius_m,
        height_m=height_m,
        clear_radius_m=clear_radius_m,
        min_gap_m=min_gap_m,
        name="world1",
        seed=seed,
    )


def world2(
    seed: int = 0,
    *,
    n_poles: tuple[int, int, int] = (150, 0, 75),
    radius_m: float = POLE_RADIUS_M,
    height_m: float = POLE_HEIGHT_M,
    clear_radius_m: float = CLEAR_RADIUS_M,
    min_gap_m: float = MIN_GAP_M,
) -> World:
    """World 2 of the paper (Fig. 5): three 40 x 20 m sections with 150, 0 and 75 poles.

    Start (0, 0, 0), goal (120, 0, 1.5) (120 m away); sections ``dense`` x [0, 40],
    ``open`` x [40, 80], ``sparse`` x [80, 120], all y in [-10, 10] m. Bounds
    x [-5, 125], y [-12, 12], z [0, 5] m. ``seed`` seeds :func:`numpy.random.default_rng`.
    """
    names = ("dense", "open", "sparse")
    sections = [
        Section(nm, 40.0 * k, 40.0 * (k + 1), -10.0, 10.0, int(n_poles[k]))
        for k, nm in enumerate(names)
    ]
    return generate_forest(
        sections=sections,
        start=(0.0, 0.0, 0.0),
        goal=(120.0, 0.0, 1.5),
        bounds_min=(-5.0, -12.0, 0.0),
        bounds_max=(125.0, 12.0, height_m),
        rng=np.random.default_rng(seed),
        radius_m=radius_m,
        height_m=height_m,
        clear_radius_m=clear_radius_m,
        min_gap_m=min_gap_m,
        name="world2",
        seed=seed,
    )


PRESETS: dict[str, Callable[..., World]] = {"world1": world1, "world2": world2}
"""The built-in worlds by name; each is called as ``PRESETS[name](seed)``."""


def preset(name: str, seed: int = 0, **options: Any) -> World:
    """The built-in world ``name`` (``"world1"`` or ``"world2"``) for ``seed``.

    ``options`` go to the generator (e.g. ``n_poles``).
    """
    try:
        generator = PRESETS[name]
    except KeyError:
        raise ConfigError(
            f"world: unknown preset {name!r} (expected one of {', '.join(PRESETS)})"
        ) from None
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < 2**63:
        raise ConfigError(f"world.seed: must be an integer in [0, 2^63) (got {seed!r})")
    return generator(seed, **options)


# --------------------------------------------------------------------- world files
class PoleSpec(StrictModel):
    """One pole of a world file (lengths m, world frame)."""

    x_m: FiniteFloat
    y_m: FiniteFloat
    radius_m: FiniteFloat | None = None
    height_m: FiniteFloat | None = None


class BoundsSpec(StrictModel):
    """The ``[bounds]`` table of a world file (m, world frame)."""

    x_min_m: FiniteFloat
    x_max_m: FiniteFloat
    y_min_m: FiniteFloat
    y_max_m: FiniteFloat
    z_min_m: FiniteFloat = 0.0
    z_max_m: FiniteFloat


class SectionSpec(StrictModel):
    """One ``[[sections]]`` entry of a world file (m, world frame)."""

    name: Annotated[str, Field(max_length=200)]
    x_min_m: FiniteFloat
    x_max_m: FiniteFloat
    y_min_m: FiniteFloat | None = None
    y_max_m: FiniteFloat | None = None
    n_poles: Annotated[int, Field(ge=0, le=1_000_000)] | None = None


class WorldFile(StrictModel):
    """The top level of a world file (see the module docstring for the format)."""

    name: Annotated[str, Field(max_length=200)] = "custom"
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] | None = None
    pole_radius_m: FiniteFloat = POLE_RADIUS_M
    pole_height_m: FiniteFloat = POLE_HEIGHT_M
    start: tuple[FiniteFloat, FiniteFloat, FiniteFloat]
    goal: tuple[FiniteFloat, FiniteFloat, FiniteFloat]
    bounds: BoundsSpec
    sections: Annotated[list[SectionSpec], Field(max_length=1000)] = Field(default_factory=list)
    poles: Annotated[list[PoleSpec], Field(max_length=100_000)] = Field(default_factory=list)


_INDEX = re.compile(r"\.(\d+)(?=[.\[]|$)")


def _validation_line(err: ValidationError) -> str:
    """One line for a world-file validation error, list indices written ``[i]``."""
    line = one_line(err, "world")
    field, sep, rest = line.partition(": ")
    return _INDEX.sub(r"[\1]", field) + sep + rest


def world_from_dict(data: dict[str, Any], *, strict: bool = False) -> World:
    """Build and validate a :class:`World` from a world-file table (see module docs).

    ``strict``: the table was read from a file (plain data, nothing coerced; see
    :func:`tubefly.config.validated`).
    """
    try:
        if strict:
            check_plain(data, "world")
            spec = WorldFile.model_validate_json(json.dumps(data), strict=True)
        else:
            spec = WorldFile.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_validation_line(err)) from None
    b = spec.bounds
    poles = np.array(
        [
            [
                p.x_m,
                p.y_m,
                spec.pole_radius_m if p.radius_m is None else p.radius_m,
                spec.pole_height_m if p.height_m is None else p.height_m,
            ]
            for p in spec.poles
        ],
        dtype=np.float64,
    ).reshape(-1, 4)
    if spec.sections:
        sections = tuple(
            Section(
                s.name,
                s.x_min_m,
                s.x_max_m,
                b.y_min_m if s.y_min_m is None else s.y_min_m,
                b.y_max_m if s.y_max_m is None else s.y_max_m,
                s.n_poles,
            )
            for s in spec.sections
        )
    else:
        sections = (Section("all", b.x_min_m, b.x_max_m, b.y_min_m, b.y_max_m, None),)
    return World(
        poles=poles,
        bounds_min=np.array([b.x_min_m, b.y_min_m, b.z_min_m]),
        bounds_max=np.array([b.x_max_m, b.y_max_m, b.z_max_m]),
        start=np.array(spec.start),
        goal=np.array(spec.goal),
        sections=sections,
        name=spec.name,
        seed=spec.seed,
    )


def world_to_dict(world: World) -> dict[str, Any]:
    """The world-file table of ``world`` (inverse of :func:`world_from_dict`)."""
    lo, hi = world.bounds_min, world.bounds_max
    out: dict[str, Any] = {"name": world.name}
    if world.seed is not None:
        out["seed"] = int(world.seed)
    out["start"] = [float(v) for v in world.start]
    out["goal"] = [float(v) for v in world.goal]
    out["bounds"] = {
        "x_min_m": float(lo[0]),
        "x_max_m": float(hi[0]),
        "y_min_m": float(lo[1]),
        "y_max_m": float(hi[1]),
        "z_min_m": float(lo[2]),
        "z_max_m": float(hi[2]),
    }
    sections = []
    for s in world.sections:
        entry: dict[str, Any] = {
            "name": s.name,
            "x_min_m": float(s.x_min),
            "x_max_m": float(s.x_max),
            "y_min_m": float(s.y_min),
            "y_max_m": float(s.y_max),
        }
        if s.n_poles is not None:
            entry["n_poles"] = int(s.n_poles)
        sections.append(entry)
    out["sections"] = sections
    out["poles"] = [
        {"x_m": float(x), "y_m": float(y), "radius_m": float(r), "height_m": float(h)}
        for x, y, r, h in world.poles
    ]
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _to_toml(data: dict[str, Any]) -> str:
    """TOML text of a world-file table (the small subset the format needs)."""
    lines = ["# tubefly world file: lengths in m, world frame (x to the goal, y left, z up)"]
    for key in ("name", "seed", "start", "goal"):
        if key in data:
            lines.append(f"{key} = {_toml_value(data[key])}")
    lines.append("poles = [")
    lines += [f"  {_toml_value(p)}," for p in data["poles"]]
    lines.append("]")
    lines += ["", "[bounds]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in data["bounds"].items()]
    for s in data["sections"]:
        lines += ["", "[[sections]]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in s.items()]
    return "\n".join(lines) + "\n"


def save_world(world: World, path: str | Path) -> Path:
    """Write ``world`` to ``path`` as TOML (``.toml``) or JSON (``.json``); return the path."""
    path = Path(path)
    data = world_to_dict(world)
    if path.suffix.lower() == ".json":
        path.write_text(json.dumps(data, indent=1) + "\n")
    elif path.suffix.lower() == ".toml":
        path.write_text(_to_toml(data))
    else:
        raise ConfigError(f"world file: {path.name}: suffix must be .toml or .json")
    return path


MAX_WORLD_FILE_BYTES = 16 * 1024 * 1024
"""Largest world file read."""


def read_world_text(path: str | Path) -> str:
    """The text of a world file: a regular UTF-8 file of at most 16 MB (ConfigError else)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise ConfigError(f"world file: {path.name[:80]}: suffix must be .toml or .json")
    try:
        if not path.is_file():
            what = "is a folder" if path.is_dir() else "is not a regular file"
            if not path.exists():
                what = "no such file"
            raise ConfigError(f"world file: {path.name[:80]}: {what}")
        if path.stat().st_size > MAX_WORLD_FILE_BYTES:
            raise ConfigError(
                f"world file: {path.name[:80]}: larger than {MAX_WORLD_FILE_BYTES} bytes"
            )
        raw = path.read_bytes()
    except OSError as err:
        raise ConfigError(f"world file: {path.name[:80]}: {err.strerror or err}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"world file: {path.name[:80]}: not UTF-8 text (byte {err.start}: {err.reason})"
        ) from None


def world_from_text(text: str, suffix: str, name: str = "world") -> World:
    """Parse and validate a world file's text (``suffix`` ``.toml`` or ``.json``)."""
    suffix = suffix.lower()
    if suffix not in (".toml", ".json"):
        raise ConfigError(f"world file: {name}: suffix must be .toml or .json")
    try:
        data = tomllib.loads(text) if suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        msg = str(err).splitlines()[0]
        raise ConfigError(f"world file: {name}: not valid {suffix[1:].upper()}: {msg}") from None
    except RecursionError:
        raise ConfigError(f"world file: {name}: nested too deeply") from None
    if not isinstance(data, dict):
        raise ConfigError(f"world file: {name}: must hold a table of keys")
    return world_from_dict(data, strict=True)


def load_world(path: str | Path) -> World:
    """Read and validate a world file (TOML or JSON by suffix; see the module docs)."""
    path = Path(path)
    return world_from_text(read_world_text(path), path.suffix, path.name[:80])


def resolve_world(scenario: str, seed: int, **options: Any) -> World:
    """The preset named ``scenario`` or the world file at that path.

    A preset gets ``seed`` and the generator ``options``; a file takes no options.
    """
    if scenario in PRESETS:
        return preset(scenario, seed, **options)
    if options:
        raise ConfigError(f"world.{next(iter(options))}: applies to presets only")
    path = Path(scenario)
    if path.suffix.lower() in (".toml", ".json") or path.exists():
        return load_world(path)
    raise ConfigError(
        f"world: unknown scenario {scenario!r} (expected {', '.join(PRESETS)} "
        "or a .toml / .json world file)"
    )
