"""Facts about the R-TIP planner: its steps, its collision check, and flights on
synthetic point clouds (poles as a depth camera sees them)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tubefly.bench.planner import bench_planner
from tubefly.bench.synthetic import fly_synthetic, random_forest, synthetic_pole_cloud
from tubefly.config import validated
from tubefly.errors import ConfigError
from tubefly.planning.candidates import (
    direction_costs,
    direction_speeds,
    goal_candidate,
    sample_directions,
)
from tubefly.planning.check import check_primitives
from tubefly.planning.config import VFOV_64X48_DEG, PlannerConfig, PlannerStatus
from tubefly.planning.memory import CloudMemory, brute_force_distance
from tubefly.planning.primitives import (
    Primitive,
    stopping_distance_along,
    velocity_change_segments,
)
from tubefly.planning.rtip import RtipPlanner
from tubefly.planning.yaw import yaw_segment
from tubefly.rotation import quat_from_yaw
from tubefly.types import State

BUFFER = 0.3 + 0.5 / 3.0  # vehicle radius + Phi_min / lambda (the authors' numbers)
CRUISE = np.array([0.0, 0.0, 1.5])
CFG = PlannerConfig(takeoff_wait_s=0.0)  # starting at the cruise altitude: no climb
CFG_NN = PlannerConfig(takeoff_wait_s=0.0, knn_k=1)


def est_at(p: np.ndarray, yaw: float = 0.0) -> State:
    return State(np.asarray(p, float), np.zeros(3), quat_from_yaw(yaw), np.zeros(3))


def cylinder_cloud(
    centre_xy: tuple[float, float],
    radius: float,
    viewpoint: np.ndarray,
    *,
    n_theta: int = 12,
    z: tuple[float, float] = (0.3, 3.0),
    n_z: int = 24,
) -> np.ndarray:
    """Points on the half of a vertical cylinder that faces ``viewpoint``."""
    c = np.asarray(centre_xy, float)
    towards = math.atan2(viewpoint[1] - c[1], viewpoint[0] - c[0])
    th = towards + np.linspace(-0.5 * math.pi, 0.5 * math.pi, n_theta)
    zz = np.linspace(*z, n_z)
    TH, ZZ = np.meshgrid(th, zz)
    return np.column_stack(
        [c[0] + radius * np.cos(TH).ravel(), c[1] + radius * np.sin(TH).ravel(), ZZ.ravel()]
    )


def planner_at_speed(cfg: PlannerConfig, goal=(30.0, 0.0, 1.5), t_run: float = 1.0):
    """A planner cruising in the open toward ``goal`` for ``t_run`` s (empty clouds)."""
    pl = RtipPlanner(cfg, start_position=CRUISE, goal=np.array(goal))
    t = 0.0
    while t < t_run - 1e-9:
        ref = pl.reference(t)
        pl.on_cloud(t, np.zeros((0, 3)), est_at(ref.position, ref.yaw), BUFFER)
        t += 1.0 / 60.0
    return pl, t


def dead_end(wall_x: float, *, wall_half_width_m: float) -> np.ndarray:
    """Poles (x, y, radius 0.15) of a dead end: side walls at y = +-2.5 from x = 2 to
    ``wall_x`` and a wall across at ``wall_x`` spanning +-``wall_half_width_m``."""
    ys = np.arange(-wall_half_width_m, wall_half_width_m + 0.01, 0.35)
    front = np.column_stack([np.full(len(ys), wall_x), ys, np.full(len(ys), 0.15)])
    xs = np.arange(2.0, wall_x, 0.35)
    sides = np.vstack(
        [np.column_stack([xs, np.full(len(xs), y), np.full(len(xs), 0.15)]) for y in (-2.5, 2.5)]
    )
    return np.vstack([front, sides])


def pole_wall(x: float, gap_y: tuple[float, float], span_y: float = 8.0) -> np.ndarray:
    """Poles (x, y, radius 0.15) every 0.3 m across y in +-``span_y`` at ``x``, with a
    gap over ``gap_y``."""
    ys = np.arange(-span_y, span_y + 1e-9, 0.3)
    ys = ys[(ys < gap_y[0]) | (ys > gap_y[1])]
    return np.column_stack([np.full(len(ys), x), ys, np.full(len(ys), 0.15)])


def certified_clearance(pl: RtipPlanner, report, k: int) -> tuple[float, float]:
    """Brute-force distances (k-NN RMS, and nearest point) along the followed primitive
    from the report's time to the end of its certified part."""
    prim = pl.primitive
    t = np.linspace(report.t_s, report.clear_until_s, 400)
    pts = prim.evaluate(t)[0]
    clouds = [c.tree.data for c in pl.memory.clouds() if c.tree is not None]
    return (
        float(brute_force_distance(pts, clouds, k).min()),
        float(brute_force_distance(pts, clouds, 1).min()),
    )


# ------------------------------------------------------------------- configuration
def test_config_defaults_are_rtip_md() -> None:
    c = PlannerConfig()
    assert (c.v_max_mps, c.j_max_mps3, c.a_max_mps2, c.a_stop_mps2) == (5.0, 10.0, 8.0, 8.0)
    assert (c.sensor_range_m, c.hfov_deg, c.mem_distance_m) == (6.0, 60.0, 2.9)
    assert c.vfov_deg == pytest.approx(46.83, abs=0.01) and c.vfov_deg == VFOV_64X48_DEG
    assert (c.z_min_m, c.z_max_m, c.goal_radius_m, c.knn_k, c.memory_clouds) == (
        0.2,
        2.0,
        1.0,
        1,
        4,
    )


def test_config_refusals_name_the_field() -> None:
    with pytest.raises(ConfigError, match=r"planner\.v_maxx: unknown key"):
        validated(PlannerConfig, {"v_maxx": 3.0}, "planner")
    with pytest.raises(ConfigError, match="z_min_m"):
        validated(PlannerConfig, {"z_min_m": 2.5}, "planner")
    with pytest.raises(ConfigError, match="takeoff_altitude_m"):
        validated(PlannerConfig, {"takeoff_altitude_m": 3.0}, "planner")
    with pytest.raises(ConfigError, match=r"planner\.j_max_mps3"):
        validated(PlannerConfig, {"j_max_mps3": -1.0}, "planner")


