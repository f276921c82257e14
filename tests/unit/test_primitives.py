"""Facts about R-TIP's closed-form primitives (limits, terminal state, integration)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tubefly.planning.primitives import (
    STOP_JERK_FEEDFORWARD_MAX,
    AxisLimits,
    PathStop,
    Primitive,
    Segments,
    integrate_phases,
    phase_count,
    positions_at,
    rest_to_rest_phases,
    solve_velocity_change,
    stopping_distance_along,
    velocity_change_segments,
)

J, A = 10.0, 8.0
LIM = AxisLimits(j_max=J, a_max=A)
TOL = 1e-9

V_GRID = np.linspace(-5.0, 5.0, 7)
A_GRID = np.linspace(-8.0, 8.0, 5)
_VA = np.array(list(itertools.product(V_GRID, A_GRID)))
# (v0, a0, vf): the full grid, plus the one-phase cases v_f = v0 + a0 |a0| / (2 j)
GRID = np.vstack(
    [
        np.array(list(itertools.product(V_GRID, A_GRID, V_GRID))),
        np.column_stack([_VA, _VA[:, 0] + _VA[:, 1] * np.abs(_VA[:, 1]) / (2 * J)]),
    ]
)


def grid_segments(limits: AxisLimits = LIM) -> tuple[Segments, np.ndarray]:
    v0, a0, vf = GRID.T
    return velocity_change_segments(np.zeros(len(GRID)), v0, a0, vf, limits=limits), GRID


def dense(seg: Segments, n: int = 2001, extra_s: float = 0.5) -> tuple[np.ndarray, tuple]:
    """Times (m, n) from 0 to each profile's end + extra, and p, v, a, j on them."""
    t = np.linspace(0.0, 1.0, n)[None, :] * (seg.duration[:, None] + extra_s)
    return t, seg.expand(1).evaluate(t)


# --------------------------------------------------------------------- the limits
def test_jerk_and_acceleration_limits_hold_over_the_grid() -> None:
    seg, _ = grid_segments()
    _, (_, _, a, j) = dense(seg)
    assert np.abs(j).max() <= J + TOL
    assert np.abs(a).max() <= A + TOL
    durations, jerks = solve_velocity_change(GRID[:, 0], GRID[:, 1], GRID[:, 2], limits=LIM)
    assert (durations >= 0.0).all()
    assert np.abs(jerks).max() <= J + TOL


def test_terminal_velocity_is_reached_with_zero_acceleration_then_held() -> None:
    seg, grid = grid_segments()
    end = seg.duration
    for dt in (0.0, 0.3, 5.0):
        _, v, a, j = seg.evaluate(end + dt)
        np.testing.assert_allclose(v, grid[:, 2], atol=1e-9)
        np.testing.assert_allclose(a, 0.0, atol=1e-9)
        np.testing.assert_allclose(j, 0.0, atol=0.0)


def test_initial_state_is_the_given_one() -> None:
    seg, grid = grid_segments()
    p, v, a, _ = seg.evaluate(np.zeros(len(grid)))
    np.testing.assert_allclose(p, 0.0)
    np.testing.assert_allclose(v, grid[:, 0])
    np.testing.assert_allclose(a, grid[:, 1])


