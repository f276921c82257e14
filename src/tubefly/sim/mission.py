"""Missions: references for the position loop when no planner flies.

A reference source gives the flat outputs (position, velocity, acceleration, jerk, snap
and yaw) at any time, continuously. The planner of the forest flights implements the
same :class:`ReferenceSource` contract.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
from numba import njit

from tubefly.sim.scenario import Mission, MissionKind
from tubefly.types import Reference


class ReferenceSource(Protocol):
    """Contract: ``reference(t)`` is defined for every t >= 0 and continuous in t."""

    def reference(self, t_s: float) -> Reference:
        """Flat outputs at time t."""


@njit(cache=True)
def quintic_blend(tau: float) -> tuple[float, float, float, float, float]:
    """s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1] and its four derivatives.

    The minimum-jerk rest-to-rest profile: zero velocity and acceleration at both ends.
    """
    if tau <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    t2, t3 = tau * tau, tau * tau * tau
    return (
        10 * t3 - 15 * t3 * tau + 6 * t3 * t2,
        30 * t2 - 60 * t3 + 30 * t2 * t2,
        60 * tau - 180 * t2 + 120 * t3,
        60 - 360 * tau + 360 * t2,
        -360 + 720 * tau,
    )


class HoverMission:
    """Wait landed, climb to the hover altitude along a quintic, then hold."""

    def __init__(self, mission: Mission, start_m: np.ndarray) -> None:
        self.mission = mission
        self.start = np.asarray(start_m, dtype=float)

    def reference(self, t_s: float) -> Reference:
        """Flat outputs at t: vertical quintic climb from the start to the altitude."""
        m = self.mission
        tau = (t_s - m.wait_s) / m.climb_s
        s, ds, dds, ddds, dddds = quintic_blend(tau)
        h = m.altitude_m
        T = m.climb_s
        z = np.array([0.0, 0.0, 1.0])
        return Reference(
            position=self.start + z * (h * s),
            velocity=z * (h * ds / T),
            acceleration=z * (h * dds / T**2),
            jerk=z * (h * ddds / T**3),
            snap=z * (h * dddds / T**4),
            yaw=m.yaw_rad,
            yaw_rate=0.0,
        )


def chain_rule(f: tuple[Any, ...], th: tuple[float, ...]) -> tuple[Any, ...]:
    """Time derivatives 0..4 of f(theta(t)) (Faa di Bruno's formula).

    ``f``: f and its first four derivatives in theta (floats or arrays); ``th``: theta's
    time derivatives 1..4.
    """
    f0, f1, f2, f3, f4 = f
    t1, t2, t3, t4 = th
    return (
        f0,
        f1 * t1,
        f2 * t1**2 + f1 * t2,
        f3 * t1**3 + 3 * f2 * t1 * t2 + f1 * t3,
        f4 * t1**4 + 6 * f3 * t1**2 * t2 + f2 * (3 * t2**2 + 4 * t1 * t3) + f1 * t4,
    )


class FigureEightMission(HoverMission):
    """Take off and settle like hover, then a horizontal figure-eight at constant height.

    x = x0 + A_x sin(th), y = y0 + A_y sin(2 th); th_dot ramps from 0 to w along the
    quintic blend over ``ramp_s``, w chosen so the peak speed, sqrt(A_x^2 + 4 A_y^2) w at
    the crossing, is ``peak_speed_mps``. All derivatives up to snap are analytic.
    """

    def __init__(self, mission: Mission, start_m: np.ndarray) -> None:
        super().__init__(mission, start_m)
        ax, ay = mission.eight_amplitude_m
        self.omega = mission.peak_speed_mps / np.hypot(ax, 2.0 * ay)

    def _theta(self, t_s: float) -> tuple[float, float, float, float, float]:
        m = self.mission
        T, w = m.ramp_s, self.omega
        tt = t_s - m.tracking_start_s
        if tt <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        if tt >= T:
            return w * (0.5 * T + tt - T), w, 0.0, 0.0, 0.0
        tau = tt / T
        s, ds, dds, ddds, _ = quintic_blend(tau)
        integral = T * (2.5 * tau**4 - 3.0 * tau**5 + tau**6)  # of the blend over [0, tt]
        return w * integral, w * s, w * ds / T, w * dds / T**2, w * ddds / T**3

    def reference(self, t_s: float) -> Reference:
        """Climb (as hover), then the figure-eight."""
        base = super().reference(t_s)
        th = self._theta(t_s)
        if th[1] == 0.0:
            return base
        ax, ay = self.mission.eight_amplitude_m
        c, s = np.cos(th[0]), np.sin(th[0])
        c2, s2 = np.cos(2 * th[0]), np.sin(2 * th[0])
        x = chain_rule((ax * s, ax * c, -ax * s, -ax * c, ax * s), th[1:])
        y = chain_rule((ay * s2, 2 * ay * c2, -4 * ay * s2, -8 * ay * c2, 16 * ay * s2), th[1:])
        d = [np.array([x[k], y[k], 0.0]) for k in range(5)]
        return Reference(
            position=base.position + d[0],
            velocity=d[1],
            acceleration=d[2],
            jerk=d[3],
            snap=d[4],
            yaw=base.yaw,
            yaw_rate=0.0,
        )


# parameters of mission_table
(
    MP_WAIT,
    MP_CLIMB,
    MP_ALTITUDE,
    MP_YAW,
    MP_CLIMB2,
    MP_CLIMB3,
    MP_CLIMB4,
    MP_EIGHT_START,
    MP_RAMP,
    MP_RAMP2,
    MP_RAMP3,
    MP_OMEGA,
    MP_AX,
    MP_AY,
    MP_TWO,
) = range(15)
N_MP = 15


@njit(cache=True)
def _chain(
    f0: float, f1: float, f2: float, f3: float, f4: float, th: np.ndarray, two: float
) -> tuple[float, float, float, float, float]:
    """chain_rule, compiled.

    Python's ``x**2`` is libm's pow, which LLVM would turn into x * x (not always the
    same bits) for a literal 2: ``two`` comes in at run time.
    """
    t1, t2, t3, t4 = th[1], th[2], th[3], th[4]
    t1_2 = math.pow(t1, two)
    return (
        f0,
        f1 * t1,
        f2 * t1_2 + f1 * t2,
        f3 * math.pow(t1, 3.0) + 3 * f2 * t1 * t2 + f1 * t3,
        f4 * math.pow(t1, 4.0)
        + 6 * f3 * t1_2 * t2
        + f2 * (3 * math.pow(t2, two) + 4 * t1 * t3)
        + f1 * t4,
    )


@njit(cache=True)
def mission_table(
    track: bool, par: np.ndarray, start: np.ndarray, times: np.ndarray, out: np.ndarray
) -> None:
    """The hover (or, ``track``, figure-eight) reference at each of ``times`` into ``out``.

    Rows of 17: position, velocity, acceleration, jerk, snap (W), yaw, yaw rate; the same
    bits as :meth:`HoverMission.reference` and :meth:`FigureEightMission.reference`,
    operation by operation (``tests/unit/test_flight_kernel.py``). ``par``: ``MP_*``.
    """
    h, T = par[MP_ALTITUDE], par[MP_CLIMB]
    th = np.zeros(5)
    for i in range(times.shape[0]):
        t = times[i]
        r = out[i]
        s, ds, dds, ddds, dddds = quintic_blend((t - par[MP_WAIT]) / T)
        hs = h * s
        v = h * ds / T
        a = h * dds / par[MP_CLIMB2]
        j = h * ddds / par[MP_CLIMB3]
        sn = h * dddds / par[MP_CLIMB4]
        # z * value with z = (0, 0, 1), element by element as numpy does
        r[0], r[1], r[2] = start[0] + 0.0 * hs, start[1] + 0.0 * hs, start[2] + 1.0 * hs
        r[3], r[4], r[5] = 0.0 * v, 0.0 * v, 1.0 * v
        r[6], r[7], r[8] = 0.0 * a, 0.0 * a, 1.0 * a
        r[9], r[10], r[11] = 0.0 * j, 0.0 * j, 1.0 * j
        r[12], r[13], r[14] = 0.0 * sn, 0.0 * sn, 1.0 * sn
        r[15] = par[MP_YAW]
        r[16] = 0.0
        if not track:
            continue
        # FigureEightMission._theta
        R, w = par[MP_RAMP], par[MP_OMEGA]
        tt = t - par[MP_EIGHT_START]
        if tt <= 0.0:
            continue
        if tt >= R:
            th[0], th[1], th[2], th[3], th[4] = w * (0.5 * R + tt - R), w, 0.0, 0.0, 0.0
        else:
            tau = tt / R
            s, ds, dds, ddds, _ = quintic_blend(tau)
            integral = R * (
                2.5 * math.pow(tau, 4.0) - 3.0 * math.pow(tau, 5.0) + math.pow(tau, 6.0)
            )
            th[0], th[1] = w * integral, w * s
            th[2], th[3], th[4] = w * ds / R, w * dds / par[MP_RAMP2], w * ddds / par[MP_RAMP3]
        if th[1] == 0.0:
            continue
        ax, ay = par[MP_AX], par[MP_AY]
        c, sn0 = math.cos(th[0]), math.sin(th[0])
        c2, s2 = math.cos(2 * th[0]), math.sin(2 * th[0])
        x = _chain(ax * sn0, ax * c, -ax * sn0, -ax * c, ax * sn0, th, par[MP_TWO])
        y = _chain(ay * s2, 2 * ay * c2, -4 * ay * s2, -8 * ay * c2, 16 * ay * s2, th, par[MP_TWO])
        r[0], r[1], r[2] = r[0] + x[0], r[1] + y[0], r[2] + 0.0
        r[3], r[4], r[5] = x[1], y[1], 0.0
        r[6], r[7], r[8] = x[2], y[2], 0.0
        r[9], r[10], r[11] = x[3], y[3], 0.0
        r[12], r[13], r[14] = x[4], y[4], 0.0


def mission_parameters(source: ReferenceSource) -> tuple[bool, np.ndarray, np.ndarray] | None:
    """(track, parameters, start) of :func:`mission_table` for a mission, or None.

    None for any other reference source (a planner, a slowed clock, one of the caller's).
    """
    if type(source) not in (HoverMission, FigureEightMission):
        return None
    m = source.mission
    par = np.zeros(N_MP)
    T = m.climb_s
    par[MP_WAIT], par[MP_CLIMB], par[MP_ALTITUDE], par[MP_YAW] = (
        m.wait_s,
        T,
        m.altitude_m,
        m.yaw_rad,
    )
    # the powers as Python computes them (libm's pow)
    par[MP_CLIMB2], par[MP_CLIMB3], par[MP_CLIMB4] = T**2, T**3, T**4
    par[MP_TWO] = 2.0
    track = type(source) is FigureEightMission
    if track:
        R = m.ramp_s
        par[MP_EIGHT_START], par[MP_RAMP], par[MP_RAMP2], par[MP_RAMP3] = (
            m.tracking_start_s,
            R,
            R**2,
            R**3,
        )
        par[MP_OMEGA] = source.omega
        par[MP_AX], par[MP_AY] = m.eight_amplitude_m
    return track, par, source.start.astype(float)


def make_reference_source(mission: Mission, start_m: np.ndarray) -> ReferenceSource:
    """The reference source of a mission."""
    if mission.kind is MissionKind.TRACK:
        return FigureEightMission(mission, start_m)
    return HoverMission(mission, start_m)