# -------------------------------------------------------------------------- steps
@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_directions_span_the_field_of_view_around_the_heading(yaw: float) -> None:
    d = sample_directions(yaw, CFG)
    assert d.shape == (25, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    az = np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - yaw)))
    el = np.arcsin(d[:, 2])
    np.testing.assert_allclose(sorted(set(np.round(az, 9))), np.radians([-30, -15, 0, 15, 30]))
    assert np.abs(el).max() == pytest.approx(math.radians(0.5 * VFOV_64X48_DEG))
    # every sampled direction is in view: the goal there is its own candidate, unchanged
    assert all(np.array_equal(goal_candidate(x, yaw, CFG), x) for x in d)
    side = np.array([math.cos(yaw + 0.6), math.sin(yaw + 0.6), 0.0])
    assert goal_candidate(side, yaw, CFG) is None


@pytest.mark.parametrize("yaw", [0.0, 2.0])
def test_a_goal_below_the_view_gets_its_azimuth_at_the_views_lower_edge(yaw: float) -> None:
    """A goal 1 m ahead and 0.5 m below (27 degrees down, the view spans +-23) is a
    candidate at the goal's azimuth and the lowest elevation in view; one in view is
    itself; one off to the side (azimuth out of view) is none."""
    half = math.radians(0.5 * VFOV_64X48_DEG)
    ahead = np.array([math.cos(yaw + 0.2), math.sin(yaw + 0.2), 0.0])
    inside = ahead + np.array([0.0, 0.0, -0.3])
    inside /= np.linalg.norm(inside)
    np.testing.assert_array_equal(goal_candidate(inside, yaw, CFG), inside)
    below = ahead + np.array([0.0, 0.0, -0.5])
    below /= np.linalg.norm(below)
    assert math.asin(below[2]) < -half  # out of view
    d = goal_candidate(below, yaw, CFG)
    assert d is not None and np.linalg.norm(d) == pytest.approx(1.0)
    assert math.asin(d[2]) == pytest.approx(-half)
    assert math.atan2(d[1], d[0]) == pytest.approx(math.atan2(ahead[1], ahead[0]))
    above = ahead + np.array([0.0, 0.0, 0.9])
    assert math.asin(goal_candidate(above / np.linalg.norm(above), yaw, CFG)[2]) == (
        pytest.approx(half)
    )
    side = np.array([math.cos(yaw + 0.6), math.sin(yaw + 0.6), -0.5])
    assert goal_candidate(side / np.linalg.norm(side), yaw, CFG) is None


def test_cost_is_zero_toward_the_goal_and_penalises_vertical_by_w() -> None:
    g = np.array([1.0, 0.0, 0.0])
    a = 0.2
    dirs = np.array([g, [math.cos(a), math.sin(a), 0.0], [math.cos(a), 0.0, math.sin(a)]])
    c = direction_costs(dirs, g, None, CFG)
    assert c[0] == pytest.approx(0.0, abs=1e-12)
    assert c[1] == pytest.approx(a * a)
    assert c[2] == pytest.approx((CFG.vertical_weight * a) ** 2)
    with_last = direction_costs(dirs, g, dirs[1], CFG)
    assert with_last[1] == pytest.approx(a * a)
    assert with_last[0] == pytest.approx(CFG.last_weight * a * a)


# ------------------------------------------------------------------------- memory
def test_memory_distance_is_rms_of_k_nearest_min_over_trees() -> None:
    rng = np.random.default_rng(0)
    clouds = [rng.uniform(-3, 3, (n, 3)) for n in (200, 7, 300)]
    for k in (1, 10):
        mem = CloudMemory(n_stored=4, store_period_s=0.0, k=k)
        for i, c in enumerate(clouds):
            mem.add(float(i), c)
        q = rng.uniform(-4, 4, (50, 3))
        np.testing.assert_allclose(mem.distance(q), brute_force_distance(q, clouds, k))
        # with a bound: never above the true distance nor the bound, and exact wherever
        # every tree's k nearest points lie within the bound
        exact = brute_force_distance(q, clouds, k)
        kth = np.max(
            [
                np.sort(np.linalg.norm(q[:, None] - c[None], axis=2), axis=1)[:, min(k, len(c)) - 1]
                for c in clouds
            ],
            axis=0,
        )
        ub = float(np.median(kth))
        capped = mem.distance(q, ub)
        assert (capped <= np.minimum(exact, ub) + 1e-12).all()
        inside = kth <= ub
        np.testing.assert_allclose(capped[inside], exact[inside])


def test_memory_stores_at_most_once_a_second_the_last_four_plus_newest() -> None:
    mem = CloudMemory(n_stored=4, store_period_s=1.0, k=10)
    for i in range(6 * 60):  # flying at 5 m/s along x, 60 clouds a second
        x = 5.0 * i / 60.0
        mem.add(i / 60.0, np.array([[x + 3.0, 0.0, 1.0]]), np.array([x, 0.0, 1.5]), 0.0)
    stamps = [c.stamp_s for c in mem.stored]
    np.testing.assert_allclose(stamps, [2.0, 3.0, 4.0, 5.0])
    assert mem.newest is not None and mem.newest.stamp_s == pytest.approx(359 / 60)
    assert len(mem.clouds()) == 5
    # hovering: no new stored cloud however long (the memory keeps its views around)
    for i in range(6 * 60):
        mem.add(6.0 + i / 60.0, np.array([[33.0, 0.0, 1.0]]), np.array([30.0, 0.0, 1.5]), 0.0)
    assert [c.stamp_s for c in mem.stored][-1] == pytest.approx(6.0)
    # ... until it turns
    mem.add(20.0, np.array([[30.0, 3.0, 1.0]]), np.array([30.0, 0.0, 1.5]), 0.5)
    assert mem.stored[-1].stamp_s == 20.0
    # an empty cloud is a view without a tree
    mem.add(30.0, np.zeros((0, 3)), np.array([30.0, 0.0, 1.5]), 0.0)
    assert mem.newest is not None and mem.newest.tree is None
    assert np.isfinite(mem.distance(np.array([[30.0, 3.0, 1.0]]))).all()


