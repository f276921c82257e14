"""Facts about the planner's persistent map: what it keeps, what it forgets, and what it
counts as observed free (ray casting through the depth images)."""

from __future__ import annotations

import math

import numpy as np

from tubefly.planning.map import DepthView, PlannerMap
from tubefly.planning.memory import brute_force_distance
from tubefly.sensing.depth import DepthCamera
from tubefly.world.forest import World

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def wall_world(x_wall: float) -> World:
    """A row of touching poles across y in [-4, 4] at x = x_wall (a wall to see)."""
    ys = np.arange(-4.0, 4.01, 0.3)
    poles = np.column_stack(
        [np.full(len(ys), x_wall), ys, np.full(len(ys), 0.15), np.full(len(ys), 5.0)]
    )
    return World(
        poles=poles,
        bounds_min=np.array([-10.0, -10.0, 0.0]),
        bounds_max=np.array([60.0, 10.0, 5.0]),
        start=np.zeros(3),
        goal=np.array([15.0, 0.0, 1.5]),
    )


def add_frame(
    m: PlannerMap, cam: DepthCamera, world: World, t: float, p: np.ndarray, q: np.ndarray = LEVEL
) -> np.ndarray:
    """One noise-free frame from pose (p, q) into the map; returns its points."""
    frame = cam.render(world, p, q, p, q, None, stamp=t)
    R, _ = cam.optical_pose(p, q)
    view = DepthView(t, frame.depth, R, frame.origin_world, cam.focal_px, cam.config.max_range_m)
    yaw = 2.0 * math.atan2(q[3], q[0])
    m.add(t, frame.points_world, p, yaw, view=view)
    return frame.points_world


def test_every_point_seen_is_kept_not_only_the_last_clouds() -> None:
    cam = DepthCamera()
    world = wall_world(5.0)
    m = PlannerMap(chunk_period_s=0.05)
    first = add_frame(m, cam, world, 0.0, np.array([0.0, 0.0, 1.5]))
    # then 40 frames looking away (empty): R-TIP's 4-cloud memory would have forgotten
    away = np.array([0.0, 0.0, 0.0, 1.0])  # yaw pi
    for k in range(40):
        add_frame(m, cam, world, 0.1 * (k + 1), np.array([0.0, 0.0, 1.5]), away)
    q = first[::37]
    np.testing.assert_allclose(m.distance(q, 1.0), 0.0, atol=m.voxel_m * math.sqrt(3.0))
    # one kept point per voxel: the map's distance is the brute-force one within a voxel
    probe = np.array([[4.0, 0.3, 1.5], [3.0, -2.0, 1.0]])
    exact = brute_force_distance(probe, [first], k=1)
    assert np.all(np.abs(m.distance(probe, 5.0) - exact) <= m.voxel_m * math.sqrt(3.0))


def test_points_far_behind_are_forgotten() -> None:
    cam = DepthCamera()
    world = wall_world(5.0)
    m = PlannerMap(chunk_period_s=0.0, keep_radius_m=8.0)
    add_frame(m, cam, world, 0.0, np.array([0.0, 0.0, 1.5]))
    assert len(m.points()) > 100
    # the camera moves 20 m away (seeing only the ground there): the wall is forgotten
    # (far chunks go when chunks are next combined, every few seals)
    for k in range(4):
        add_frame(
            m, cam, world, 1.0 + k, np.array([-15.0, 0.0, 1.5]), np.array([0.0, 0.0, 0.0, 1.0])
        )
    assert len(m.points()) > 0 and (m.points()[:, 0] < -5.0).all()


def test_space_in_front_of_a_wall_is_observed_behind_it_is_not() -> None:
    cam = DepthCamera()
    world = wall_world(5.0)
    m = PlannerMap()
    add_frame(m, cam, world, 0.0, np.array([0.0, 0.0, 1.5]))
    kw = {"half_fov_rad": math.radians(30.0), "range_m": 6.0, "near_m": 0.5}
    front = np.array([[3.0, 0.0, 1.5], [4.0, 0.5, 1.5]])
    behind = np.array([[5.8, 0.0, 1.5], [5.5, 0.5, 1.5]])
    outside = np.array([[3.0, 3.0, 1.5], [-2.0, 0.0, 1.5]])  # beyond the 30 deg, behind
    assert m.observed(front, **kw, margin_m=0.3).all()
    assert not m.observed(behind, **kw, margin_m=0.3).any()
    assert not m.observed(outside, **kw, margin_m=0.3).any()
    # a margin is a disc seen free: close to the wall, a wide margin reaches behind it
    assert m.observed(np.array([[4.3, 0.0, 1.5]]), **kw, margin_m=0.2).all()
    assert not m.observed(np.array([[4.3, 0.0, 1.5]]), **kw, margin_m=0.8).any()
    # the vehicle's own surroundings count as observed
    assert m.observed(np.array([[0.0, 0.3, 1.5]]), **kw).all()


def test_the_sky_without_returns_is_free_to_the_range_only() -> None:
    cam = DepthCamera()
    world = wall_world(50.0)  # nothing within range
    m = PlannerMap()
    add_frame(m, cam, world, 0.0, np.array([0.0, 0.0, 1.5]))
    kw = {"half_fov_rad": math.radians(30.0), "range_m": 6.0, "near_m": 0.5}
    assert m.observed(np.array([[5.0, 0.0, 1.5]]), **kw, margin_m=0.5).all()
    assert not m.observed(np.array([[5.8, 0.0, 1.5]]), **kw, margin_m=0.5).any()
