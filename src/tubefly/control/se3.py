"""Geometric tracking control on SE(3) (Lee, Leok, McClamroch, CDC 2010).

The baseline most simulators of this field ship. Position part (their eq. 15-16 in our
notation, per unit mass): a = -k_x e_x - k_v e_v + g e_3 + a_ref, with e_x = r - r_d and
e_v = r_dot - r_dot_d; the collective thrust is m a . R e_3. Attitude part (their eq. 17):

    M = -k_R e_R - k_W e_W + W x J W - J (W^ R^T R_d W_d - R^T R_d W_d_dot),
    e_R = 1/2 (R_d^T R - R^T R_d)^v,    e_W = W - R^T R_d W_d.

Nominal thrust map and mass, no drag model, no integral, no tube. Gains (not in the
paper): k_x = 6, 6, 7 1/s^2 and k_v = 4.5, 4.5, 5 1/s, the PID baseline's, so the two
differ only by the integral and the attitude law; k_R = 450 J, k_W = 45 J (closed-loop
attitude poles at 15 and 30 rad/s, those of the sliding attitude loop's roll and pitch).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from tubefly.control.pid import pd_poles_radps
from tubefly.params import NominalVehicle
from tubefly.rotation import quat_to_rotmat
from tubefly.types import GRAVITY_MPS2, Reference, State

GT0 = {"gt": 0.0}  # field metadata read by the factory's validation: value > 0


@dataclass(frozen=True)
class Se3Gains:
    """k_x (1/s^2), k_v (1/s) per world axis; attitude gains as multiples of J (1/s^2, 1/s).

    Lee et al.'s k_x, k_v, k_R, k_W (k_R = k_R_per_J * J_ii, k_W = k_W_per_J * J_ii per body
    axis). Validated (and coerced) by ``make_flight_controller``.
    """

    k_x: np.ndarray = field(default_factory=lambda: np.array([6.0, 6.0, 7.0]), metadata=GT0)
    k_v: np.ndarray = field(default_factory=lambda: np.array([4.5, 4.5, 5.0]), metadata=GT0)
    k_R_per_J: np.ndarray = field(
        default_factory=lambda: np.array([450.0, 450.0, 32.0]), metadata=GT0
    )
    k_W_per_J: np.ndarray = field(
        default_factory=lambda: np.array([45.0, 45.0, 12.0]), metadata=GT0
    )

    def check(self, prefix: str = "gains") -> None:
        """No combination of valid values is refused."""

    def fastest_pole_radps(self) -> tuple[str, float]:
        """(name, rad/s) of the fastest closed-loop pole, position or attitude."""
        poles = {
            "k_x/k_v": float(np.max(pd_poles_radps(self.k_x, self.k_v))),
            "k_R_per_J/k_W_per_J": float(np.max(pd_poles_radps(self.k_R_per_J, self.k_W_per_J))),
        }
        name = max(poles, key=poles.__getitem__)
        return name, poles[name]


@njit(cache=True)
def _vee(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


@njit(cache=True)
def geometric_attitude_control(
    q: np.ndarray,
    omega: np.ndarray,
    q_d: np.ndarray,
    omega_d: np.ndarray,
    alpha_d: np.ndarray,
    inertia: np.ndarray,
    k_R: np.ndarray,
    k_W: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Lee's attitude law on SO(3): body moment (3,) N m and e_R (3,).

    omega_d and alpha_d are in the desired body frame; k_R, k_W are (3,) gains in N m.
    """
    R = quat_to_rotmat(q)
    Rd = quat_to_rotmat(q_d)
    e_R = 0.5 * _vee(Rd.T @ R - R.T @ Rd)
    RtRd = R.T @ Rd
    w_d = RtRd @ omega_d
    e_W = omega - w_d
    Jw = inertia @ omega
    gyro = np.array(
        [
            omega[1] * Jw[2] - omega[2] * Jw[1],
            omega[2] * Jw[0] - omega[0] * Jw[2],
            omega[0] * Jw[1] - omega[1] * Jw[0],
        ]
    )
    w_hat_wd = np.array(
        [
            omega[1] * w_d[2] - omega[2] * w_d[1],
            omega[2] * w_d[0] - omega[0] * w_d[2],
            omega[0] * w_d[1] - omega[1] * w_d[0],
        ]
    )
    moment = -k_R * e_R - k_W * e_W + gyro - inertia @ (w_hat_wd - RtRd @ alpha_d)
    return moment, e_R


class Se3PositionLoop:
    """Lee et al.'s position law; the stack pairs it with their attitude law."""

    name = "se3"
    attitude_law = "geometric"

    def __init__(
        self,
        nominal: NominalVehicle,
        gains: Se3Gains | None = None,
        *,
        thrust_per_command_N: float | None = None,
    ) -> None:
        self.gains = gains or Se3Gains()
        if thrust_per_command_N is None:
            thrust_per_command_N = nominal.command_map("throttles")[0]
        self.thrust_per_command_N = float(thrust_per_command_N)
        self.k_hat = self.thrust_per_command_N
        J = np.diag(nominal.inertia)
        self.k_R = self.gains.k_R_per_J * J
        self.k_W = self.gains.k_W_per_J * J

    def step(
        self, t_s: float, est: State, ref: Reference, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """A = -k_x e_x - k_v e_v + g e_3 + a_ref (per unit mass)."""
        g = self.gains
        a = -g.k_x * (est.position - ref.position) - g.k_v * (est.velocity - ref.velocity)
        a = a + ref.acceleration
        a[2] += GRAVITY_MPS2
        return a, ref.jerk, ref.snap, self.k_hat

    def reset(self) -> None:
        """Nothing to reset: the law has no internal state."""

    def bound_m(self) -> np.ndarray | None:
        """No tube."""
        return None

    def set_phi(self, phi: np.ndarray) -> None:
        """No boundary layer: ignored."""

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Nothing of its own to log."""
        return {}