def test_observed_space_is_the_views_horizontal_field_of_view_and_range() -> None:
    mem = CloudMemory()
    q = np.array([[3.0, 0.0, 1.5], [3.0, 2.0, 0.3], [-1.0, 0.0, 1.5], [7.0, 0.0, 1.5]])
    np.testing.assert_array_equal(
        mem.observed(q, half_fov_rad=0.5, range_m=6.0, near_m=0.0), [True] * 4
    )  # no views with a pose: R-TIP's "all free"
    mem.add(0.0, np.zeros((0, 3)), np.array([0.0, 0.0, 1.5]), 0.0)
    np.testing.assert_array_equal(
        mem.observed(q, half_fov_rad=math.radians(30), range_m=6.0, near_m=0.0),
        [True, False, False, False],
    )
    assert mem.observed(q[2:3], half_fov_rad=0.5, range_m=6.0, near_m=1.5)[0]


# ------------------------------------------------------------- collision check
def random_batch(rng: np.random.Generator, n: int):
    v0 = rng.uniform(-2.0, 5.0, 3) * np.array([1.0, 1.0, 0.2])
    a0 = rng.uniform(-3.0, 3.0, 3)
    dirs = sample_directions(float(rng.uniform(-0.3, 0.3)), CFG)[rng.choice(25, n, False)]
    return velocity_change_segments(CRUISE, v0, a0, 5.0 * dirs, limits=CFG.limits)


@pytest.mark.parametrize("seed", range(4))
def test_check_is_sound_and_complete_against_brute_force(seed: int) -> None:
    """Free means clear by >= buffer along the checked part (soundness); a primitive
    clear by buffer + 0.1 m along its whole length is found free (completeness)."""
    rng = np.random.default_rng(seed)
    poles = np.column_stack([rng.uniform(1.0, 7.0, 8), rng.uniform(-3, 3, 8), np.full(8, 0.15)])
    cloud = np.vstack([cylinder_cloud(p[:2], p[2], CRUISE) for p in poles])
    mem = CloudMemory(k=10)
    mem.add(0.0, cloud)
    seg = random_batch(rng, 12)
    res = check_primitives(seg, np.zeros(12), mem, buffer_m=BUFFER, length_m=6.0, config=CFG)
    for i in range(12):
        one = type(seg)(*(x[i] for x in (seg.t, seg.p, seg.v, seg.a, seg.j)))
        t = np.linspace(0.0, res.t_end_rel[i], 600)
        pts = one.evaluate(t[:, None])[0]
        d = brute_force_distance(pts, [cloud], 10)
        assert d.min() >= BUFFER - 1e-9  # everything certified is clear
        if res.free[i]:
            travelled = np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))
            assert travelled >= 6.0 - 1e-6
        else:
            # completeness: the whole path to 6 m was not comfortably clear
            tt = np.linspace(0.0, 3.0, 3000)
            pp = one.evaluate(tt[:, None])[0]
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pp, axis=0), axis=1))])
            dd = brute_force_distance(pp[s <= 6.0], [cloud], 10)
            assert dd.min() < BUFFER + 0.1
            assert res.collision_m[i] == pytest.approx(res.clear_m[i])


def test_a_start_inside_the_buffer_collides_at_once() -> None:
    mem = CloudMemory(k=10)
    mem.add(0.0, cylinder_cloud((0.4, 0.0), 0.15, np.array([-1.0, 0.0, 1.5])))
    seg = velocity_change_segments(
        CRUISE, np.zeros(3), np.zeros(3), np.array([[0.0, 5.0, 0.0]]), limits=CFG.limits
    )
    res = check_primitives(seg, np.zeros(1), mem, buffer_m=BUFFER, length_m=6.0, config=CFG)
    assert not res.free[0] and res.collision_m[0] == 0.0


def test_unobserved_space_is_not_free() -> None:
    mem = CloudMemory(k=10)
    mem.add(0.0, np.zeros((0, 3)), CRUISE, 0.0)  # one empty view looking along +x
    vf = np.array([[5.0, 0.0, 0.0], [0.0, 5.0, 0.0]])
    seg = velocity_change_segments(CRUISE, vf, np.zeros(3), vf, limits=CFG.limits)
    res = check_primitives(seg, np.zeros(2), mem, buffer_m=BUFFER, length_m=6.0, config=CFG)
    assert res.free[0] and not res.free[1]
    assert res.collision_m[1] < 1.5  # the +y path leaves the view (and the near zone)
    optimistic = CFG.model_copy(update={"observed_only": False})
    res = check_primitives(seg, np.zeros(2), mem, buffer_m=BUFFER, length_m=6.0, config=optimistic)
    assert res.free.all()


def test_fence_cuts_climbing_and_diving_candidates_at_the_band() -> None:
    dirs = np.array([[1.0, 0.0, 0.0], [0.9, 0.0, 0.43], [0.9, 0.0, -0.43]])
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    seg = velocity_change_segments(
        CRUISE, np.array([5.0, 0, 0]), np.zeros(3), 5.0 * dirs, limits=CFG.limits
    )
    mem = CloudMemory()
    band = (np.array([-np.inf, -np.inf, 0.5]), np.array([np.inf, np.inf, 2.0]))
    res = check_primitives(
        seg, np.zeros(3), mem, buffer_m=BUFFER, length_m=6.0, config=CFG, fence=band
    )
    assert res.free[0] and not res.free[1] and not res.free[2]
    # each is certified up to its last sample inside the band, and no further
    t_end = res.t_end_rel
    z_end = [seg.evaluate(t_end[i])[0][i, 2] for i in range(3)]
    assert 0.5 <= z_end[2] < 1.5 < z_end[1] <= 2.0
    # above the band already: may not climb further, may come back down
    high = velocity_change_segments(
        np.array([0, 0, 2.3]), np.zeros(3), np.zeros(3), 5.0 * dirs, limits=CFG.limits
    )
    res = check_primitives(
        high, np.zeros(3), mem, buffer_m=BUFFER, length_m=6.0, config=CFG, fence=band
    )
    # level stays (no further out), climbing is cut at once, diving is certified down
    # through the band until it leaves it below
    np.testing.assert_array_equal(res.free, [True, False, False])
    assert res.clear_m[1] < 0.5 < res.clear_m[2]


