"""Synthetic planner flights for tests and benchmarks.

A pole cloud from a level pinhole camera, random world-1-like forests, and the planner
fed from its own reference pose.

Independent of :mod:`tubefly.sensing.depth` (the flight software's camera), so a test of
the planner does not depend on the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tubefly.planning.config import PlannerStatus, PlanReport
from tubefly.planning.map import DepthView
from tubefly.planning.rtip import RtipPlanner
from tubefly.rotation import quat_from_yaw
from tubefly.types import Reference, State


def _est_from_reference(ref: Reference) -> State:
    """A perfect state estimate at the reference (benchmarks and tests)."""
    return State(ref.position, ref.velocity, quat_from_yaw(ref.yaw), np.zeros(3))


def synthetic_pole_cloud(
    origin_m: np.ndarray,
    yaw_rad: float,
    poles_xyr: np.ndarray,
    *,
    width_px: int = 64,
    height_px: int = 48,
    hfov_deg: float = 60.0,
    max_range_m: float = 6.0,
    ground: bool = True,
) -> np.ndarray:
    """A noise-free depth-camera cloud of infinite vertical poles (and the ground), m, W.

    For tests and benchmarks, independent of :mod:`tubefly.sensing.depth`: a level
    pinhole camera at ``origin_m`` ((3,) m, W) with heading ``yaw_rad`` (rad), square
    pixels, ``hfov_deg`` across ``width_px``; each ray returns its first hit on a pole
    (``poles_xyr``: (n, 3) centre x, y and radius, m) or on the ground z = 0, if its
    z-depth is within ``max_range_m``. Returns (m, 3) points in row-major pixel order.
    """
    o = np.asarray(origin_m, dtype=float)
    f = 0.5 * width_px / math.tan(0.5 * math.radians(hfov_deg))
    u = (np.arange(width_px) + 0.5 - 0.5 * width_px) / f
    v = (np.arange(height_px) + 0.5 - 0.5 * height_px) / f
    U, V = np.meshgrid(u, v)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    # rays with unit forward component: the ray parameter is the z-depth
    dx = c + s * U.ravel()
    dy = s - c * U.ravel()
    dz = -V.ravel()
    depth = np.full(dx.shape, np.inf)
    if ground and o[2] > 0.0:
        down = dz < 0.0
        depth[down] = -o[2] / dz[down]
    poles = np.asarray(poles_xyr, dtype=float).reshape(-1, 3)
    if len(poles):
        rel = poles[:, :2] - o[:2]
        near = (
            np.hypot(rel[:, 0], rel[:, 1]) - poles[:, 2]
            < max_range_m / math.cos(0.5 * math.radians(hfov_deg)) + 1.0
        )
        ahead = rel @ np.array([c, s]) > -poles[:, 2]
        for px, py, r in poles[near & ahead]:
            fx, fy = o[0] - px, o[1] - py
            a = dx * dx + dy * dy
            hb = fx * dx + fy * dy
            cc = fx * fx + fy * fy - r * r
            disc = hb * hb - a * cc
            hit = (disc >= 0.0) & (hb < 0.0)
            t = np.where(hit, (-hb - np.sqrt(np.maximum(disc, 0.0))) / a, np.inf)
            np.minimum(depth, t, out=depth)
    ok = depth <= max_range_m
    return o + np.stack([dx[ok], dy[ok], dz[ok]], axis=1) * depth[ok, None]


def synthetic_view(
    origin_m: np.ndarray,
    yaw_rad: float,
    poles_xyr: np.ndarray,
    *,
    width_px: int = 64,
    height_px: int = 48,
    hfov_deg: float = 60.0,
    max_range_m: float = 6.0,
    stamp_s: float = 0.0,
) -> tuple[np.ndarray, DepthView]:
    """The cloud of :func:`synthetic_pole_cloud` and its depth image as a view.

    The camera's optical frame (x right, y down, z forward) in W for heading ``yaw_rad``
    has columns ``(sin yaw, -cos yaw, 0)``, ``(0, 0, -1)`` and ``(cos yaw, sin yaw, 0)``;
    the z-depth of a pixel is its ray parameter (unit forward component). Pixels without
    a return within ``max_range_m`` are NaN.
    """
    o = np.asarray(origin_m, dtype=float)
    points = synthetic_pole_cloud(
        o, yaw_rad, poles_xyr, width_px=width_px, height_px=height_px, hfov_deg=hfov_deg,
        max_range_m=max_range_m,
    )  # fmt: skip
    f = 0.5 * width_px / math.tan(0.5 * math.radians(hfov_deg))
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    R = np.array([[s, 0.0, c], [-c, 0.0, s], [0.0, -1.0, 0.0]])
    # z-depth of each return: its offset along the optical axis
    depth = np.full(width_px * height_px, np.nan)
    rel = (points - o) @ R  # optical coordinates of each return, row-major pixel order
    u = np.floor(f * rel[:, 0] / rel[:, 2] + 0.5 * width_px).astype(np.int64)
    v = np.floor(f * rel[:, 1] / rel[:, 2] + 0.5 * height_px).astype(np.int64)
    ok = (u >= 0) & (u < width_px) & (v >= 0) & (v < height_px)
    depth[v[ok] * width_px + u[ok]] = rel[ok, 2]
    view = DepthView(stamp_s, depth.reshape(height_px, width_px), R, o.copy(), f, max_range_m)
    return points, view


def random_forest(
    rng: np.random.Generator,
    *,
    n_poles: int = 150,
    x_range_m: tuple[float, float] = (10.0, 70.0),
    y_range_m: tuple[float, float] = (-10.0, 10.0),
    radius_m: float = 0.15,
    min_gap_m: float = 0.5,
) -> np.ndarray:
    """Random poles ((n, 3): x, y, radius, m) like the paper's world 1 (tests, benchmarks)."""
    poles: list[tuple[float, float]] = []
    while len(poles) < n_poles:
        x, y = rng.uniform(*x_range_m), rng.uniform(*y_range_m)
        if all(math.hypot(x - a, y - b) >= 2 * radius_m + min_gap_m for a, b in poles):
            poles.append((x, y))
    return np.column_stack([np.array(poles), np.full(len(poles), radius_m)])


