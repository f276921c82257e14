"""The data that flows between subsystems, as frozen dataclasses of numpy arrays.

Every field states its shape, unit and frame. Frames: world ``W`` (x toward the goal,
y left, z up), body ``B`` (x forward, y left, z up, thrust along +z). Quaternions are
Hamilton, scalar first ``[w, x, y, z]``, rotating body vectors into the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

GRAVITY_MPS2 = 9.81
"""Magnitude of gravity, m/s^2; the gravity vector is (0, 0, -GRAVITY_MPS2) in W."""


@dataclass(frozen=True, slots=True)
class State:
    """Rigid-body state of the vehicle (truth, or the flight software's estimate).

    position: (3,) m, W.  velocity: (3,) m/s, W.  quat: (4,) unit, B -> W, Hamilton,
    scalar first ``[w, x, y, z]``.  omega: (3,) rad/s, body rates in B.
    acceleration: (3,) m/s^2, W, the linear acceleration (CASC's prediction error uses
    it), or None when unknown: the flight controller then estimates it from the
    velocity (see :class:`tubefly.control.stack.FlightController`).
    """

    position: np.ndarray
    velocity: np.ndarray
    quat: np.ndarray
    omega: np.ndarray
    acceleration: np.ndarray | None = None


@dataclass(frozen=True, slots=True)
class Reference:
    """Flat outputs sent by the planner (or a mission) to the position loop.

    position (3,) m, velocity (3,) m/s, acceleration (3,) m/s^2, jerk (3,) m/s^3,
    snap (3,) m/s^4, all in W; yaw rad and yaw_rate rad/s about W z.
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    yaw: float
    yaw_rate: float


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One IMU sample.

    stamp_s: s, time of the measurement.  accel: (3,) m/s^2, specific force in B
    (reads (0, 0, +9.81) at rest, level).  gyro: (3,) rad/s, body rates in B.
    """

    stamp_s: float
    accel: np.ndarray
    gyro: np.ndarray


@dataclass(frozen=True, slots=True)
class PoseSample:
    """One pose measurement (stand-in for the paper's visual-inertial SLAM).

    stamp_s: s, time the pose refers to.  arrival_s: s, time it reaches the flight
    software (stamp + latency).  position: (3,) m, W.  quat: (4,) unit, B -> W.
    """

    stamp_s: float
    arrival_s: float
    position: np.ndarray
    quat: np.ndarray


class ActuatorMode(StrEnum):
    """What the vehicle receives from the flight controller (its actuator model).

    The thrust-gain estimate of an adaptive position loop (CASC's b^-1) enters the
    command in every mode: the command is what must be *asked for* so that a vehicle
    whose real gain differs from the nominal one produces the wrench it needs.
    """

    THROTTLES = "throttles"
    """Motor throttles in [0, 1] through the nominal linear map ``F = k * throttle``
    (``NominalVehicle.thrust_per_throttle_N``); the simulator's actuator."""
    ROTOR_THRUSTS = "rotor_thrusts"
    """One force per rotor, N (e.g. RotorPy's ``cmd_motor_thrusts``, or motor speeds
    through a nominal thrust coefficient)."""
    WRENCH = "wrench"
    """Collective thrust (N) and body moments (N m) (e.g. RotorPy's ``cmd_ctbm``, PX4's
    thrust and torque setpoints)."""


def _nan4() -> np.ndarray:
    return np.full(4, np.nan)


@dataclass(frozen=True, slots=True)
class Command:
    """What the flight controller sends to the vehicle, for every actuator mode.

    Motor order front-right, front-left, rear-left, rear-right (X frame; see
    :mod:`tubefly.conventions` for other orders).

    throttles: (4,) in [0, 1], the command in ``ActuatorMode.THROTTLES``; NaN in the
    other modes (there is no throttle map).
    thrust_N: collective thrust the command asks for, N, under the nominal actuator
    model: the sum of ``rotor_thrusts_N``. It carries the thrust-gain estimate (it is
    ``thrust_desired_N * b_inv_hat / b_inv_nominal`` unless a rotor limit cut it) and
    is the command to send in ``ActuatorMode.WRENCH``.
    moment_Nm: (3,) body moments the command asks for, N m, B (same model).
    rotor_thrusts_N: (4,) force asked of each rotor, N, under the nominal model (the
    command in ``ActuatorMode.ROTOR_THRUSTS``).
    output: the actuator mode the command was made for.
    thrust_desired_N, moment_desired_Nm: the wrench the controller wants the vehicle
    to *produce* (physical, N and N m, before the gain estimate and the rotor limits);
    for logs and comparisons, not to be sent.
    """

    throttles: np.ndarray
    thrust_N: float
    moment_Nm: np.ndarray
    rotor_thrusts_N: np.ndarray = field(default_factory=_nan4)
    output: ActuatorMode = ActuatorMode.THROTTLES
    thrust_desired_N: float = float("nan")
    moment_desired_Nm: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
