"""The Disturbance contract and the deterministic profiles: none, constant, sine, steps."""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from tubefly.dynamics.disturbance.config import (
    _ZERO3,
    _read_only,
)

# --------------------------------------------------------------------------------------
# The contract
# --------------------------------------------------------------------------------------


@runtime_checkable
class Disturbance(Protocol):
    """A disturbance profile d(t, r): world-frame acceleration, m/s^2, added to eq. (17).

    Contract:

    - ``sample(t_s, position_m)`` returns d at time ``t_s`` (s) and world position
      ``position_m`` (m, shape (3,)) as a (3,) array, world frame, m/s^2. It is called once
      per physics tick (1 kHz) from a Python loop, so it must be cheap (microseconds). The
      returned array must not be modified by the caller (it may be a read-only view).
    - ``sample_many(t_s)`` returns d at each of the times ``t_s`` (s, shape (n,)) as an
      (n, 3) array, equal row by row to ``sample`` (for plots, logs and tests).
    - For a given construction (config and seed) d is a deterministic function of time: it
      does not depend on the order or number of calls. The shipped profiles ignore the
      position; user profiles (e.g. a spatial wind field) may use it.
    """

    def sample(self, t_s: float, position_m: np.ndarray) -> np.ndarray:
        """d(t, r), world frame, m/s^2, shape (3,)."""
        ...

    def sample_many(self, t_s: np.ndarray) -> np.ndarray:
        """Disturbance at each time of ``t_s`` (s, shape (n,)), world frame, m/s^2, shape (n, 3)."""
        ...


# --------------------------------------------------------------------------------------
# Deterministic profiles
# --------------------------------------------------------------------------------------


class NoDisturbance:
    """d = 0."""

    def sample(self, t_s: float, position_m: np.ndarray) -> np.ndarray:
        """Zero, shape (3,), m/s^2 (read-only)."""
        return _ZERO3

    def sample_many(self, t_s: np.ndarray) -> np.ndarray:
        """Zeros, shape (n, 3), m/s^2."""
        return np.zeros((np.asarray(t_s).size, 3))


class ConstantDisturbance:
    """d = ``vector_mps2`` for t >= ``start_s``, else 0."""

    def __init__(self, *, vector_mps2: Sequence[float], start_s: float = 0.0) -> None:
        self._vector = _read_only(np.array(vector_mps2, dtype=float).reshape(3))
        self._start_s = float(start_s)

    def sample(self, t_s: float, position_m: np.ndarray) -> np.ndarray:
        """d(t), world frame, m/s^2, shape (3,) (read-only)."""
        return self._vector if t_s >= self._start_s else _ZERO3

    def sample_many(self, t_s: np.ndarray) -> np.ndarray:
        """Disturbance at each time, world frame, m/s^2, shape (n, 3)."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        return np.where((t >= self._start_s)[:, None], self._vector, 0.0)


class SineDisturbance:
    """Sinusoid along a fixed world direction (paper Fig. 6a).

    ``d(t) = A sin(2 pi (t - t0) / T + phi) * axis`` for ``t >= t0``, else 0, with amplitude
    ``A`` (m/s^2), period ``T`` (s), phase ``phi`` (rad), start time ``t0`` (s) and unit
    ``axis`` (world frame).
    """

    def __init__(
        self,
        *,
        amplitude_mps2: float,
        period_s: float,
        axis: Sequence[float],
        phase_rad: float = 0.0,
        start_s: float = 0.0,
    ) -> None:
        direction = np.array(axis, dtype=float).reshape(3)
        direction /= np.linalg.norm(direction)
        self._peak = _read_only(amplitude_mps2 * direction)
        self._omega_radps = 2.0 * math.pi / period_s
        self._phase_rad = float(phase_rad)
        self._start_s = float(start_s)

    def sample(self, t_s: float, position_m: np.ndarray) -> np.ndarray:
        """d(t), world frame, m/s^2, shape (3,)."""
        if t_s < self._start_s:
            return _ZERO3
        return self._peak * math.sin(self._omega_radps * (t_s - self._start_s) + self._phase_rad)

    def sample_many(self, t_s: np.ndarray) -> np.ndarray:
        """Disturbance at each time, world frame, m/s^2, shape (n, 3)."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        s = np.sin(self._omega_radps * (t - self._start_s) + self._phase_rad)
        return np.where((t >= self._start_s)[:, None], s[:, None] * self._peak, 0.0)


class StepDisturbance:
    """Piecewise-constant level along a fixed world direction (paper Fig. 6b).

    With ``tau = t - start_s`` (reduced modulo ``period_s`` when that is given), d is
    ``levels_mps2[k] * axis`` for ``times_s[k] <= tau < times_s[k+1]`` (the last level
    holds until the end of the period, or for ever), and 0 for ``tau < times_s[0]`` or
    ``t < start_s``.
    """

    def __init__(
        self,
        *,
        times_s: Sequence[float],
        levels_mps2: Sequence[float],
        axis: Sequence[float],
        period_s: float | None = None,
        start_s: float = 0.0,
    ) -> None:
        times = [float(t) for t in times_s]
        if len(times) != len(levels_mps2) or not times:
            raise ValueError("times_s and levels_mps2 must be non-empty and of equal length")
        if any(b <= a for a, b in itertools.pairwise(times)):
            raise ValueError("times_s must be strictly increasing")
        if period_s is not None and period_s <= times[-1]:
            raise ValueError("period_s must exceed the last of times_s")
        direction = np.array(axis, dtype=float).reshape(3)
        direction /= np.linalg.norm(direction)
        self._times = times
        self._times_array = np.array(times)
        # Row 0 is the zero before the first step; row k + 1 is level k.
        levels = np.concatenate(([0.0], np.asarray(levels_mps2, dtype=float)))
        self._vectors = _read_only(levels[:, None] * direction[None, :])
        self._period_s = period_s
        self._start_s = float(start_s)

    def sample(self, t_s: float, position_m: np.ndarray) -> np.ndarray:
        """d(t), world frame, m/s^2, shape (3,) (read-only)."""
        tau = t_s - self._start_s
        if tau < 0.0:
            return _ZERO3
        if self._period_s is not None:
            tau %= self._period_s
        return self._vectors[bisect.bisect_right(self._times, tau)]

    def sample_many(self, t_s: np.ndarray) -> np.ndarray:
        """Disturbance at each time, world frame, m/s^2, shape (n, 3)."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        tau = t - self._start_s
        if self._period_s is not None:
            tau = np.where(tau >= 0.0, np.mod(tau, self._period_s), tau)
        rows = np.searchsorted(self._times_array, tau, side="right")
        return np.where((tau >= 0.0)[:, None], self._vectors[rows], 0.0)
