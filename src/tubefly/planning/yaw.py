"""Step 9 of the cycle: the yaw reference, toward the direction of motion, rate-limited."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tubefly.planning.config import PlannerConfig
from tubefly.rotation import wrap_angle


@dataclass(frozen=True)
class YawSegment:
    """Yaw reference from ``t0_s``: ``yaw0 + rate (min(t, t_stop_s) - t0_s)``.

    Attributes: t0_s s, yaw0_rad rad, rate_radps rad/s, t_stop_s s.
    """

    t0_s: float
    yaw0_rad: float
    rate_radps: float = 0.0
    t_stop_s: float = -math.inf

    def at(self, t_s: float) -> tuple[float, float]:
        """``(yaw rad, yaw rate rad/s)`` at ``t_s`` (s)."""
        if t_s < self.t_stop_s:
            return self.yaw0_rad + self.rate_radps * (t_s - self.t0_s), self.rate_radps
        return self.yaw0_rad + self.rate_radps * max(self.t_stop_s - self.t0_s, 0.0), 0.0


def yaw_segment(
    t_s: float, yaw_now: float, velocity: np.ndarray, config: PlannerConfig
) -> YawSegment:
    """Yaw toward the direction of motion, rate-limited (RTIP.md: 1 rad/s).

    Heading target: that of the reference velocity ((3,) m/s, W) when its horizontal
    speed exceeds ``yaw_min_speed_mps``, else hold. Rate
    ``clip(yaw_gain * error, +-yaw_rate_max)``, held until the target is reached (yaw is
    continuous; its rate is piecewise constant). Yaw is unwrapped (it may leave
    [-pi, pi]).
    """
    if math.hypot(velocity[0], velocity[1]) < config.yaw_min_speed_mps:
        return YawSegment(t_s, yaw_now)
    err = wrap_angle(math.atan2(velocity[1], velocity[0]) - yaw_now)
    rate = max(
        -config.yaw_rate_max_radps, min(config.yaw_rate_max_radps, config.yaw_gain_per_s * err)
    )
    if abs(rate) < 1e-12:
        return YawSegment(t_s, yaw_now)
    return YawSegment(t_s, yaw_now, rate, t_s + err / rate)
