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
    return pole_world(poles)


def pole_world(poles: np.ndarray) -> World:
    """The poles ((n, 4) rows x, y, radius, height, m) in a box round the origin."""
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
    # beside the camera nothing is taken as seen (no view held it) ...
    beside = np.array([[0.0, 0.3, 1.5]])
    assert not m.observed(beside, **kw).any()
    assert not m.observed(beside, **kw, margin_m=0.3).any()
    # ... unless it lies in a disc known free: a path's start, the take-off clearing
    assert m.observed(beside, **kw, margin_m=0.3, known=np.array([[0.0, 0.0, 0.61]])).all()
    assert not m.observed(beside, **kw, margin_m=0.3, known=np.array([[0.0, 0.0, 0.59]])).any()
    m.clearing = (0.0, 0.0, 0.61)
    assert m.observed(beside, **kw, margin_m=0.3).all()


def test_a_disc_near_the_camera_is_observed_by_the_views_together() -> None:
    """1 m ahead, a disc of 0.6 m spans 62 degrees: no single 60-degree view holds it.
    Three views from the same place (a scan in place: yaw 0 and +-0.8 rad) together
    saw it free; not with a thin pole (0.1 m) standing in it where the straight view
    does not look, and not with the straight view alone."""
    cam = DepthCamera()
    p = np.array([0.0, 0.0, 1.5])
    q = np.array([[1.0, 0.0, 1.5]])
    kw = {"half_fov_rad": math.radians(30.0), "range_m": 6.0, "near_m": 0.0, "margin_m": 0.6}

    def scan(world: World, yaws: list[float]) -> PlannerMap:
        m = PlannerMap()
        for k, yaw in enumerate(yaws):
            add_frame(
                m, cam, world, 0.1 * k, p, np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
            )
        return m

    empty = wall_world(50.0)
    assert scan(empty, [0.0, 0.8, -0.8]).observed(q, **kw).all()
    assert not scan(empty, [0.0]).observed(q, **kw).any()
    # in the disc, 36 degrees off the straight view (outside it), in the +0.8 rad one
    pole = np.array([[0.7, 0.5, 0.05, 5.0]])
    thin = World(
        poles=np.vstack([empty.poles, pole]),
        bounds_min=empty.bounds_min,
        bounds_max=empty.bounds_max,
        start=empty.start,
        goal=empty.goal,
    )
    assert not scan(thin, [0.0, 0.8, -0.8]).observed(q, **kw).any()


def test_the_sky_without_returns_is_free_to_the_range_only() -> None:
    cam = DepthCamera()
    world = wall_world(50.0)  # nothing within range
    m = PlannerMap()
    add_frame(m, cam, world, 0.0, np.array([0.0, 0.0, 1.5]))
    kw = {"half_fov_rad": math.radians(30.0), "range_m": 6.0, "near_m": 0.5}
    assert m.observed(np.array([[5.0, 0.0, 1.5]]), **kw, margin_m=0.5).all()
    assert not m.observed(np.array([[5.8, 0.0, 1.5]]), **kw, margin_m=0.5).any()


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])


