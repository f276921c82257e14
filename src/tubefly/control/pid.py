"""PID position loop: the paper's baseline (Sec. VIII-A).

a = a_ref + Kp (r_ref - r) + Kd (v_ref - v) + Ki integral(r_ref - r) + g z_W: the desired
specific thrust (m/s^2, W), with the nominal thrust map and no drag model. The integral
is clamped (anti-windup) so that |Ki * integral| <= 3 m/s^2 per axis, enough to
cancel a 25 % thrust-map error at hover (2.45 m/s^2).
Default gains (Kp = 6, 6, 7 1/s^2; Kd = 4.5, 4.5, 5 1/s, closed-loop poles near 2.2 and
2.3 rad/s): not from a published source; the paper gives no PID gains. They stand for
the paper's baseline by measurement: in world 1 (sinusoidal and step crosswind) this PID
peaks at about 0.5 m of horizontal error and crashes, as the paper's did (it reports
0.3-0.4 m), so it is somewhat weaker than the authors' PID. For comparison, PX4's
defaults (MPC_XY_P = 0.95 1/s times MPC_XY_VEL_P_ACC = 1.8 1/s) make a softer loop still
(Kp = 1.7 1/s^2, Kd = 1.8 1/s). The fair baseline is the bandwidth-matched PID
(:func:`bandwidth_matched_gains`, ``pid-matched``), with CASC's closed-loop poles. The
small integral gain Ki is not in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from tubefly.types import GRAVITY_MPS2


def pd_poles_radps(kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """|roots| of s^2 + kd s + kp per axis, rad/s: the closed-loop poles of a PD loop."""
    kp, kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
    disc = np.sqrt((kd * kd - 4.0 * kp).astype(complex))
    return np.maximum(np.abs((-kd + disc) / 2.0), np.abs((-kd - disc) / 2.0))


@dataclass(frozen=True)
class PidGains:
    """Per-axis (x, y, z) gains: kp 1/s^2, kd 1/s, ki 1/s^3; integral clamp in m/s^2.

    Not in paper (the defaults and what they stand for: the module docstring). Validated
    (and coerced from lists or one number) by ``make_flight_controller``.
    """

    kp: np.ndarray = field(default_factory=lambda: np.array([6.0, 6.0, 7.0]), metadata={"gt": 0})
    kd: np.ndarray = field(default_factory=lambda: np.array([4.5, 4.5, 5.0]), metadata={"gt": 0})
    ki: np.ndarray = field(default_factory=lambda: np.array([0.5, 0.5, 1.0]), metadata={"ge": 0})
    integral_accel_limit_mps2: float = field(default=3.0, metadata={"ge": 0})

    def check(self, prefix: str = "gains") -> None:
        """No combination of valid values is refused."""

    def fastest_pole_radps(self) -> tuple[str, float]:
        """(name, rad/s) of the fastest closed-loop pole of the PD part."""
        return "kp/kd", float(np.max(pd_poles_radps(self.kp, self.kd)))


@njit(cache=True)
def pid_position(
    position: np.ndarray,
    velocity: np.ndarray,
    ref_position: np.ndarray,
    ref_velocity: np.ndarray,
    ref_acceleration: np.ndarray,
    integral: np.ndarray,
    dt: float,
    kp: np.ndarray,
    kd: np.ndarray,
    ki: np.ndarray,
    integral_accel_limit: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(desired specific thrust (3,) m/s^2 W, next integral (3,) m s)."""
    e = ref_position - position
    e_dot = ref_velocity - velocity
    nxt = integral + e * dt
    for i in range(3):
        if ki[i] > 0.0:
            lim = integral_accel_limit / ki[i]
            nxt[i] = min(max(nxt[i], -lim), lim)
    a = ref_acceleration + kp * e + kd * e_dot + ki * nxt
    a[2] += GRAVITY_MPS2
    return a, nxt


def bandwidth_matched_gains(
    lam: float | np.ndarray, k_over_phi: float | np.ndarray, ki: float = 0.5
) -> PidGains:
    """PID gains with CASC's closed-loop poles (not in paper; the fair baseline).

    Inside the boundary layer CASC obeys s_dot = -(K/Phi) s and x~_dot = -lambda x~ + s,
    i.e. x~'' + (lambda + K/Phi) x~' + lambda K/Phi x~ = 0: poles at -lambda and -K/Phi.
    A PD with Kp = lambda K/Phi and Kd = lambda + K/Phi has the same poles. ``lam`` and
    ``k_over_phi`` are per axis (or one number for all): the factory passes CASC's
    lambda and its layer pole (``CascGains.layer_pole_radps``: the budget's K over Phi,
    capped by the bandwidth limit, which binds in flight): 3 and 10 rad/s horizontally,
    3 and 8 rad/s vertically, so Kp = 30, 30, 24 1/s^2 and Kd = 13, 13, 11 1/s.
    """
    lam = np.broadcast_to(np.asarray(lam, dtype=float), (3,))
    w = np.broadcast_to(np.asarray(k_over_phi, dtype=float), (3,))
    return PidGains(kp=lam * w, kd=lam + w, ki=np.full(3, ki))
