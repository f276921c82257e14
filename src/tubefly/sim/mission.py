"""Missions: references for the position loop when no planner flies.

A reference source gives the flat outputs (position, velocity, acceleration, jerk, snap
and yaw) at any time, continuously. The planner of the forest flights implements the
same :class:`ReferenceSource` contract.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from tubefly.sim.scenario import Mission, MissionKind
from tubefly.types import Reference


class ReferenceSource(Protocol):
    """Contract: ``reference(t)`` is defined for every t >= 0 and continuous in t."""

    def reference(self, t_s: float) -> Reference:
        """Flat outputs at time t."""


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


def make_reference_source(mission: Mission, start_m: np.ndarray) -> ReferenceSource:
    """The reference source of a mission."""
    if mission.kind is MissionKind.TRACK:
        return FigureEightMission(mission, start_m)
    return HoverMission(mission, start_m)