def test_a_wall_of_the_fence_cuts_the_path_like_an_obstacle() -> None:
    seg = velocity_change_segments(
        CRUISE, np.array([5.0, 0, 0]), np.zeros(3), np.array([[5.0, 0, 0]]), limits=CFG.limits
    )
    box = (np.array([-10.0, -10.0, 0.0]), np.array([5.5, 10.0, 5.0]))
    res = check_primitives(
        seg, np.zeros(1), CloudMemory(), buffer_m=BUFFER, length_m=6.0, config=CFG, fence=box
    )
    assert not res.free[0] and 5.0 <= res.clear_m[0] <= 5.5
    # the backup, a stop along it from the branch, ends short of the wall by the margin
    t_b = res.backup_t_rel[0]
    assert 0.0 < t_b < res.t_end_rel[0]
    p_b = float(seg.evaluate(t_b)[0][0, 0])
    stop = stopping_distance_along(5.0, 0.0, a_stop=CFG.a_stop_mps2, j_max=CFG.j_stop_mps3)
    assert p_b + stop + CFG.backup_margin_m <= 5.5 + 0.05
    # nothing to stop on: a wall nearer than the stopping distance leaves no backup
    near = (box[0], np.array([2.0, 10.0, 5.0]))
    res = check_primitives(
        seg, np.zeros(1), CloudMemory(), buffer_m=BUFFER, length_m=6.0, config=CFG, fence=near
    )
    assert np.isnan(res.backup_t_rel[0])


# ---------------------------------------------------------------------- planning
def test_single_pole_dead_ahead_is_avoided_with_the_buffer() -> None:
    pl, t = planner_at_speed(CFG, t_run=0.5)
    p = pl.reference(t).position
    pole = (p[0] + 5.0, 0.0)
    cloud = cylinder_cloud(pole, 0.15, p)
    rep = pl.on_cloud(t, cloud, est_at(p), BUFFER)
    assert rep.status == PlannerStatus.CRUISE
    assert abs(rep.direction[1]) > 0.1  # not straight at the pole
    assert not rep.goal_path_clear and rep.detour
    rms, _ = certified_clearance(pl, rep, 10)
    assert rms >= BUFFER - 1e-9
    # a free candidate was found: clear over the certifiable range (a sample's disc of the
    # buffer must lie within the camera's 6 m)
    assert rep.clear_length_m == pytest.approx(6.0 - BUFFER)


def test_flying_past_a_pole_keeps_the_buffer() -> None:
    pole = np.array([[8.0, 0.05, 0.15]])
    pl = RtipPlanner(CFG_NN, start_position=CRUISE, goal=np.array([20.0, 0.0, 1.5]))
    fl = fly_synthetic(pl, pole, duration_s=8.0, buffer_m=BUFFER, control_hz=120)
    gap = np.hypot(fl.position[:, 0] - 8.0, fl.position[:, 1] - 0.05) - 0.15
    # the camera sees the pole's near side only: the true surface is within a few cm
    assert gap.min() >= BUFFER - 0.03
    assert fl.reports[-1].status == PlannerStatus.GOAL_REACHED


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    n_poles=st.integers(1, 12),
    t_run=st.sampled_from([0.0, 0.4, 1.2]),
    k=st.sampled_from([1, 10]),
)
def test_never_selects_a_primitive_closer_than_the_buffer(
    seed: int, n_poles: int, t_run: float, k: int
) -> None:
    cfg = CFG if k == 10 else CFG_NN
    pl, t = planner_at_speed(cfg, t_run=t_run)
    rng = np.random.default_rng(seed)
    p = pl.reference(t).position
    poles = np.column_stack(
        [p[0] + rng.uniform(0.8, 7.0, n_poles), rng.uniform(-4, 4, n_poles), np.full(n_poles, 0.15)]
    )
    cloud = synthetic_pole_cloud(p, 0.0, poles)
    for _ in range(3):  # a few consecutive cycles on the same world
        rep = pl.on_cloud(t, cloud, est_at(pl.reference(t).position), BUFFER)
        if rep.status == PlannerStatus.CRUISE:
            rms, nn = certified_clearance(pl, rep, k)
            assert rms >= BUFFER - 1e-9
            if k == 1:
                assert nn >= BUFFER - 1e-9  # the exact nearest point
        t += 1.0 / 60.0
        cloud = synthetic_pole_cloud(pl.reference(t).position, 0.0, poles)


def test_boxed_in_by_a_wall_it_stops_short_of_it() -> None:
    """Fast into a dead end: the committed backup (a certified stop) brings it to rest
    short of the wall by the buffer, with no emergency stop; at rest it turns in place
    to look for a way out (and may find one, back the way it came)."""
    wall_x = 12.0
    poles = dead_end(wall_x, wall_half_width_m=6.0)
    pl = RtipPlanner(CFG, start_position=CRUISE, goal=np.array([30.0, 0.0, 1.5]))
    fl = fly_synthetic(pl, poles, duration_s=6.0, buffer_m=BUFFER, control_hz=120)
    assert pl.counters.backup_stops >= 1 and pl.counters.emergency_stops == 0
    first = next(r.t_s for r in fl.reports if r.status == PlannerStatus.BACKUP_STOP)
    assert np.linalg.norm(fl.velocity[fl.t < first], axis=1).max() > 4.0  # flying fast
    speed = np.linalg.norm(fl.velocity, axis=1)
    rest = fl.t[(fl.t > first) & (speed < 1e-9)]
    assert rest.size  # came to rest
    assert fl.position[fl.t <= rest[0], 0].max() <= wall_x - 0.15 - BUFFER
    gap = np.min(
        np.hypot(fl.position[:, None, 0] - poles[:, 0], fl.position[:, None, 1] - poles[:, 1])
        - 0.15
    )
    assert gap >= BUFFER - 0.05
    assert np.ptp(fl.yaw[fl.t > first]) > 0.3  # it turned to look for a way out


