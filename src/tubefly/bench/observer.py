"""The observer benchmark: one IMU step and one pose correction (late or current)."""

from __future__ import annotations

import numpy as np

from tubefly.bench.timing import median_us
from tubefly.estimation.observer import ErrorStateObserver
from tubefly.params import load_vehicle
from tubefly.types import GRAVITY_MPS2, ImuSample, PoseSample


def bench_observer(repeats: int = 200) -> dict[str, float]:
    """Median microseconds of one IMU step and of one pose correction, after warm-up.

    ``observer_step_us``: one ``on_imu`` (propagation of state and covariance).
    ``observer_pose_update_us``: one ``on_pose`` with a pose 30 ms late (gate, update,
    and replay of the 15 IMU samples since its stamp, at 500 Hz).
    ``observer_pose_update_current_us``: one ``on_pose`` of a current pose (no replay).
    Each is the median over ``repeats`` batches of the mean time of one call.
    """
    vehicle = load_vehicle("paper_quad")
    rate = 500.0
    latency = 0.03
    obs = ErrorStateObserver(vehicle.imu, vehicle.pose_sensor, imu_rate_hz=rate)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    position = np.array([0.0, 0.0, 1.0])
    gyro = np.array([0.001, -0.002, 0.0005])
    accel = np.array([0.01, -0.02, GRAVITY_MPS2])
    n_init = int(rate)
    n_calls = n_init + 5 + repeats * 50  # median_us: 5 warm-up calls, batches of 50
    samples = iter(
        [ImuSample(stamp_s=(k + 1) / rate, accel=accel, gyro=gyro) for k in range(n_calls)]
    )

    def imu_once() -> None:
        obs.on_imu(next(samples))

    for k in range(n_init):  # one second at rest, with poses: initialise
        imu_once()
        if k % 16 == 0:
            t = (k + 1) / rate
            obs.on_pose(PoseSample(stamp_s=t, arrival_s=t, position=position, quat=level))
    step_us = median_us(imu_once, repeats)
    t_now = n_calls / rate
    late = PoseSample(stamp_s=t_now - latency, arrival_s=t_now, position=position, quat=level)
    current = PoseSample(stamp_s=t_now, arrival_s=t_now, position=position, quat=level)
    late_us = median_us(lambda: obs.on_pose(late), repeats)
    current_us = median_us(lambda: obs.on_pose(current), repeats)
    return {
        "observer_step_us": step_us,
        "observer_pose_update_us": late_us,
        "observer_pose_update_current_us": current_us,
    }
