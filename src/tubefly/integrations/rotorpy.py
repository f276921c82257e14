"""Fly any tubefly flight controller inside RotorPy (``pip install tubefly[rotorpy]``).

:class:`RotorPyController` has RotorPy's controller interface, ``update(t, state,
flat_output) -> control dict``, so it drops into ``rotorpy.environments.Environment``
(or ``rotorpy.simulate.simulate``) wherever ``SE3Control`` goes. It returns every key
RotorPy's control abstractions and its plotting read (see :meth:`RotorPyController.update`);
the ``Multirotor``'s ``control_abstraction`` picks the one that reaches the rotors.

Conventions at this boundary (checked against RotorPy 3.0's ``Multirotor`` and
``SE3Control``): RotorPy's world is z up and its body frame x forward, z along the
thrust (FLU), like tubefly's, so positions, velocities, body rates and moments pass
unchanged; its quaternions are scalar last ``[x, y, z, w]`` (scipy's), converted here;
its rotor order is that of ``quad_params['rotor_pos']`` (r1..r4: FL, FR, RR, RL for the
Hummingbird), read from the parameters and mapped to tubefly's FR, FL, RL, RR.

RotorPy's state has no acceleration: the controller estimates it from the velocity
(``FlightController``'s :class:`~tubefly.control.stack.AccelerationEstimate`).

This module imports nothing from RotorPy; the parameters are RotorPy's ``quad_params``
dictionaries (e.g. ``rotorpy.vehicles.hummingbird_params.quad_params``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from tubefly.control.factory import ControllerKind, make_flight_controller
from tubefly.control.stack import FlightController
from tubefly.conventions import (
    TUBEFLY_MOTORS,
    motor_permutation,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)
from tubefly.errors import ConfigError
from tubefly.params import MOTOR_SPIN, NominalVehicle
from tubefly.types import ActuatorMode, Reference, State

ROTORPY_ABSTRACTIONS = {
    "cmd_motor_speeds": ActuatorMode.ROTOR_THRUSTS,
    "cmd_motor_thrusts": ActuatorMode.ROTOR_THRUSTS,
    "cmd_ctbm": ActuatorMode.WRENCH,
    "cmd_ctbr": ActuatorMode.WRENCH,
    "cmd_ctatt": ActuatorMode.WRENCH,
    "cmd_acc": ActuatorMode.WRENCH,
}
"""The tubefly actuator mode whose command each RotorPy control abstraction carries."""


def rotor_corners(quad_params: Mapping[str, Any]) -> tuple[str, ...]:
    """The corner ("FR", "FL", "RL", "RR") of each rotor, in RotorPy's order.

    Read from the signs of ``quad_params['rotor_pos']`` (x forward, y left); refused
    (:class:`ConfigError`) unless it is an X quadrotor with one rotor per quadrant whose
    ``rotor_directions`` match tubefly's spins (``-MOTOR_SPIN`` in RotorPy's sign).
    """
    pos = [np.asarray(r, dtype=float) for r in quad_params["rotor_pos"].values()]
    if len(pos) != 4 or any(abs(p[0]) < 1e-9 or abs(p[1]) < 1e-9 for p in pos):
        raise ConfigError("quad_params.rotor_pos: tubefly flies X quadrotors (4 rotors)")
    corners = tuple(("F" if p[0] > 0 else "R") + ("L" if p[1] > 0 else "R") for p in pos)
    if sorted(corners) != sorted(TUBEFLY_MOTORS):
        raise ConfigError(f"quad_params.rotor_pos: one rotor per quadrant needed (got {corners})")
    directions = np.asarray(quad_params["rotor_directions"], dtype=float)
    expected = -MOTOR_SPIN[motor_permutation(TUBEFLY_MOTORS, corners)]
    if not np.array_equal(np.sign(directions), expected):
        raise ConfigError(
            f"quad_params.rotor_directions: tubefly's spins in this order are {expected} "
            f"(got {directions}); mirror the vehicle or reorder its rotors"
        )
    return corners


def nominal_from_quad_params(
    quad_params: Mapping[str, Any],
    *,
    drag_known: bool = False,
    radius_m: float | None = None,
) -> NominalVehicle:
    """A tubefly :class:`NominalVehicle` from a RotorPy ``quad_params`` dictionary.

    Mass (kg) and inertia (kg m^2, B) as given; arm length = |rotor_pos r1| (m); yaw
    torque coefficient = k_m / k_eta (m); the rotor limit k_eta * rotor_speed_max^2 (N);
    no throttle map (RotorPy takes rotor speeds, thrusts or a wrench). Drag: RotorPy's
    parasitic c_D (N/(m/s)^2, body axes) becomes tubefly's c = c_D / m (1/m, read as world
    axes) if ``drag_known``, else zero. ``radius_m`` (collision sphere, m) defaults to
    arm length + rotor radius. Pass deliberately wrong parameters to model a mismatch.
    """
    qp = quad_params
    arm = float(np.linalg.norm(np.asarray(qp["rotor_pos"]["r1"], dtype=float)[:2]))
    mass = float(qp["mass"])
    inertia = (
        (qp["Ixx"], qp["Ixy"], qp["Ixz"]),
        (qp["Ixy"], qp["Iyy"], qp["Iyz"]),
        (qp["Ixz"], qp["Iyz"], qp["Izz"]),
    )
    drag = (0.0, 0.0, 0.0)
    if drag_known:
        drag = tuple(float(qp.get(k, 0.0)) / mass for k in ("c_Dx", "c_Dy", "c_Dz"))
    k_eta = float(qp["k_eta"])
    return NominalVehicle(
        mass_kg=mass,
        inertia_kgm2=tuple(tuple(float(v) for v in row) for row in inertia),
        arm_length_m=arm,
        yaw_torque_coefficient_m=float(qp["k_m"]) / k_eta,
        drag_coefficient_per_m=drag,
        radius_m=radius_m if radius_m is not None else arm + float(qp.get("rotor_radius", 0.0)),
        max_rotor_thrust_N=k_eta * float(qp["rotor_speed_max"]) ** 2,
    )


class RotorPyController:
    """A tubefly :class:`FlightController` with RotorPy's controller interface.

    Args:
        controller: built with ``output="rotor_thrusts"`` or ``"wrench"`` (RotorPy has no
            throttle map), e.g. by :meth:`from_quad_params`.
        quad_params: the *nominal* RotorPy parameters: the rotor order, and ``k_eta``
            (N/(rad/s)^2) to turn rotor thrusts into ``cmd_motor_speeds``.
        reset_on_rewind: if true, a time earlier than the last call's (a new
            ``Environment.run`` with the same controller) resets the controller first;
            otherwise it is refused (``ControllerInputError``).
    """

    def __init__(
        self,
        controller: FlightController,
        quad_params: Mapping[str, Any],
        *,
        reset_on_rewind: bool = False,
    ) -> None:
        if controller.output is ActuatorMode.THROTTLES:
            raise ConfigError(
                "output: RotorPy takes rotor speeds, rotor thrusts or a wrench; build the "
                "controller with output='rotor_thrusts' or 'wrench'"
            )
        self.controller = controller
        self.k_eta_nominal = float(quad_params["k_eta"])
        self.rotor_speed_max = float(quad_params.get("rotor_speed_max", np.inf))
        self.corners = rotor_corners(quad_params)
        self._to_rotorpy = motor_permutation(TUBEFLY_MOTORS, self.corners)
        self.reset_on_rewind = reset_on_rewind
        self._last_t: float | None = None

    @classmethod
    def from_quad_params(
        cls,
        kind: ControllerKind | str,
        quad_params: Mapping[str, Any],
        *,
        gains: Any = None,
        rate_hz: float = 500.0,
        output: ActuatorMode | str = ActuatorMode.ROTOR_THRUSTS,
        drag_known: bool = False,
        reset_on_rewind: bool = False,
    ) -> RotorPyController:
        """Build the controller of ``kind`` from *nominal* RotorPy parameters.

        ``gains`` as for ``make_flight_controller``; when it leaves
        ``esc_time_constant_s`` unset for CASC, the motor time constant ``tau_m`` (s) of
        the parameters is used (the lag of the rotor thrust behind its command).
        """
        nominal = nominal_from_quad_params(quad_params, drag_known=drag_known)
        if ControllerKind(kind) is ControllerKind.CASC and "tau_m" in quad_params:
            if gains is None:
                gains = {"esc_time_constant_s": float(quad_params["tau_m"])}
            elif isinstance(gains, Mapping) and "esc_time_constant_s" not in gains:
                gains = {**gains, "esc_time_constant_s": float(quad_params["tau_m"])}
        fc = make_flight_controller(kind, nominal, gains=gains, rate_hz=rate_hz, output=output)
        return cls(fc, quad_params, reset_on_rewind=reset_on_rewind)

    def reset(self) -> None:
        """Reset the wrapped controller (estimates, filters, clock)."""
        self.controller.reset()
        self._last_t = None

    @staticmethod
    def state_from_rotorpy(state: Mapping[str, Any]) -> State:
        """A tubefly :class:`State` from RotorPy's state dict (q scalar last -> first).

        x m, v m/s (world), q [x, y, z, w] (body -> world), w rad/s (body). No
        acceleration (None: the controller estimates it).
        """
        return State(
            position=np.asarray(state["x"], dtype=float),
            velocity=np.asarray(state["v"], dtype=float),
            quat=xyzw_to_wxyz(state["q"]),
            omega=np.asarray(state["w"], dtype=float),
        )

    @staticmethod
    def reference_from_rotorpy(flat: Mapping[str, Any]) -> Reference:
        """A tubefly :class:`Reference` from RotorPy's flat outputs.

        x, x_dot, x_ddot (required) and x_dddot, x_ddddot, yaw, yaw_dot (zero if absent).
        """
        zeros = np.zeros(3)
        return Reference(
            position=np.asarray(flat["x"], dtype=float),
            velocity=np.asarray(flat["x_dot"], dtype=float),
            acceleration=np.asarray(flat["x_ddot"], dtype=float),
            jerk=np.asarray(flat.get("x_dddot", zeros), dtype=float),
            snap=np.asarray(flat.get("x_ddddot", zeros), dtype=float),
            yaw=float(flat.get("yaw", 0.0)),
            yaw_rate=float(flat.get("yaw_dot", 0.0)),
        )

    def update(
        self, t: float, state: Mapping[str, Any], flat_output: Mapping[str, Any]
    ) -> dict[str, Any]:
        """RotorPy's controller step: the control dict for every control abstraction.

        Keys (RotorPy's order of rotors, its units):
        ``cmd_motor_speeds`` rad/s (rotor thrusts through the nominal k_eta, clipped to
        [0, rotor_speed_max]); ``cmd_motor_thrusts`` N; ``cmd_thrust`` N and
        ``cmd_moment`` N m (B) (``cmd_ctbm``); ``cmd_q`` desired attitude [x, y, z, w]
        (``cmd_ctatt``); ``cmd_w`` body-rate command rad/s (``cmd_ctbr``); ``cmd_v``
        the reference velocity m/s (W; tubefly has no velocity loop); ``cmd_acc`` the
        mass-normalised thrust vector m/s^2 (W) to ask for (``cmd_acc``). All carry the
        thrust-gain estimate (see ``FlightController``).
        """
        t = float(t)
        if self.reset_on_rewind and self._last_t is not None and t < self._last_t:
            self.reset()
        fc = self.controller
        cmd = fc.update(t, self.state_from_rotorpy(state), self.reference_from_rotorpy(flat_output))
        self._last_t = t
        thrusts = np.maximum(cmd.rotor_thrusts_N[self._to_rotorpy], 0.0)
        speeds = np.minimum(np.sqrt(thrusts / self.k_eta_nominal), self.rotor_speed_max)
        scale = 1.0 / fc.thrust_gain_ratio_hat  # what to ask for, per unit of physical need
        return {
            "cmd_motor_speeds": speeds,
            "cmd_motor_thrusts": thrusts,
            "cmd_thrust": float(cmd.thrust_N),
            "cmd_moment": np.array(cmd.moment_Nm, dtype=float),
            "cmd_q": wxyz_to_xyzw(fc.last_quat_desired),
            "cmd_w": np.array(fc.last_rate_command, dtype=float),
            "cmd_v": np.asarray(flat_output["x_dot"], dtype=float).copy(),
            "cmd_acc": scale * np.asarray(fc.last_specific_thrust, dtype=float),
        }
