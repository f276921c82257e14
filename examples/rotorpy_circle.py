"""tubefly's CASC against RotorPy's SE3Control, inside RotorPy, under a thrust mismatch.

The AscTec Hummingbird of RotorPy (``quad_params``, full aerodynamics: rotor drag,
translational lift, parasitic drag, 5 ms motor lag) flies a circle of radius 2 m at
2.5 m/s in a constant 2.5 m/s wind, simulated at 500 Hz. Both controllers get the same
*nominal* parameters, which believe the rotors make 25 % more thrust than they do (the
real gain is 0.8 of nominal), the inertia 10 % larger, and no drag. Two actuators:

* ``motor speeds``: the controllers command rotor speeds (RotorPy's
  ``cmd_motor_speeds``) through the nominal thrust coefficient k_eta (1.25 x the truth);
  tubefly's controller is built with ``output="rotor_thrusts"``.
* ``wrench``: the controllers command collective thrust and body moments
  (``cmd_ctbm``) to a vehicle whose own allocator believes the same 25 % too much
  (:class:`MiscalibratedMultirotor`); tubefly's is built with ``output="wrench"``.

It prints, per actuator and controller, the RMS and peak position error and the fraction
of samples inside CASC's tube Phi/lambda on every axis, over the flight after the first
commanded motion (and, for the tube, from t = 0), and the thrust-gain estimate at the
end; a last row flies SE3Control with the true parameters (perfect knowledge). Run::

    MPLBACKEND=Agg python examples/rotorpy_circle.py          # about a minute
    python examples/rotorpy_circle.py --laps 0.5              # shorter

Needs ``pip install tubefly[rotorpy]``.
"""

from __future__ import annotations

import argparse
import copy
from dataclasses import dataclass

import numpy as np
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.environments import Environment
from rotorpy.vehicles.hummingbird_params import quad_params
from rotorpy.vehicles.multirotor import Multirotor
from rotorpy.wind.default_winds import ConstantWind

from tubefly.integrations.rotorpy import RotorPyController

RATE_HZ = 500.0
THRUST_GAIN = 0.8  # real thrust / what the nominal side believes
INERTIA_RATIO = 1.1  # nominal inertia / true
WIND_MPS = (0.0, 2.5, 0.0)  # constant wind, world frame
RADIUS_M, SPEED_MPS, CENTER_M = 2.0, 2.5, (0.0, 0.0, 1.5)
HOVER_S, RAMP_S = 1.0, 2.0  # at rest at the start point, then a smooth speed ramp


class SmoothCircle:
    """RotorPy trajectory: hover, then a circle whose speed ramps up smoothly.

    Phase theta(t): 0 while hovering, then theta' = w s((t - t0) / T) with the
    smootherstep s(x) = 10x^3 - 15x^4 + 6x^5 over the ramp T, then w = speed / radius.
    Position c + r (cos theta, sin theta, 0); its derivatives up to snap in closed form
    (of r exp(i theta)); yaw 0.
    """

    def __init__(self, center, radius_m: float, speed_mps: float, t0: float, ramp_s: float):
        self.c = np.asarray(center, dtype=float)
        self.r, self.w, self.t0, self.T = radius_m, speed_mps / radius_m, t0, ramp_s

    def phase(self, t: float) -> tuple[float, float, float, float, float]:
        """theta and its first four derivatives at t."""
        w, T = self.w, self.T
        x = (t - self.t0) / T
        if x <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        if x >= 1.0:
            return w * T * 0.5 + w * (t - self.t0 - T), w, 0.0, 0.0, 0.0
        S = 2.5 * x**4 - 3 * x**5 + x**6  # integral of the smootherstep
        s = 10 * x**3 - 15 * x**4 + 6 * x**5
        s1 = 30 * x**2 - 60 * x**3 + 30 * x**4
        s2 = 60 * x - 180 * x**2 + 120 * x**3
        s3 = 60 - 360 * x + 360 * x**2
        return w * T * S, w * s, w * s1 / T, w * s2 / T**2, w * s3 / T**3

    def update(self, t: float) -> dict:
        """RotorPy's flat outputs at t."""
        th, d1, d2, d3, d4 = self.phase(t)
        e = np.exp(1j * th)
        z = [
            e,
            1j * d1 * e,
            (1j * d2 - d1**2) * e,
            (1j * d3 - 3 * d1 * d2 - 1j * d1**3) * e,
            (1j * d4 - 4 * d1 * d3 - 3 * d2**2 - 6j * d1**2 * d2 + d1**4) * e,
        ]
        vec = [self.r * np.array([v.real, v.imag, 0.0]) for v in z]
        vec[0] = vec[0] + self.c
        keys = ("x", "x_dot", "x_ddot", "x_dddot", "x_ddddot")
        return {**dict(zip(keys, vec, strict=True)), "yaw": 0.0, "yaw_dot": 0.0, "yaw_ddot": 0.0}


