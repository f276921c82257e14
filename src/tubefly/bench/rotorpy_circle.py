"""RotorPy's SE(3) circle and tubefly's ``track``, side by side (the ``rotorpy`` extra).

Both in simulated seconds per wall second, in the same run. RotorPy (Folk et al.,
"RotorPy: A Python-based Multirotor Simulator with Aerodynamics for Education and
Research", 2023) flies its AscTec Hummingbird with ``SE3Control`` (Lee et al.) along a
horizontal circle (``ThreeDCircularTraj``, radius 2 m, 0.2 Hz) at its default 100 Hz,
through :meth:`rotorpy.environments.Environment.run`, without plots. tubefly flies
``track`` (the figure eight with CASC, the observer, the IMU and pose sensors and the
rotors, 1 kHz physics) in a sine crosswind: the figure of the speed issue.
"""

from __future__ import annotations

import time

import numpy as np


def rotorpy_circle_rtf(duration_s: float = 10.0, sim_rate_hz: float = 100.0) -> float:
    """Simulated seconds per wall second of RotorPy's SE(3) circle (one flight)."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.wind.default_winds import NoWind

    traj = ThreeDCircularTraj(
        center=np.array([0.0, 0.0, 1.5]),
        radius=np.array([2.0, 2.0, 0.0]),
        freq=np.array([0.2, 0.2, 0.0]),
    )
    hover = np.sqrt(quad_params["mass"] * 9.81 / 4.0 / quad_params["k_eta"])
    initial = {
        "x": np.asarray(traj.update(0.0)["x"], dtype=float),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.full(4, hover),
    }
    env = Environment(
        vehicle=Multirotor(quad_params, initial_state=initial),
        controller=SE3Control(quad_params),
        trajectory=traj,
        wind_profile=NoWind(),
        sim_rate=sim_rate_hz,
    )
    t0 = time.perf_counter()
    result = env.run(t_final=duration_s, terminate=False, plot=False)
    wall = time.perf_counter() - t0
    return float(result["time"][-1]) / wall


def tubefly_track_rtf(flights: int = 15) -> float:
    """Simulated seconds per wall second of ``tubefly fly track --wind sine``.

    Over ``flights`` flights in a row: their simulated seconds over their wall seconds.
    One flight takes about a tenth of a second of wall time, a fifteenth of RotorPy's
    circle, so one alone measured a shared machine's passing slowdowns more than the
    code (ratios of 43-61 in three runs); fifteen span about the wall time of the circle.
    """
    from tubefly.sim.loop import fly
    from tubefly.sim.scenario import load_scenario

    scenario = load_scenario("track", disturbance={"kind": "sine"})
    summaries = [fly(scenario).summary for _ in range(flights)]
    return sum(s["sim_time_s"] for s in summaries) / sum(s["wall_time_s"] for s in summaries)


def bench_rotorpy(repeats: int = 3) -> dict[str, float]:
    """Medians over ``repeats`` alternating runs (after one warm-up run of each)."""
    rotorpy_circle_rtf(2.0)
    tubefly_track_rtf()
    ours, theirs = [], []
    for _ in range(repeats):
        theirs.append(rotorpy_circle_rtf())
        ours.append(tubefly_track_rtf())
    a, b = float(np.median(ours)), float(np.median(theirs))
    return {"flight_track_rtf": a, "rotorpy_se3_circle_rtf": b, "track_over_rotorpy": a / b}