@pytest.mark.parametrize(
    ("goal_xy", "max_off_line", "clear_share"), [((20.0, 0.0), 1e-3, 1.0), ((15.0, 5.0), 0.5, 0.6)]
)
def test_in_the_open_it_flies_straight_to_the_goal_and_stops_there(
    goal_xy: tuple[float, float], max_off_line: float, clear_share: float
) -> None:
    """Straight along the heading (to a tenth of a millimetre: the goal stop runs along
    the path, its arc length tabulated). Toward an oblique goal the per-axis (relaxed)
    primitives bend the path a little while the axes reach their velocities at
    different times; from rest such a primitive starts off at 45 deg, outside what the
    depth images have seen free, so until the yaw has turned the goal path is not yet
    clear."""
    cfg = PlannerConfig()  # from the ground: wait, climb, cruise
    goal = np.array([*goal_xy, 1.5])
    pl = RtipPlanner(cfg, start_position=np.zeros(3), goal=goal)
    fl = fly_synthetic(pl, np.zeros((0, 3)), duration_s=15.0, buffer_m=BUFFER, control_hz=60)
    last = fl.reports[-1]
    assert last.status == PlannerStatus.GOAL_REACHED
    assert pl.goal_reached(fl.position[-1])
    assert np.linalg.norm(fl.position[-1] - goal) <= 0.5
    np.testing.assert_allclose(fl.velocity[-1], 0.0, atol=1e-9)
    # after the climb: on the straight line from the climb's top to the goal
    top = np.array([0.0, 0.0, 1.5])
    line = (goal - top) / np.linalg.norm(goal - top)
    cruise = fl.t >= pl._takeoff_end_s
    rel = fl.position[cruise] - top
    off_line = np.linalg.norm(rel - np.outer(rel @ line, line), axis=1)
    assert off_line.max() <= max_off_line
    cruising = [r.goal_path_clear for r in fl.reports if r.status == PlannerStatus.CRUISE]
    assert np.mean(cruising) >= clear_share
    # per axis at most v_max, but for what a primitive begun while the axis still
    # accelerates cannot help overshooting (measured with stops at 14 m/s^3: 5.02 m/s)
    assert np.abs(fl.velocity).max() <= 5.0 + 0.05
    assert pl.counters.emergency_stops == 0


def test_takeoff_climbs_vertically_first() -> None:
    cfg = PlannerConfig()
    pl = RtipPlanner(cfg, start_position=np.array([1.0, 2.0, 0.0]), goal=np.array([20, 2, 1.5]))
    assert pl.status == PlannerStatus.TAKEOFF
    fl = fly_synthetic(
        pl, np.zeros((0, 3)), duration_s=pl._takeoff_end_s - 0.1, buffer_m=BUFFER, control_hz=120
    )
    assert {r.status for r in fl.reports} == {"takeoff"}
    np.testing.assert_allclose(fl.position[:, :2], np.broadcast_to([1.0, 2.0], (len(fl.t), 2)))
    assert (np.diff(fl.position[:, 2]) >= -1e-12).all()
    assert pl.reference(pl._takeoff_end_s).position[2] == pytest.approx(1.5)
    assert pl.counters.replans == 0


def test_reference_is_continuous_across_replans() -> None:
    rng = np.random.default_rng(7)
    poles = random_forest(rng, n_poles=40, x_range_m=(5.0, 25.0), y_range_m=(-5.0, 5.0))
    pl = RtipPlanner(CFG, start_position=CRUISE, goal=np.array([35.0, 0.0, 1.5]))
    fl = fly_synthetic(pl, poles, duration_s=6.0, buffer_m=BUFFER, control_hz=500)
    assert pl.counters.replans > 20
    dt = np.diff(fl.t)[:, None]
    assert dt.max() <= 1.0 / 450.0
    # no jumps: each step agrees with the derivatives to second order in dt (a jump of
    # 1 mm would exceed these bounds tenfold; the factor 2 leaves room for a stop along a
    # turning path, whose jerk combines the axes')
    a_max = 2.0 * math.sqrt(3.0) * CFG.a_max_mps2
    j_max = 2.0 * math.sqrt(3.0) * CFG.j_max_mps3
    dp = np.diff(fl.position, axis=0) - fl.velocity[:-1] * dt
    dv = np.diff(fl.velocity, axis=0) - fl.acceleration[:-1] * dt
    da = np.diff(fl.acceleration, axis=0)
    assert (np.linalg.norm(dp, axis=1) <= 0.5 * a_max * dt[:, 0] ** 2 + 1e-12).all()
    assert (np.linalg.norm(dv, axis=1) <= 0.5 * j_max * dt[:, 0] ** 2 + 1e-12).all()
    assert (np.linalg.norm(da, axis=1) <= j_max * dt[:, 0] + 1e-12).all()
    yaw_rate = np.abs(np.diff(fl.yaw)) / np.diff(fl.t)
    assert yaw_rate.max() <= CFG.yaw_rate_max_radps + 1e-9
    # the altitude band holds along the flight
    assert fl.position[:, 2].min() >= CFG.z_min_m and fl.position[:, 2].max() <= CFG.z_max_m