class MiscalibratedMultirotor(Multirotor):
    """A RotorPy Multirotor whose own allocator believes its rotors 1/gain too strong.

    For every control abstraction but ``cmd_motor_speeds`` the vehicle turns the command
    into rotor speeds as RotorPy does, then makes ``gain`` times the commanded forces (a
    wrench-only actuator, e.g. a flight stack with a miscalibrated thrust map).
    """

    def __init__(self, *args, gain: float = THRUST_GAIN, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.gain = gain

    def get_cmd_motor_speeds(self, state, control):
        """RotorPy's rotor speeds, scaled so that the forces are ``gain`` times the asked."""
        speeds = super().get_cmd_motor_speeds(state, control)
        if self.control_abstraction == "cmd_motor_speeds":
            return speeds
        return speeds * np.sqrt(self.gain)


def nominal_params(actuator: str) -> dict:
    """What both controllers believe: 25 % more thrust (motor speeds), +10 % inertia."""
    p = copy.deepcopy(quad_params)
    for k in ("Ixx", "Iyy", "Izz"):
        p[k] = quad_params[k] * INERTIA_RATIO
    for k in ("c_Dx", "c_Dy", "c_Dz"):
        p[k] = 0.0
    if actuator == "motor speeds":  # the controllers' own speed map believes the mismatch
        p["k_eta"] = quad_params["k_eta"] / THRUST_GAIN
        p["k_m"] = quad_params["k_m"] / THRUST_GAIN
    return p


@dataclass(frozen=True)
class FlightStats:
    """Position error over the flight after the first commanded motion."""

    rms_m: float
    peak_m: float
    in_tube: float
    in_tube_from_start: float
    thrust_gain_hat: float


def fly(controller_name: str, actuator: str, laps: float = 1.0) -> FlightStats:
    """One flight in RotorPy.

    controller_name: "casc" (tubefly's, nominal parameters), "se3" (RotorPy's
    SE3Control, the same nominal parameters) or "se3-exact" (SE3Control with the true
    parameters: the baseline with perfect knowledge). The controllers read the true
    state (RotorPy's noisy sensors are simulated but not used), so a flight is
    deterministic.
    """
    traj = SmoothCircle(CENTER_M, RADIUS_M, SPEED_MPS, HOVER_S, RAMP_S)
    duration = HOVER_S + RAMP_S + laps * 2 * np.pi * RADIUS_M / SPEED_MPS
    hover_speed = np.sqrt(quad_params["mass"] * 9.81 / 4 / quad_params["k_eta"])
    start = traj.update(0.0)["x"]
    initial = {
        "x": start,
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3),
        "wind": np.array(WIND_MPS),
        "rotor_speeds": np.full(4, hover_speed),
    }
    abstraction = "cmd_motor_speeds" if actuator == "motor speeds" else "cmd_ctbm"
    vehicle = MiscalibratedMultirotor(
        quad_params, initial_state=initial, control_abstraction=abstraction
    )
    nominal = nominal_params(actuator)
    tubefly_ctrl = None
    if controller_name == "casc":
        output = "rotor_thrusts" if actuator == "motor speeds" else "wrench"
        tubefly_ctrl = RotorPyController.from_quad_params(
            "casc", nominal, rate_hz=RATE_HZ, output=output
        )
        controller = tubefly_ctrl
    elif controller_name == "se3":
        controller = SE3Control(nominal)
    else:
        controller = SE3Control(quad_params)
    env = Environment(
        vehicle=vehicle,
        controller=controller,
        trajectory=traj,
        wind_profile=ConstantWind(*WIND_MPS),
        sim_rate=RATE_HZ,
    )
    result = env.run(t_final=duration, terminate=False, plot=False)
    t = result["time"]
    err = result["state"]["x"] - result["flat"]["x"]
    keep = t >= HOVER_S  # after the first commanded motion
    norm = np.linalg.norm(err[keep], axis=1)
    bound = 0.5 / 3.0  # CASC's default tube Phi/lambda, m, per axis (for both)
    inside_all = np.all(np.abs(err) <= bound, axis=1)
    inside = inside_all[keep]
    gain_hat = np.nan if tubefly_ctrl is None else tubefly_ctrl.controller.thrust_gain_ratio_hat
    return FlightStats(
        rms_m=float(np.sqrt(np.mean(norm**2))),
        peak_m=float(norm.max()),
        in_tube=float(inside.mean()),
        in_tube_from_start=float(inside_all.mean()),
        thrust_gain_hat=float(gain_hat),
    )


def table(laps: float = 1.0) -> list[tuple[str, str, FlightStats]]:
    """Every (actuator, controller) flight."""
    rows = []
    for actuator in ("motor speeds", "wrench"):
        for name in ("casc", "se3"):
            rows.append((actuator, name, fly(name, actuator, laps)))
    rows.append(("motor speeds", "se3-exact", fly("se3-exact", "motor speeds", laps)))
    return rows


def main(argv: list[str] | None = None) -> list[tuple[str, str, FlightStats]]:
    """Fly every case and print the side-by-side table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laps", type=float, default=1.0, help="laps of the circle")
    args = parser.parse_args(argv)
    rows = table(args.laps)
    label = {"casc": "tubefly CASC", "se3": "RotorPy SE3Control", "se3-exact": "SE3Control, exact"}
    print(
        f"Hummingbird, circle r = {RADIUS_M:g} m at {SPEED_MPS:g} m/s, wind {WIND_MPS} m/s, "
        f"real thrust {THRUST_GAIN:g} x nominal, inertia x{INERTIA_RATIO:g} nominal, no drag "
        f"model, {RATE_HZ:g} Hz, {args.laps:g} lap(s)"
    )
    print(
        f"{'actuator':<13} {'controller':<19} {'RMS err m':>9} {'peak err m':>10} "
        f"{'in tube':>8} {'from t=0':>8} {'gain est':>8}"
    )
    for actuator, name, s in rows:
        gain = "-" if np.isnan(s.thrust_gain_hat) else f"{s.thrust_gain_hat:.3f}"
        print(
            f"{actuator:<13} {label[name]:<19} {s.rms_m:9.3f} {s.peak_m:10.3f} "
            f"{100 * s.in_tube:7.1f}% {100 * s.in_tube_from_start:7.1f}% {gain:>8}"
        )
    return rows


if __name__ == "__main__":
    main()
