"""Faults beyond the budget: injected (truth), noticed and reacted to (flight software).

Injection (truth side; the ``[faults]`` table, :class:`~tubefly.sim.scenario.Faults`):

- a rotor that loses part of its thrust (and reaction torque) from a time on
  (:meth:`~tubefly.dynamics.plant.Plant.set_rotor_efficiency`);
- a gust added to the disturbance over an interval (:class:`GustDisturbance`), beyond
  the bound D the controller was designed for when large enough;
- a pose dropout (the pose sensor's own ``dropouts_s``) and single pose outliers;
- a step of the IMU's true biases (:meth:`~tubefly.sensing.imu.Imu.step_bias`).

:class:`FaultSchedule` applies the timed ones at their physics tick.

Noticing (flight software; the ``[monitor]`` table,
:class:`~tubefly.sim.scenario.MonitorConfig`): :class:`FaultMonitor` sees only what the
flight software sees. It raises an alarm when CASC's sliding variable, computed on the
estimate, leaves its boundary layer (|s_i| > Phi_i on some axis for ``persist_s``: the
tube's premise is gone, so its bound no longer holds; a controller without a tube has no
Phi to check) or when the observer reports DEGRADED (no accepted pose for a while). The
alarm clears after ``clear_s`` without either.

Reacting: with ``reaction = "slow"``, a hover or track mission's clock is slowed to a
stop while the alarm lasts (:class:`SlowDownReference`: the reference brakes smoothly
along its own path, its derivatives up to snap continuous) and brought back to speed
once the alarm has cleared. A flight that ends stopped by a standing alarm ends
``STOPPED``. World flights only report (the planner has its own stops).

The summary keys (:func:`FaultMonitor.summary`): ``faults`` (the kinds injected, comma
separated), ``fault_time_s`` (the first), ``alarm_cause`` (``sliding`` or ``observer``,
the first alarm's), ``alarm_time_s``, ``alarm_latency_s`` (first alarm after the first
fault minus that fault's time), ``alarms`` (count), ``alarm_total_s``, ``reaction`` and
``mission_delay_s`` (mission time lost to slowing down).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from tubefly.dynamics.disturbance import Disturbance
from tubefly.dynamics.plant import Plant
from tubefly.sensing.imu import Imu
from tubefly.sim.mission import ReferenceSource, chain_rule, quintic_blend
from tubefly.sim.scenario import Faults, MissionKind, MonitorConfig, MonitorReaction, Scenario
from tubefly.types import Reference

__all__ = [
    "FaultMonitor",
    "FaultSchedule",
    "GustDisturbance",
    "SlowDownReference",
]

NEVER = 2**62
"""A tick that never comes."""


class GustDisturbance:
    """A base disturbance plus gusts: ``vector_mps2`` over [t_s, t_s + duration_s) each."""

    def __init__(self, base: Disturbance, faults: Faults) -> None:
        self.base = base
        self._gusts = [
            (g.t_s, g.t_s + g.duration_s, np.asarray(g.vector_mps2, dtype=float))
            for g in faults.gusts
        ]

    def sample(self, t_s: float, position_m: np.ndarray) -> np.ndarray:
        """d(t, r) of the base plus the gusts active at t, W, m/s^2."""
        d = self.base.sample(t_s, position_m)
        for a, b, vec in self._gusts:
            if a <= t_s < b:
                d = d + vec
        return d

    def sample_many(self, t_s: np.ndarray) -> np.ndarray:
        """The same at each time of ``t_s`` (s, (n,)), (n, 3)."""
        t = np.asarray(t_s, dtype=float)
        d = np.array(self.base.sample_many(t), dtype=float)
        for a, b, vec in self._gusts:
            d[(t >= a) & (t < b)] += vec
        return d


class FaultSchedule:
    """The timed truth faults (rotor losses, IMU bias steps), applied at their tick.

    ``next_tick`` is the physics tick of the next event (:data:`NEVER` when none is
    left), so the loop pays one integer comparison per tick.
    """

    def __init__(self, faults: Faults, physics_hz: float, plant: Plant, imu: Imu) -> None:
        events: list[tuple[int, Callable[[], None]]] = []
        for loss in faults.rotor_losses:
            events.append(
                (
                    math.ceil(loss.t_s * physics_hz - 1e-9),
                    lambda r=loss.rotor, f=loss.fraction: plant.set_rotor_efficiency(r, 1.0 - f),
                )
            )
        for step in faults.imu_bias_steps:
            events.append(
                (
                    math.ceil(step.t_s * physics_hz - 1e-9),
                    lambda s=step: imu.step_bias(np.array(s.accel_mps2), np.array(s.gyro_radps)),
                )
            )
        self._events = sorted(events, key=lambda e: e[0])
        self.next_tick = self._events[0][0] if self._events else NEVER

    def apply(self, tick: int) -> None:
        """Apply every event due at or before ``tick``."""
        while self._events and self._events[0][0] <= tick:
            self._events.pop(0)[1]()
        self.next_tick = self._events[0][0] if self._events else NEVER


class SlowDownReference:
    """A reference source whose clock can be slowed to a stop and brought back.

    The mission time tau runs at the rate r(t) = d tau / dt in [0, 1]; a change of rate
    follows the quintic blend over ``ramp_s`` (r, r_dot, r_ddot continuous), so the
    reference, p(tau(t)), keeps continuous derivatives up to snap (chain rule). At r = 0
    the reference holds still: the vehicle has braked along its path to a hover. A new
    target rate given during a ramp waits for the ramp to end.
    """

    def __init__(self, inner: ReferenceSource, ramp_s: float) -> None:
        self.inner = inner
        self.ramp_s = float(ramp_s)
        self._t0 = 0.0  # start of the current segment
        self._tau0 = 0.0  # tau at _t0
        self._r0 = 1.0  # rate at _t0
        self._r1 = 1.0  # rate at the segment's end (equal to _r0: constant rate)
        self._pending: float | None = None

    @property
    def rate(self) -> float:
        """The rate the clock is heading for (0: stopping or stopped; 1: full speed)."""
        return self._r1 if self._pending is None else self._pending

    def _ramping(self, t: float) -> bool:
        return self._r1 != self._r0 and t < self._t0 + self.ramp_s

    def _advance(self, t: float) -> None:
        """Close a finished ramp (and start a waiting one) at or before ``t``."""
        while self._r1 != self._r0 and t >= self._t0 + self.ramp_s:
            end = self._t0 + self.ramp_s
            self._tau0 += self.ramp_s * 0.5 * (self._r0 + self._r1)
            self._t0, self._r0 = end, self._r1
            if self._pending is not None and self._pending != self._r0:
                self._r1, self._pending = self._pending, None
            else:
                self._pending = None

    def set_rate(self, t: float, rate: float) -> None:
        """Head for clock rate ``rate`` (0 or 1) from time ``t`` (s)."""
        self._advance(t)
        if self._ramping(t):
            self._pending = rate
            return
        if rate == self._r0:
            self._pending = None
            return
        self._tau0 += self._r0 * (t - self._t0)
        self._t0, self._r1, self._pending = t, rate, None

    def tau(self, t: float) -> tuple[float, float, float, float, float]:
        """Mission time at t and its time derivatives 1..4."""
        self._advance(t)
        dt = t - self._t0
        if not self._ramping(t):
            return self._tau0 + self._r0 * dt, self._r0, 0.0, 0.0, 0.0
        T, dr = self.ramp_s, self._r1 - self._r0
        u = dt / T
        s, ds, dds, ddds, _ = quintic_blend(u)
        integral = T * (2.5 * u**4 - 3.0 * u**5 + u**6)  # of the blend over [0, dt]
        return (
            self._tau0 + self._r0 * dt + dr * integral,
            self._r0 + dr * s,
            dr * ds / T,
            dr * dds / T**2,
            dr * ddds / T**3,
        )

    def delay_s(self, t: float) -> float:
        """Mission time lost so far: t - tau(t), s."""
        return t - self.tau(t)[0]

    def reference(self, t_s: float) -> Reference:
        """The inner reference at mission time tau(t), differentiated through tau."""
        if self._r0 == 1.0 and self._r1 == 1.0 and self._pending is None:  # full speed
            return self.inner.reference(self._tau0 + (t_s - self._t0))
        th = self.tau(t_s)
        if th[1] == 1.0 and th[2] == 0.0:
            return self.inner.reference(th[0])
        ref = self.inner.reference(th[0])
        f = (ref.position, ref.velocity, ref.acceleration, ref.jerk, ref.snap)
        p, v, a, j, sn = chain_rule(f, th[1:])
        return Reference(
            position=p,
            velocity=v,
            acceleration=a,
            jerk=j,
            snap=sn,
            yaw=ref.yaw,
            yaw_rate=ref.yaw_rate * th[1],
        )


class FaultMonitor:
    """The flight software's fault monitor (module docstring); runs at the log rate."""

    def __init__(
        self,
        scenario: Scenario,
        sample_hz: float,
        reference: SlowDownReference | None,
    ) -> None:
        cfg: MonitorConfig = scenario.monitor
        self.config = cfg
        self.persist_n = max(1, math.ceil(cfg.persist_s * sample_hz - 1e-9))
        self.clear_s = cfg.clear_s
        self.reference = reference
        self.fault_starts = scenario.faults.start_times()
        self.active = False
        self.cause: str | None = None
        self.first_cause: str | None = None
        self.first_time_s: float | None = None
        self.first_after_fault_s: float | None = None
        self.count = 0
        self.total_s = 0.0
        self._since: float | None = None
        self._over = 0
        self._last_bad_s = -math.inf
        self._last_t: float | None = None

    def update(self, t: float, outside_layer: bool | None, degraded: bool) -> None:
        """One sample at time ``t`` (s).

        ``outside_layer``: whether CASC's s on the estimate is outside its boundary layer
        (None without a tube); ``degraded``: whether the observer reports DEGRADED.
        """
        if self.active and self._last_t is not None:
            self.total_s += t - self._last_t
        self._last_t = t
        self._over = self._over + 1 if outside_layer else 0
        cause = None
        if degraded:
            cause = "observer"
        elif self._over >= self.persist_n:
            cause = "sliding"
        if cause is not None:
            self._last_bad_s = t
            if not self.active:
                self._raise(t, cause)
        elif self.active and t - self._last_bad_s >= self.clear_s:
            self.active = False
            self.cause = None
            if self.reference is not None:
                self.reference.set_rate(t, 1.0)

    def _raise(self, t: float, cause: str) -> None:
        self.active, self.cause = True, cause
        self.count += 1
        if self.first_time_s is None:
            self.first_time_s, self.first_cause = t, cause
        if self.first_after_fault_s is None and self.fault_starts and t >= self.fault_starts[0][1]:
            self.first_after_fault_s = t
        if self.reference is not None:
            self.reference.set_rate(t, 0.0)

    @property
    def stopped(self) -> bool:
        """Whether the reaction holds the mission stopped (an alarm stands)."""
        return self.active and self.reference is not None

    def summary(self, t_end: float) -> dict[str, Any]:
        """The summary keys (module docstring)."""
        first_fault = self.fault_starts[0][1] if self.fault_starts else None
        kinds = sorted({k for k, _ in self.fault_starts})
        latency = None
        if first_fault is not None and self.first_after_fault_s is not None:
            latency = round(self.first_after_fault_s - first_fault, 4)
        return {
            "faults": ",".join(kinds) if kinds else None,
            "fault_time_s": None if first_fault is None else round(first_fault, 4),
            "alarm_cause": self.first_cause,
            "alarm_time_s": None if self.first_time_s is None else round(self.first_time_s, 4),
            "alarm_latency_s": latency,
            "alarms": self.count,
            "alarm_total_s": round(self.total_s, 4),
            "reaction": self.config.reaction.value
            if self.reference is not None
            else MonitorReaction.NONE.value,
            "mission_delay_s": None
            if self.reference is None
            else round(self.reference.delay_s(t_end), 4),
        }


def reacts(scenario: Scenario) -> bool:
    """Whether the monitor's reaction moves this scenario's reference (hover and track)."""
    return (
        scenario.monitor.reaction is MonitorReaction.SLOW
        and scenario.mission.kind is not MissionKind.WORLD
    )