def test_reference_rows_are_the_references_of_their_times() -> None:
    """The compiled loop's table of control-tick references, bit for bit ``reference``."""
    rng = np.random.default_rng(3)
    poles = random_forest(rng, n_poles=40, x_range_m=(5.0, 25.0), y_range_m=(-5.0, 5.0))
    pl = RtipPlanner(CFG, start_position=CRUISE, goal=np.array([35.0, 0.0, 1.5]))
    fly_synthetic(pl, poles, duration_s=4.0, buffer_m=BUFFER, control_hz=500)
    assert pl.counters.replans > 10
    times = np.arange(0, 2200) * 0.002  # the take-off, the cruise and beyond the last plan
    rows = np.empty((len(times), 17))
    pl.reference_rows(times, rows)
    for t, row in zip(times, rows, strict=True):
        r = pl.reference(float(t))
        expected = [*r.position, *r.velocity, *r.acceleration, *r.jerk, *r.snap]
        assert row.tolist() == [*expected, r.yaw, r.yaw_rate]


def test_an_estimate_jump_above_half_a_metre_shifts_the_reference() -> None:
    pl, t = planner_at_speed(CFG, t_run=1.0)
    before = pl.reference(t)
    small = pl.on_cloud(
        t, np.zeros((0, 3)), est_at(before.position + np.array([0.0, 0.4, 0.0])), BUFFER
    )
    assert not small.reference_shifted
    np.testing.assert_allclose(pl.reference(t).position, before.position)
    t += 1.0 / 60.0
    before = pl.reference(t)
    jump = np.array([0.3, -0.6, 0.1])
    rep = pl.on_cloud(t, np.zeros((0, 3)), est_at(before.position + jump), BUFFER)
    assert rep.reference_shifted and rep.replanned
    assert pl.counters.reference_shifts == 1
    after = pl.reference(t)
    np.testing.assert_allclose(after.position, before.position + jump, atol=1e-12)
    np.testing.assert_allclose(after.velocity, before.velocity, atol=1e-12)
    np.testing.assert_allclose(after.acceleration, before.acceleration, atol=1e-12)


def test_yaw_turns_toward_the_motion_at_the_rate_limit() -> None:
    goal = np.array([10.0, 10.0, 1.5])  # 45 deg: outside the initial field of view
    pl = RtipPlanner(CFG, start_position=CRUISE, goal=goal)
    fl = fly_synthetic(pl, np.zeros((0, 3)), duration_s=3.0, buffer_m=BUFFER, control_hz=100)
    rate = np.diff(fl.yaw) / np.diff(fl.t)
    assert 0.5 < rate.max() <= CFG.yaw_rate_max_radps + 1e-9
    # a large heading error turns at the limit
    seg = yaw_segment(0.0, 0.0, np.array([0.0, -5.0, 0.0]), CFG)
    assert seg.rate_radps == pytest.approx(-CFG.yaw_rate_max_radps)
    assert seg.at(10.0) == (pytest.approx(-math.pi / 2), 0.0)
    # it flies toward the goal, looking where it goes (the yaw a little behind the turn)
    heading = math.atan2(fl.velocity[-1, 1], fl.velocity[-1, 0])
    to_goal = goal[:2] - fl.position[-1, :2]
    assert heading == pytest.approx(math.atan2(to_goal[1], to_goal[0]), abs=0.1)
    assert fl.yaw[-1] == pytest.approx(heading, abs=0.1)


def test_reports_latency_and_counters() -> None:
    rng = np.random.default_rng(3)
    poles = random_forest(rng, n_poles=30, x_range_m=(5.0, 20.0), y_range_m=(-5.0, 5.0))
    pl = RtipPlanner(CFG, start_position=CRUISE, goal=np.array([30.0, 0.0, 1.5]))
    fl = fly_synthetic(pl, poles, duration_s=2.0, buffer_m=BUFFER)
    assert all(r.latency_ms > 0.0 for r in fl.reports)
    assert pl.counters.clouds == len(fl.reports)
    assert pl.counters.replans == sum(r.replanned for r in fl.reports)
    assert all(r.n_candidates_checked >= 1 for r in fl.reports if r.status == "cruise")


def test_goal_direction_is_a_candidate_only_in_view() -> None:
    behind = RtipPlanner(CFG, start_position=CRUISE, goal=np.array([-20.0, 0.0, 1.5]))
    rep = behind.on_cloud(0.0, np.zeros((0, 3)), est_at(CRUISE), BUFFER)
    assert not rep.goal_path_clear and rep.detour
    ahead = RtipPlanner(CFG, start_position=CRUISE, goal=np.array([20.0, 1.0, 1.5]))
    rep = ahead.on_cloud(0.0, np.zeros((0, 3)), est_at(CRUISE), BUFFER)
    assert rep.goal_path_clear and not rep.detour
    np.testing.assert_allclose(rep.direction, np.array([20.0, 1.0, 0.0]) / math.hypot(20, 1))


def test_primitives_start_from_the_reference_not_the_estimate() -> None:
    pl, t = planner_at_speed(CFG, t_run=0.5)
    ref = pl.reference(t)
    off = est_at(ref.position + np.array([0.2, 0.2, -0.1]))  # below the shift threshold
    pl.on_cloud(t, cylinder_cloud((ref.position[0] + 4.0, 0.0), 0.15, ref.position), off, BUFFER)
    np.testing.assert_allclose(pl.primitive.state(t)[0], ref.position, atol=1e-12)
    assert isinstance(pl.primitive, Primitive)


def test_bench_planner_reports_its_keys() -> None:
    out = bench_planner(repeats=20)
    keys = ("replan_ms_median", "replan_ms_p99", "full_replan_ms_median", "replan_cpu_ms_median")
    for key in (*keys, "full_replan_cpu_ms_median"):
        assert np.isfinite(out[key]) and out[key] > 0.0
    # a cycle's CPU time is part of its wall time (the latency starts after the call)
    assert out["replan_cpu_ms_median"] <= 1.5 * out["replan_ms_median"]


