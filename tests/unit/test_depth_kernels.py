"""Facts about the depth camera's ray cast: skipping poles by the image columns and rows
their boxes project to changes no ray's return, to the bit (against every ray tried on
every pole)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from tubefly.rotation import quat_from_yaw
from tubefly.sensing.depth import DepthCamera, DepthCameraConfig, _ray_pole
from tubefly.world.forest import World, world1


@njit
def brute_force_cast(poles, rays_c, t_max, R_wc, origin, cos_axis, min_range_m):
    """Every ray against the ground and every pole, in index order (the reference)."""
    n = rays_c.shape[0]
    t_out = np.empty(n)
    hit_out = np.empty(n, dtype=np.int64)
    ox, oy, oz = origin[0], origin[1], origin[2]
    for p in range(n):
        rx, ry, rz = rays_c[p, 0], rays_c[p, 1], rays_c[p, 2]
        dx = R_wc[0, 0] * rx + R_wc[0, 1] * ry + R_wc[0, 2] * rz
        dy = R_wc[1, 0] * rx + R_wc[1, 1] * ry + R_wc[1, 2] * rz
        dz = R_wc[2, 0] * rx + R_wc[2, 1] * ry + R_wc[2, 2] * rz
        best = t_max[p]
        hit = -2
        if dz < 0.0 and oz >= 0.0 and -oz / dz < best:
            best = -oz / dz
            hit = -1
        for j in range(poles.shape[0]):
            t = _ray_pole(ox, oy, oz, dx, dy, dz, poles[j])
            if t < best:
                best = t
                hit = j
        if hit == -2 or best * cos_axis[p] < min_range_m:
            t_out[p] = math.nan
            hit_out[p] = -2
        else:
            t_out[p] = best
            hit_out[p] = hit
    return t_out, hit_out


def random_attitude(rng: np.random.Generator, tilt: float) -> np.ndarray:
    """A random heading composed with a random tilt of about ``tilt`` rad, [w, x, y, z]."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.normal() * tilt
    qt = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
    w0, x0, y0, z0 = quat_from_yaw(rng.uniform(-math.pi, math.pi))
    w1, x1, y1, z1 = qt
    return np.array(
        [
            w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
            w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
            w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
            w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
        ]
    )


def dense_world(rng: np.random.Generator) -> World:
    """Poles of mixed radii and heights, packed tight, some low enough to fly over."""
    n = 400
    poles = np.column_stack(
        [
            rng.uniform(0.0, 20.0, n),
            rng.uniform(-6.0, 6.0, n),
            rng.uniform(0.05, 0.5, n),
            rng.uniform(0.3, 6.0, n),
        ]
    )
    for keep_clear in ((0.0, 0.0), (20.0, 0.0)):  # the start and the goal
        poles = poles[np.hypot(poles[:, 0] - keep_clear[0], poles[:, 1] - keep_clear[1]) > 0.6]
    return World(
        poles=poles,
        bounds_min=np.array([0.0, -6.0, 0.0]),
        bounds_max=np.array([20.0, 6.0, 6.0]),
        start=np.zeros(3),
        goal=np.array([20.0, 0.0, 1.5]),
    )


CAMERAS = [
    DepthCameraConfig(),
    DepthCameraConfig(
        width_px=97,
        height_px=31,
        hfov_deg=100.0,
        max_range_m=9.0,
        offset_body_m=(0.1, -0.05, 0.08),
        mount_quat=(0.9961947, 0.0, 0.0871557, 0.0),
    ),
]


@pytest.mark.parametrize("config", CAMERAS)
@pytest.mark.parametrize("which", ["world1", "dense"])
def test_cast_is_every_ray_against_every_pole(config: DepthCameraConfig, which: str) -> None:
    rng = np.random.default_rng(len(which) + config.width_px)
    world = world1(2) if which == "world1" else dense_world(rng)
    cam = DepthCamera(config)
    lo, hi = world.bounds_min, world.bounds_max
    for k in range(60):
        p = np.array([rng.uniform(lo[0], hi[0]), rng.uniform(lo[1], hi[1]), rng.uniform(-0.2, 6.5)])
        q = random_attitude(rng, 1.2 if k % 3 == 0 else 0.3)
        t, hit = cam._cast_ranges(world, p, q)
        R_wc, origin = cam.optical_pose(p, q)
        t_ref, hit_ref = brute_force_cast(
            world.geometry.poles, cam.rays_optical, cam.t_max, R_wc, origin, cam.cos_axis,
            config.min_range_m,
        )  # fmt: skip
        np.testing.assert_array_equal(t, t_ref)
        np.testing.assert_array_equal(hit, hit_ref)