def test_noise_in_front_of_a_surface_is_forgotten_once_a_later_view_sees_through_it() -> None:
    """A point kept from a far, noisy return lies in front of the surface it came from;
    a later ray that passes it and meets the surface behind shows it was noise."""
    cam = DepthCamera()
    world = wall_world(5.0)
    m = PlannerMap(chunk_period_s=0.0, clear_margin_m=0.1, clear_noise_k_per_m=1.5e-3)
    p0 = np.array([0.0, 0.0, 1.5])
    frame = cam.render(world, p0, LEVEL, p0, LEVEL, None, stamp=0.0)
    R, _ = cam.optical_pose(p0, LEVEL)
    rays = frame.points_world - p0
    noisy = frame.points_world - 0.25 * rays / np.linalg.norm(rays, axis=1)[:, None]
    view = DepthView(0.0, frame.depth, R, frame.origin_world, cam.focal_px, 6.0)
    m.add(0.0, noisy, p0, 0.0, view=view)
    surface = frame.points_world
    assert np.median(m.distance(surface, 1.0)) > 0.2  # the wall looks 0.25 m fatter
    p1 = np.array([1.5, 0.3, 1.5])
    for k in range(3):
        add_frame(m, cam, world, 0.1 * (k + 1), p1)
    # within the closer views, what is kept lies on the surface (but for the cusps where
    # two poles meet, within the clearing's margin), and the surface they saw is kept
    pts = m.points()
    poles = world.poles
    gap = np.hypot(pts[:, None, 0] - poles[:, 0], pts[:, None, 1] - poles[:, 1]) - poles[:, 2]
    off_surface = np.min(np.abs(gap), axis=1)
    within = (np.abs(pts[:, 1] - 0.3) < 1.5) & (np.abs(pts[:, 2] - 1.5) < 1.0)
    assert within.sum() > 1000 and m.n_cleared > 1000
    assert off_surface[within].max() < 0.15
    assert np.mean(off_surface[within] < 1e-6) > 0.95
    held = (np.abs(surface[:, 1] - 0.3) < 1.5) & (np.abs(surface[:, 2] - 1.5) < 1.0)
    np.testing.assert_array_less(m.distance(surface[held], 1.0), m.voxel_m * math.sqrt(3.0))


def test_a_surface_is_never_seen_through_from_any_pose() -> None:
    """Noise-free views of thin poles from poses all round: no kept point is forgotten
    (some ray of each point's pixel window meets the pole at or before it)."""
    rng = np.random.default_rng(3)
    xy = rng.uniform([2.0, -4.0], [9.0, 4.0], size=(25, 2))
    poles = np.column_stack([xy, rng.uniform(0.05, 0.4, 25), np.full(25, 5.0)])
    world = pole_world(poles)
    cam = DepthCamera()
    m = PlannerMap(chunk_period_s=0.0, clear_margin_m=0.1, clear_noise_k_per_m=1.5e-3)
    kept = []
    for k in range(40):
        p = np.array([rng.uniform(-1.0, 1.5), rng.uniform(-3.0, 3.0), rng.uniform(1.0, 2.0)])
        kept.append(add_frame(m, cam, world, 0.1 * k, p, yaw_quat(rng.uniform(-0.8, 0.8))))
    assert m.n_cleared == 0
    every = np.concatenate(kept)
    np.testing.assert_array_less(m.distance(every, 1.0), m.voxel_m * math.sqrt(3.0))


def test_points_near_are_exactly_the_kept_points_within_the_radius() -> None:
    """Chunks skipped by their box lose no point: the same set as filtering them all."""
    cam = DepthCamera()
    rng = np.random.default_rng(3)
    xy = np.column_stack([rng.uniform(1.0, 12.0, 60), rng.uniform(-8.0, 8.0, 60)])
    poles = np.column_stack([xy, np.full(60, 0.15), np.full(60, 5.0)])
    world = pole_world(poles)
    m = PlannerMap(chunk_period_s=0.05)
    for k in range(12):  # turning on the spot: chunks all round
        yaw = 0.5 * k
        q = np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])
        add_frame(m, cam, world, 0.1 * k, np.array([0.0, 0.0, 1.5]), q)
    pts = m.points()
    for centre, radius in (((0.0, 0.0), 3.0), ((4.0, 2.0), 2.5), ((30.0, 0.0), 4.0)):
        c = np.array([centre[0], centre[1], 1.5])
        inside = pts[np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1]) <= radius]
        near = m.points_near(c, radius)
        assert len(near) == len(inside)
        np.testing.assert_array_equal(np.unique(near, axis=0), np.unique(inside, axis=0))
    assert len(m.points_near(np.array([30.0, 0.0, 1.5]), 4.0)) == 0