def test_the_fence_floor_holds_the_vertical_tube_it_was_given() -> None:
    """A vertical tube wider than the horizontal buffer raises the band's floor: no
    planned position may come nearer the ground than radius plus the vertical bound."""
    pl = RtipPlanner(CFG, start_position=CRUISE, goal=np.array([30.0, 0.0, 1.5]))
    est = est_at(pl.reference(0.0).position, 0.0)
    pl.on_cloud(0.0, np.zeros((0, 3)), est, BUFFER)
    assert pl.fence_for(BUFFER)[0][2] == pytest.approx(max(CFG.z_min_m, BUFFER))
    floor = BUFFER + 0.35
    pl.on_cloud(1.0 / 60.0, np.zeros((0, 3)), est, BUFFER, floor_buffer_m=floor)
    lo, hi = pl.fence_for(BUFFER)
    assert lo[2] == pytest.approx(floor)
    assert hi[2] == pytest.approx(CFG.z_max_m)  # the ceiling is not the ground's business


def test_directions_away_from_the_goal_fly_at_the_away_speed() -> None:
    """direction_speeds: the cruise speed up to away_angles_deg[0] from the goal, the
    away speed from away_angles_deg[1] on, monotone between (linear in the cosine)."""
    cfg = PlannerConfig()
    full, away = cfg.away_angles_deg
    angles = np.radians([0.0, full, 0.5 * (full + away), away, 120.0, 180.0])
    dirs = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(len(angles))])
    v = direction_speeds(dirs, np.array([1.0, 0.0, 0.0]), 5.0, cfg)
    assert v[0] == pytest.approx(5.0) and v[1] == pytest.approx(5.0)
    assert v[3] == pytest.approx(cfg.away_speed_mps) and v[5] == pytest.approx(cfg.away_speed_mps)
    assert v[1] > v[2] > v[3]
    mid = (math.cos(angles[2]) - math.cos(angles[3])) / (math.cos(angles[1]) - math.cos(angles[3]))
    assert v[2] == pytest.approx(cfg.away_speed_mps + mid * (5.0 - cfg.away_speed_mps))
    # the vertical part of a direction does not count; a slower cruise caps the away speed
    climb = np.array([[0.6, 0.0, 0.8]])
    assert direction_speeds(climb, np.array([1.0, 0.0, 0.0]), 5.0, cfg)[0] == pytest.approx(5.0)
    assert direction_speeds(dirs[-1:], np.array([1.0, 0.0, 0.0]), 1.0, cfg)[0] == pytest.approx(1.0)


def test_config_refuses_away_angles_out_of_order() -> None:
    with pytest.raises(ValueError, match="away_angles_deg"):
        PlannerConfig(away_angles_deg=(90.0, 60.0))


def test_config_refuses_slow_factors_outside_the_unit_interval() -> None:
    with pytest.raises(ValueError, match="slow_factors"):
        PlannerConfig(slow_factors=(0.5, 1.0))


def test_a_gap_seen_late_is_flown_through_slower_instead_of_stopping() -> None:
    """A wall across the way with a 2 m gap 2 m off the line: seen from 6 m at 5 m/s,
    no candidate toward the gap can stop inside what is seen free, so R-TIP's speeds
    fly the backup (and stop, scan, start again); the same directions at half or a
    quarter of the speed are certified, and the vehicle goes through the gap without a
    stop, the buffer kept. The slower candidates are certified like any other."""
    poles = pole_wall(10.0, (2.0, 4.0))

    def flight(slow_factors: tuple[float, ...]):
        cfg = CFG.model_copy(update={"slow_factors": slow_factors})
        pl = RtipPlanner(cfg, start_position=CRUISE, goal=np.array([30.0, 0.0, 1.5]))
        fl = fly_synthetic(pl, poles, duration_s=14.0, buffer_m=BUFFER, control_hz=60)
        gap = (
            np.hypot(
                fl.position[:, None, 0] - poles[:, 0], fl.position[:, None, 1] - poles[:, 1]
            ).min()
            - 0.15
        )
        through = fl.t[fl.position[:, 0] > 10.5]
        return pl.counters, gap, (through[0] if through.size else math.inf), fl

    counters, gap, through_s, fl = flight(PlannerConfig().slow_factors)
    assert counters.backup_stops == 0 and counters.emergency_stops == 0
    assert gap >= BUFFER - 0.02
    assert through_s < 6.0
    on_the_way = (fl.t > 1.5) & (fl.t < through_s)
    assert np.linalg.norm(fl.velocity[on_the_way], axis=1).min() > 0.5  # never stopped
    # without the slower tries (R-TIP's speeds) the same wall costs stops
    counters, gap, through_s_rtip, _ = flight(())
    assert counters.backup_stops >= 1 and gap >= BUFFER - 0.02
    assert through_s_rtip > through_s + 3.0


@pytest.mark.parametrize("guide", [False, True])
def test_stuck_in_a_dead_end_it_turns_round_and_flies_out_without_short_hops(guide: bool) -> None:
    """In a dead end (a wall ahead, walls on both sides) the backup stops the vehicle;
    at rest it does not hop on short certified paths (a commitment from rest is
    certified for escape_min_m, less in proportion to the scan's turn so far) but turns
    until it faces the way out, and flies out of the dead end: slowly without the guide
    (away from the goal), at speed with it (the guide's way round leads out)."""
    cfg = CFG.model_copy(update={"guide": guide})
    wall_x = 12.0
    poles = dead_end(wall_x, wall_half_width_m=2.5)
    pl = RtipPlanner(cfg, start_position=CRUISE, goal=np.array([30.0, 0.0, 1.5]))
    fl = fly_synthetic(pl, poles, duration_s=20.0, buffer_m=BUFFER, control_hz=60)
    speed = np.linalg.norm(fl.velocity, axis=1)
    at = {round(t, 6): k for k, t in enumerate(fl.t)}
    rest_since, n_rests, commits = None, 0, 0
    for prev, r in zip(fl.reports, fl.reports[1:], strict=False):
        k = at[round(r.t_s, 6)]
        if speed[k] < 1e-6 and rest_since is None and r.t_s > 1.0:
            rest_since, n_rests = k, n_rests + 1
        if r.status == PlannerStatus.CRUISE and prev.status != PlannerStatus.CRUISE:
            if rest_since is not None:
                turned = abs(fl.yaw[k] - fl.yaw[rest_since])
                need = cfg.escape_min_m * max(1.0 - turned / (2.0 * math.pi), 0.0)
                assert r.clear_length_m >= need - 0.05, (r.t_s, r.clear_length_m, need)
                commits += 1
        if speed[k] > 1e-6:
            rest_since = None
        if r.t_s > 4.0 and fl.position[k, 0] < 2.0:
            break  # out of the dead end
    assert commits >= 1 and n_rests <= 2
    assert fl.position[:, 0][fl.t > 4.0].min() < 2.0  # out, back the way it came
    back = (fl.position[:, 0] < wall_x - 3.0) & (fl.velocity[:, 0] < 0) & (fl.t > 4.0)
    top = np.linalg.norm(fl.velocity[back], axis=1).max()
    # the away speed (per-axis velocity changes between directions overshoot it a little)
    assert top <= 1.1 * cfg.away_speed_mps if not guide else top > 0.8 * cfg.v_max_mps


