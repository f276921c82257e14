"""Benchmarks of the compiled cores: the plant step and one controller step per controller."""

from __future__ import annotations

import numpy as np

from tubefly.bench.timing import median_us


def bench_plant(repeats: int) -> dict[str, float]:
    """One RK4 plant step with rotors at hover (must be <= 5 us)."""
    from tubefly.dynamics.plant import Plant
    from tubefly.params import load_vehicle

    vehicle = load_vehicle("paper_quad")
    plant = Plant(vehicle, np.array([0.0, 0.0, 2.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    throttle = np.full(4, vehicle.hover_throttle)
    d = np.array([0.0, 1.0, 0.0])
    return {"plant_step_us": median_us(lambda: plant.step(throttle, d, 1e-3), repeats)}


def bench_controller(repeats: int) -> dict[str, float]:
    """One full controller step (position loop, attitude loop, mixer), per controller."""
    from tubefly.control.factory import ControllerKind

    return {
        f"controller_step_{kind.value.replace('-', '_')}_us": _bench_one_controller(
            kind.value, repeats
        )
        for kind in ControllerKind
    }


def bench_controller_inputs() -> tuple:
    """``(nominal vehicle, state estimate, reference)`` of the controller benchmarks."""
    from tubefly.params import Mismatch, NominalVehicle, load_vehicle
    from tubefly.types import Reference, State

    nominal = NominalVehicle.from_truth(load_vehicle("paper_quad"), Mismatch())
    est = State(
        np.array([0.1, -0.2, 1.9]),
        np.array([1.0, 0.1, 0.0]),
        np.array([0.999, 0.01, -0.02, 0.03]) / np.linalg.norm([0.999, 0.01, -0.02, 0.03]),
        np.array([0.1, 0.0, -0.1]),
    )
    ref = Reference(
        np.array([0.0, 0.0, 2.0]),
        np.array([1.0, 0.0, 0.0]),
        np.array([0.5, 0.2, 0]),
        np.zeros(3),
        np.zeros(3),
        0.1,
        0.0,
    )
    return nominal, est, ref


def _bench_one_controller(kind: str, repeats: int) -> float:
    from tubefly.control.factory import make_flight_controller

    nominal, est, ref = bench_controller_inputs()
    fc = make_flight_controller(kind, nominal)
    clock = [0.0]

    def step() -> None:
        clock[0] += 0.002
        fc.update(clock[0], est, ref)

    return median_us(step, repeats)
