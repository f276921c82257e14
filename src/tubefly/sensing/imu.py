"""IMU model: accelerometer (specific force, body frame) and gyro, with noise and bias.

Discrete white noise of a density N (unit/sqrt(Hz)) sampled at f_s has standard
deviation N * sqrt(f_s); the biases follow random walks, b_{k+1} = b_k + N_b sqrt(dt) w_k,
from an initial value drawn once per flight. Values: ``ImuParams`` in the vehicle file.
"""

from __future__ import annotations

import math

import numpy as np

from tubefly.params import ImuParams
from tubefly.rotation import rotate_inverse
from tubefly.types import GRAVITY_MPS2, ImuSample

_GRAVITY_W = np.array([0.0, 0.0, -GRAVITY_MPS2])


class Imu:
    """Samples truth into :class:`ImuSample` at ``rate_hz``; holds the true biases."""

    def __init__(self, params: ImuParams, rate_hz: float, rng: np.random.Generator) -> None:
        self.params = params
        self.dt_s = 1.0 / rate_hz
        self._rng = rng
        self._accel_std = params.accel_noise_density_mps2_per_rthz * math.sqrt(rate_hz)
        self._gyro_std = params.gyro_noise_density_radps_per_rthz * math.sqrt(rate_hz)
        self._accel_walk = params.accel_bias_random_walk_mps3_per_rthz * math.sqrt(self.dt_s)
        self._gyro_walk = params.gyro_bias_random_walk_radps2_per_rthz * math.sqrt(self.dt_s)
        self.accel_bias = rng.normal(0.0, params.accel_bias_initial_std_mps2, 3)
        self.gyro_bias = rng.normal(0.0, params.gyro_bias_initial_std_radps, 3)

    def sample(
        self, t_s: float, quat: np.ndarray, omega: np.ndarray, accel_world: np.ndarray
    ) -> ImuSample:
        """Measure the true attitude, body rate and linear acceleration (W) at t."""
        w = self._rng.standard_normal(12)
        specific_force = rotate_inverse(quat, accel_world - _GRAVITY_W)
        accel = specific_force + self.accel_bias + self._accel_std * w[0:3]
        gyro = omega + self.gyro_bias + self._gyro_std * w[3:6]
        self.accel_bias = self.accel_bias + self._accel_walk * w[6:9]
        self.gyro_bias = self.gyro_bias + self._gyro_walk * w[9:12]
        return ImuSample(stamp_s=t_s, accel=accel, gyro=gyro)

    def step_bias(self, accel_mps2: np.ndarray, gyro_radps: np.ndarray) -> None:
        """Add a step to the true biases (an injected fault, B frame)."""
        self.accel_bias = self.accel_bias + np.asarray(accel_mps2, dtype=float)
        self.gyro_bias = self.gyro_bias + np.asarray(gyro_radps, dtype=float)