def test_acceleration_above_the_limit_is_brought_back_within_it() -> None:
    for a0 in (9.5, -9.5):
        for vf in (-5.0, 0.0, 5.0):
            seg = velocity_change_segments(0.0, 0.0, a0, vf, limits=LIM)
            t = np.linspace(0.0, float(seg.duration) + 0.5, 4001)
            _, v, a, j = seg.evaluate(t)
            assert np.abs(a).max() <= abs(a0) + TOL
            assert np.abs(j).max() <= J + TOL
            # once back inside the limit it stays inside
            inside = np.flatnonzero(np.abs(a) <= A + TOL)
            assert (np.abs(a[inside[0] :]) <= A + TOL).all()
            assert v[-1] == pytest.approx(vf, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(
    v0=st.floats(-6.0, 6.0),
    a0=st.floats(-8.0, 8.0),
    vf=st.floats(-6.0, 6.0),
    soft=st.booleans(),
)
def test_any_change_respects_limits_and_ends_at_vf(
    v0: float, a0: float, vf: float, soft: bool
) -> None:
    lim = AxisLimits(j_max=J, a_max=A, j_soft=5.0 if soft else None, soft_dv=1.0)
    seg = velocity_change_segments(0.0, v0, a0, vf, limits=lim)
    t = np.linspace(0.0, float(seg.duration) + 0.2, 801)
    _, v, a, j = seg.evaluate(t)
    assert np.abs(j).max() <= J + TOL
    assert np.abs(a).max() <= A + TOL
    assert v[-1] == pytest.approx(vf, abs=1e-9)
    assert a[-1] == pytest.approx(0.0, abs=1e-9)


# --------------------------------------------------------------- phase structure
def test_one_two_and_three_phase_cases_are_all_exercised() -> None:
    cases = {
        # the current acceleration alone carries the axis to v_f: a0^2 / (2 j) = 0.8
        1: (0.0, 4.0, 0.8),
        2: (0.0, 0.0, 2.0),  # peak sqrt(j dv) = 4.5 < a_max
        3: (-5.0, 0.0, 5.0),  # peak sqrt(j dv) = 10 > a_max: coast at a_max
    }
    for expected, (v0, a0, vf) in cases.items():
        durations, _ = solve_velocity_change(v0, a0, vf, limits=LIM)
        assert phase_count(durations) == expected
    durations, _ = solve_velocity_change(2.0, 0.0, 2.0, limits=LIM)
    assert phase_count(durations) == 0
    counts = set(phase_count(solve_velocity_change(*GRID.T, limits=LIM)[0]).tolist())
    assert {0, 1, 2, 3} <= counts


def test_two_phase_closed_form_from_rest() -> None:
    """From (0, 0) to dv below a_max^2 / j: t1 = t3 = sqrt(dv / j), peak sqrt(j dv)."""
    durations, jerks = solve_velocity_change(0.0, 0.0, 3.0, limits=LIM)
    np.testing.assert_allclose(durations, [math.sqrt(0.3), 0.0, math.sqrt(0.3)])
    np.testing.assert_allclose(jerks, [J, 0.0, -J])


def test_three_phase_coast_is_at_a_max_for_the_right_time() -> None:
    """From (0, 0) to dv: ramps a_max / j, coast (dv - a_max^2 / j) / a_max."""
    dv = 9.0
    durations, _ = solve_velocity_change(0.0, 0.0, dv, limits=LIM)
    np.testing.assert_allclose(durations, [A / J, (dv - A * A / J) / A, A / J])


def test_remaining_profile_from_any_point_is_the_profile_from_there() -> None:
    """Time consistency: re-solving from a state on the profile gives the same future."""
    for v0, a0, vf in [(-5.0, 0.0, 5.0), (1.0, -3.0, 4.0), (0.0, 6.0, -2.0), (5.0, 0.0, 4.3)]:
        seg = velocity_change_segments(0.0, v0, a0, vf, limits=LIM)
        T = float(seg.duration)
        for frac in (0.1, 0.37, 0.5, 0.8):
            tm = frac * T
            p, v, a, _ = seg.evaluate(tm)
            again = velocity_change_segments(p, v, a, vf, limits=LIM)
            t = np.linspace(0.0, T - tm + 0.3, 301)
            np.testing.assert_allclose(
                again.evaluate(t)[0], seg.evaluate(t + tm)[0], atol=1e-9, rtol=0.0
            )


def test_soft_jerk_for_small_changes_only_when_it_cannot_overshoot() -> None:
    lim = AxisLimits(j_max=J, a_max=A, j_soft=5.0, soft_dv=1.0)
    _, jerks = solve_velocity_change(5.0, 0.0, 4.5, limits=lim)
    assert np.abs(jerks).max() == pytest.approx(5.0)
    _, jerks = solve_velocity_change(5.0, 0.0, 2.0, limits=lim)  # not small
    assert np.abs(jerks).max() == pytest.approx(J)
    # small dv but a large leftover acceleration: the soft jerk would overshoot by far
    _, jerks = solve_velocity_change(0.0, 6.0, 0.5, limits=lim)
    assert np.abs(jerks).max() == pytest.approx(J)


# ------------------------------------------------ agreement with numerical integration
def test_closed_form_agrees_with_numerical_integration_of_its_jerk() -> None:
    """Integrate the profile's own jerk(t) three times (trapezoid, 10 us steps)."""
    from scipy.integrate import cumulative_trapezoid

    rng = np.random.default_rng(1)
    cases = GRID[rng.choice(len(GRID), 40, replace=False)]
    cases = np.vstack([cases, [[0.0, 4.0, 0.8], [-5.0, 0.0, 5.0], [0.0, 9.5, 0.0]]])
    dt = 1e-5
    for v0, a0, vf in cases:
        seg = velocity_change_segments(0.3, v0, a0, vf, limits=LIM)
        t = np.arange(0.0, float(seg.duration) + 0.1, dt)
        p, v, a, j = seg.evaluate(t)
        a_num = a0 + cumulative_trapezoid(j, t, initial=0.0)
        v_num = v0 + cumulative_trapezoid(a_num, t, initial=0.0)
        p_num = 0.3 + cumulative_trapezoid(v_num, t, initial=0.0)
        np.testing.assert_allclose(a_num, a, atol=1e-3)
        np.testing.assert_allclose(v_num, v, atol=1e-3)
        np.testing.assert_allclose(p_num, p, atol=1e-3)


# --------------------------------------------------------- evaluation, three axes
def test_compiled_scalar_and_batch_evaluations_agree() -> None:
    rng = np.random.default_rng(2)
    p0, v0, a0 = rng.normal(size=3), rng.uniform(-5, 5, 3), rng.uniform(-6, 6, 3)
    vf = np.array([4.0, -2.0, 0.5])
    prim = Primitive.velocity_change(1.25, p0, v0, a0, vf, limits=LIM)
    times = np.linspace(1.0, prim.end_s + 1.0, 97)
    batch = np.stack(prim.evaluate(times), axis=1)  # (m, 4, 3)
    scalar = np.array([prim.state(t) for t in times])
    np.testing.assert_allclose(scalar[:, :3], batch[:, :3], atol=1e-12)
    # jerk may differ only exactly at a segment start (which side is taken)
    assert np.mean(np.isclose(scalar[:, 3], batch[:, 3])) > 0.95
    seg = velocity_change_segments(p0, v0, a0, np.stack([vf, -vf]), limits=LIM)
    cand = np.array([0, 1, 1, 0])
    trel = np.array([0.0, 0.4, 1.7, 3.0])
    pos = positions_at(seg.t, seg.p, seg.v, seg.a, seg.j, cand, trel)
    expected = seg.expand(0).evaluate(trel[:, None, None])[0][np.arange(4), cand]
    np.testing.assert_allclose(pos, expected)


def test_axes_are_independent_not_time_synchronised() -> None:
    prim = Primitive.velocity_change(
        0.0,
        np.zeros(3),
        np.array([5.0, 0.0, 0.0]),
        np.zeros(3),
        np.array([5.0, 2.5, 0.0]),
        limits=LIM,
    )
    ends = prim.segments.duration
    assert ends[0] == 0.0 and ends[1] == pytest.approx(2 * math.sqrt(0.25)) and ends[2] == 0.0
    np.testing.assert_allclose(prim.direction, [5.0, 2.5, 0.0] / np.hypot(5.0, 2.5))


def test_speed_bound_bounds_the_speed_tightly() -> None:
    seg, _ = grid_segments()
    _, (_, v, _, _) = dense(seg)
    vmax = np.abs(v).max(axis=1)
    bound = seg.speed_bound()
    assert (bound >= vmax - 1e-12).all()
    np.testing.assert_allclose(bound, vmax, atol=1e-3)


def test_translation_moves_positions_only() -> None:
    prim = Primitive.velocity_change(
        0.0, np.zeros(3), np.ones(3), np.zeros(3), np.array([5.0, 0, 0]), limits=LIM
    )
    moved = prim.translated(np.array([1.0, -2.0, 0.5]))
    for t in (0.0, 0.3, 2.0):
        np.testing.assert_allclose(moved.state(t)[0], prim.state(t)[0] + [1.0, -2.0, 0.5])
        np.testing.assert_allclose(moved.state(t)[1:], prim.state(t)[1:])


# ----------------------------------------------------------------- emergency stop
@pytest.mark.parametrize("v0", [0.5, 3.0, 5.0, 7.0])
def test_stop_reaches_rest_within_limits_and_closed_form_distance(v0: float) -> None:
    """From (v0, 0): symmetric S-curve, mean speed v0 / 2 over T (2 sqrt(v0/j) or
    v0/a + a/j), so the stopping distance is v0 T / 2."""
    a_stop = 8.0
    prim = Primitive.stop(
        0.0, np.zeros(3), np.array([v0, 0.0, 0.0]), np.zeros(3), a_stop=a_stop, j_max=J
    )
    T = 2.0 * math.sqrt(v0 / J) if v0 <= a_stop**2 / J else v0 / a_stop + a_stop / J
    assert prim.end_s == pytest.approx(T)
    p_end, v_end, a_end, _ = prim.state(prim.end_s + 1.0)
    assert p_end[0] == pytest.approx(0.5 * v0 * T, rel=1e-12)
    np.testing.assert_allclose(v_end, 0.0, atol=1e-12)
    np.testing.assert_allclose(a_end, 0.0, atol=1e-12)
    t = np.linspace(0.0, prim.end_s, 500)
    _, v, a, j = prim.evaluate(t)
    assert (np.abs(a) <= a_stop + TOL).all() and (np.abs(j) <= J + TOL).all()
    assert (np.diff(v[:, 0]) <= 1e-12).all()  # never speeds up


def test_stop_from_a_turning_state_stops_every_axis() -> None:
    prim = Primitive.stop(
        0.0,
        np.zeros(3),
        np.array([4.0, 3.0, -0.5]),
        np.array([-2.0, 5.0, 1.0]),
        a_stop=8.0,
        j_max=J,
    )
    _, v, a, _ = prim.state(prim.end_s)
    np.testing.assert_allclose(v, 0.0, atol=1e-9)
    np.testing.assert_allclose(a, 0.0, atol=1e-9)


# ----------------------------------------------------------------------- take-off
@pytest.mark.parametrize("height", [1.5, 0.4, 0.05, -0.7])
def test_takeoff_is_a_rest_to_rest_climb_to_the_altitude(height: float) -> None:
    start = np.array([1.0, -2.0, 0.3])
    prim = Primitive.takeoff(
        0.0, start, start[2] + height, wait_s=0.5, speed_mps=1.0, j_max=J, a_max=A
    )
    t = np.linspace(0.0, prim.end_s + 0.5, 3001)
    p, v, a, j = prim.evaluate(t)
    np.testing.assert_allclose(p[:, :2] - start[:2], 0.0)
    assert p[-1, 2] == pytest.approx(start[2] + height, abs=1e-9)
    np.testing.assert_allclose(p[t <= 0.5], np.broadcast_to(start, p[t <= 0.5].shape))
    dz = np.diff(p[:, 2]) * np.sign(height)
    assert (dz >= -1e-12).all()  # monotone
    assert np.abs(v[:, 2]).max() <= 1.0 + 1e-9
    assert np.abs(a).max() <= A + TOL and np.abs(j).max() <= J + TOL
    np.testing.assert_allclose(v[-1], 0.0, atol=1e-9)
    np.testing.assert_allclose(a[-1], 0.0, atol=1e-9)


def test_rest_to_rest_lowers_the_cruise_speed_when_the_move_is_short() -> None:
    for distance in (0.01, 0.2, 3.0):
        durations, jerks = rest_to_rest_phases(distance, speed_mps=4.0, j_max=J, a_max=A)
        seg = integrate_phases(0.0, 0.0, 0.0, durations, jerks)
        assert seg.p[-1] == pytest.approx(distance, rel=1e-9)
        assert seg.v[-1] == pytest.approx(0.0, abs=1e-12)
        assert seg.speed_bound() <= 4.0 + 1e-9


def test_hold_stays_put() -> None:
    prim = Primitive.hold(2.0, np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(prim.state(10.0)[0], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(prim.state(10.0)[1:], 0.0)


# ------------------------------------------------------------ stop along a path
@pytest.mark.parametrize(
    ("v0", "a0", "vf"),
    [
        ([5.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.5, 4.33, 0.0]),  # turning left at speed
        ([1.0, 0.5, 0.0], [4.0, 2.0, 0.0], [5.0, 0.0, 0.0]),  # accelerating
        ([4.0, -1.0, 0.2], [-1.0, 3.0, 0.0], [3.0, 4.0, 0.0]),
    ],
)
def test_path_stop_stays_on_the_path_and_comes_to_rest(v0, a0, vf) -> None:
    base = Primitive.velocity_change(
        0.0, np.zeros(3), np.array(v0), np.array(a0), np.array(vf), limits=LIM
    )
    t0 = 0.2
    stop = PathStop.along(base, t0, a_stop=8.0, j_max=J)
    # position, velocity and acceleration continue the base's
    np.testing.assert_allclose(stop.state(t0)[:3], base.state(t0)[:3], atol=1e-9)
    # on the base's path: every point of the stop is (nearly) a point of the base
    t = np.linspace(t0, stop.end_s + 0.5, 300)
    pts = stop.evaluate(t)[0]
    path = base.evaluate(np.linspace(t0, t0 + 5.0, 20001))[0]
    gap = np.min(np.linalg.norm(pts[:, None, :] - path[None, ::4, :], axis=2), axis=1)
    assert gap.max() < 4e-3  # the sampled path is 5 mm apart
    # at rest at the end, after the stopping distance along the path
    _, v_end, a_end, _ = stop.state(stop.end_s + 1.0)
    np.testing.assert_allclose(v_end, 0.0, atol=1e-9)
    np.testing.assert_allclose(a_end, 0.0, atol=1e-6)
    u0 = np.linalg.norm(base.state(t0)[1])
    a_t = base.state(t0)[1] @ base.state(t0)[2] / u0
    d = stopping_distance_along(u0, a_t, a_stop=8.0, j_max=J)
    travelled = np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))
    assert travelled == pytest.approx(d, rel=2e-3)
    assert stop.path_length_bound() == pytest.approx(d)
    # the speed along the path never rises above the stop's profile start + accel ramp
    speed = np.linalg.norm(stop.evaluate(t)[1], axis=1)
    assert (np.diff(speed[t > t0 + np.abs(a_t) / J + 1e-3]) <= 1e-6).all()
    moved = stop.translated(np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(moved.state(0.7)[0], stop.state(0.7)[0] + [1.0, 2.0, 3.0])


def test_stopping_distance_along_is_the_closed_form_from_zero_acceleration() -> None:
    for v in (0.5, 3.0, 5.0, 8.0):
        T = 2.0 * math.sqrt(v / J) if v <= 64.0 / J else v / 8.0 + 8.0 / J
        assert stopping_distance_along(v, a_stop=8.0, j_max=J) == pytest.approx(0.5 * v * T)
    # accelerating when the stop starts: longer
    assert stopping_distance_along(3.0, 4.0, a_stop=8.0, j_max=J) > stopping_distance_along(
        3.0, a_stop=8.0, j_max=J
    )


def test_path_stop_just_after_a_start_from_rest_has_a_bounded_jerk_feedforward() -> None:
    """Right after a start from rest the base's speed is nearly 0: the chain rule's jerk,
    which leaves out the change of |q1|, grew to hundreds of m/s^3 there (measured), while
    the stop's acceleration changes at tens; the feed-forward is capped."""
    # nearly at rest, turning hard: uncapped, the formula gives 156 m/s^3 here
    base = Primitive.velocity_change(
        0.0, np.zeros(3), np.array([0.3, -0.2, 0.0]), np.zeros(3), np.array([-1.0, 4.9, 0.0]),
        limits=LIM,
    )  # fmt: skip
    stop = PathStop.along(base, 0.2, a_stop=8.0, j_max=20.0)
    t = np.linspace(stop.t0_s, stop.end_s, 400)
    _, _, acc, jerk = stop.evaluate(t)
    assert np.linalg.norm(jerk, axis=1).max() <= STOP_JERK_FEEDFORWARD_MAX + 1e-9
    # the acceleration itself stays continuous and bounded (the cap touches only jerk)
    assert np.linalg.norm(np.diff(acc, axis=0), axis=1).max() < 0.5