@dataclass(frozen=True)
class SyntheticFlight:
    """What :func:`fly_synthetic` records.

    Attributes:
        reports: one :class:`PlanReport` per cloud.
        t: (m,) control times, s.
        position: (m, 3) reference position, m, W.
        velocity: (m, 3) reference velocity, m/s, W.
        acceleration: (m, 3) reference acceleration, m/s^2, W.
        yaw: (m,) reference yaw, rad.
    """

    reports: list[PlanReport]
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: np.ndarray


def fly_synthetic(
    planner: RtipPlanner,
    poles_xyr: np.ndarray,
    *,
    duration_s: float,
    buffer_m: float,
    camera_hz: float = 60.0,
    control_hz: float = 0.0,
    t0_s: float = 0.0,
    force_replan: bool = False,
    layer_can_thin: bool = False,
) -> SyntheticFlight:
    """Feed the planner clouds seen from its own reference pose (perfect tracking).

    Each frame the synthetic camera (:func:`synthetic_pole_cloud`) looks from the
    reference position along the reference yaw; the estimate is the reference. With
    ``control_hz`` > 0 the reference is also sampled at that rate between frames, as a
    controller would (``control_hz`` a multiple of ``camera_hz``). Stops at
    ``duration_s`` (s) or when the goal is reached. ``layer_can_thin`` is passed to every
    cycle (:meth:`~tubefly.planning.rtip.RtipPlanner.on_cloud`). For tests and benchmarks.
    """
    reports = []
    ts: list[float] = []
    refs: list[Reference] = []
    sub = max(round(control_hz / camera_hz), 1) if control_hz > 0 else 0
    n = round(duration_s * camera_hz)
    for k in range(n + 1):
        t = t0_s + k / camera_hz
        ref = planner.reference(t)
        cloud, view = synthetic_view(ref.position, ref.yaw, poles_xyr, stamp_s=t)
        rep = planner.on_cloud(
            t,
            cloud,
            _est_from_reference(ref),
            buffer_m,
            view=view,
            force_replan=force_replan,
            layer_can_thin=layer_can_thin,
        )
        reports.append(rep)
        for i in range(sub):
            tc = t + i / (sub * camera_hz)
            ts.append(tc)
            refs.append(planner.reference(tc))
        if rep.status == PlannerStatus.GOAL_REACHED:
            break

    def stack(name: str) -> np.ndarray:
        if not refs:
            return np.zeros((0, 3))
        return np.array([getattr(r, name) for r in refs]).reshape(len(refs), -1)

    return SyntheticFlight(
        reports,
        np.array(ts),
        stack("position"),
        stack("velocity"),
        stack("acceleration"),
        stack("yaw").reshape(-1),
    )