def test_where_the_backup_took_over_the_guide_sees_an_obstacle_for_a_while() -> None:
    """Fast into a dead end: when the committed backup takes over, the spot 1 m along
    the guide's direction (here already pointing back out: the guide saw the wall)
    becomes an obstacle point for the guide (not for the certification), and is
    dropped after guide_block_s."""
    wall_x = 12.0
    poles = dead_end(wall_x, wall_half_width_m=6.0)
    pl = RtipPlanner(CFG, start_position=CRUISE, goal=np.array([30.0, 0.0, 1.5]))
    fl = fly_synthetic(pl, poles, duration_s=6.0, buffer_m=BUFFER, control_hz=120)
    first = next(r.t_s for r in fl.reports if r.status == PlannerStatus.BACKUP_STOP)
    assert pl.counters.backup_stops >= 1 and pl._blocked_spots
    expiry, spot = pl._blocked_spots[0]
    assert expiry == pytest.approx(first + CFG.guide_block_s)
    k = int(np.searchsorted(fl.t, first))
    ahead = np.hypot(*(spot[:2] - fl.position[k, :2]))
    assert ahead == pytest.approx(CFG.guide_block_ahead_m, abs=0.2)
    # certification never sees it: the map's points are the camera's only
    assert not np.any(np.all(np.isclose(pl.memory.points()[:, :2], spot[:2]), axis=1))
    # expired spots leave the guide's points at its next update
    cfg = CFG.model_copy(update={"guide_block_s": 0.5})
    pl = RtipPlanner(cfg, start_position=CRUISE, goal=np.array([30.0, 0.0, 1.5]))
    fly_synthetic(pl, poles, duration_s=8.0, buffer_m=BUFFER, control_hz=120)
    assert all(t_end > pl._now - cfg.guide_period_s - 0.5 for t_end, _ in pl._blocked_spots)
    # while the Phi law can still thin the layer, a thinner tube may pass: nothing blocked
    pl = RtipPlanner(CFG, start_position=CRUISE, goal=np.array([30.0, 0.0, 1.5]))
    fly_synthetic(pl, poles, duration_s=6.0, buffer_m=BUFFER, control_hz=120, layer_can_thin=True)
    assert pl.counters.backup_stops >= 1 and not pl._blocked_spots


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_search_is_the_python_one(seed: int) -> None:
    """_search_grid (the search in one kernel) against the Python search, which
    ``record_checks`` keeps: the same reports cycle by cycle through dense forests
    (searches that keep the plan, that find nothing free, backup and emergency stops)."""
    rng = np.random.default_rng(40 + seed)
    poles = random_forest(rng, n_poles=260, x_range_m=(8.0, 40.0), y_range_m=(-6.0, 6.0))
    runs, searches = [], []
    for record in (False, True):
        planner = RtipPlanner(
            PlannerConfig(takeoff_wait_s=0.0),
            start_position=np.array([0.0, 0.0, 1.5]),
            goal=np.array([45.0, 0.0, 1.5]),
        )
        planner.record_checks = record
        seen: list[tuple] = []
        search = planner._search

        def kept(*args, _search=search, _seen=seen, **kwargs):
            out = _search(*args, **kwargs)
            _seen.append(
                (
                    out.chosen,
                    out.n_checked,
                    out.goal_free,
                    out.clear_m,
                    out.t_end_rel,
                    out.backup_rel,
                    list(out.clear_all.items()),
                )
            )
            return out

        planner._search = kept
        reports = fly_synthetic(planner, poles, duration_s=12.0, buffer_m=BUFFER).reports
        runs.append(
            [
                (
                    r.replanned,
                    r.status,
                    r.direction.tobytes(),
                    r.n_candidates_checked,
                    r.clear_length_m,
                    r.clear_until_s,
                    r.branch_s,
                    r.goal_path_clear,
                    r.blocked,
                )
                for r in reports
            ]
        )
        searches.append(seen)
    assert runs[0] == runs[1]
    assert len(searches[0]) > 100 and searches[0] == searches[1]
    statuses = {r[1] for r in runs[0]}
    assert PlannerStatus.CRUISE.value in statuses
    # the searches went through their branches: kept plans, new ones, nothing free
    chosen = [s[0] for s in searches[0]]
    assert -1 in chosen and None in chosen and any(c is not None and c >= 0 for c in chosen)
    assert PlannerStatus.BACKUP_STOP.value in statuses


def test_the_compiled_search_orders_costs_as_numpys_stable_sort() -> None:
    from tubefly.planning.rtip import _stable_order

    rng = np.random.default_rng(2)
    for trial in range(2000):
        n = int(rng.integers(0, 40))
        if trial % 2:  # ties, NaN and infinities
            x = rng.choice([0.0, 1.0, 2.5, np.nan, -1.0, np.inf], size=n)
        else:
            x = rng.normal(size=n)
        np.testing.assert_array_equal(_stable_order(x), np.argsort(x, kind="stable"))
