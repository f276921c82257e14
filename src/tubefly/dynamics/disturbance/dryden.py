"""Dryden turbulence ("gusts"): shaping filters, exact discretisation (Van Loan), the profile."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.signal

from tubefly.dynamics.disturbance.config import (
    _INDEX_EPS,
    _ZERO3,
    _read_only,
)

# --------------------------------------------------------------------------------------
# Dryden gusts
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ShapingFilter:
    """A continuous-time shaping filter ``x_dot = A x + B w``, ``y = C x``.

    ``w`` is scalar white noise of intensity ``q`` (``E[w(t) w(t')] = q delta(t - t')``).
    ``A`` is lower triangular (a cascade of first-order lags), which
    :class:`DrydenGusts` uses to run the discrete recursion with ``scipy.signal.lfilter``.
    """

    state_matrix: np.ndarray
    """A, shape (n, n), 1/s, lower triangular."""
    input_matrix: np.ndarray
    """B, shape (n,)."""
    output_matrix: np.ndarray
    """C, shape (n,)."""
    noise_intensity: float
    """q, intensity of the white noise w."""

    @property
    def process_noise_intensity(self) -> np.ndarray:
        """``B q B^T``, shape (n, n): intensity of the state noise."""
        b = self.input_matrix
        return self.noise_intensity * np.outer(b, b)


# The Dryden spectra are one-sided: sigma^2 = integral over omega in [0, inf) of
# |H(j omega)|^2, i.e. H is driven by white noise of one-sided spectral density 1. In the
# two-sided convention sigma^2 = (1 / 2 pi) integral over (-inf, inf) of q |H|^2, this is
# white noise of intensity q = pi.
_DRYDEN_NOISE_INTENSITY = math.pi


def dryden_longitudinal_filter(tau_s: float) -> ShapingFilter:
    """Unit-sigma Dryden longitudinal filter ``H_u(s) = sqrt(2 tau / pi) / (1 + tau s)``.

    ``tau_s = L / V`` is the correlation time, s. Realised as one lag
    ``tau x_dot = -x + w``, ``y = sqrt(2 tau / pi) x``. Its stationary output variance is 1
    and its autocorrelation is ``exp(-|lag| / tau)``.
    """
    return ShapingFilter(
        state_matrix=np.array([[-1.0 / tau_s]]),
        input_matrix=np.array([1.0 / tau_s]),
        output_matrix=np.array([math.sqrt(2.0 * tau_s / math.pi)]),
        noise_intensity=_DRYDEN_NOISE_INTENSITY,
    )


def dryden_lateral_filter(tau_s: float) -> ShapingFilter:
    """Unit-sigma Dryden lateral/vertical filter ``sqrt(tau/pi)(1 + sqrt(3) tau s)/(1 + tau s)^2``.

    ``tau_s = L / V`` is the correlation time, s. Realised as two cascaded lags
    ``tau x1_dot = -x1 + w``, ``tau x2_dot = -x2 + x1``, so that
    ``(1 + sqrt(3) tau s) x2 = x2 + sqrt(3) (x1 - x2)`` and
    ``y = sqrt(tau / pi) (sqrt(3) x1 + (1 - sqrt(3)) x2)``. Its stationary output variance
    is 1 and its autocorrelation is ``(1 - |lag| / (2 tau)) exp(-|lag| / tau)``.
    """
    k = math.sqrt(tau_s / math.pi)
    r3 = math.sqrt(3.0)
    return ShapingFilter(
        state_matrix=np.array([[-1.0, 0.0], [1.0, -1.0]]) / tau_s,
        input_matrix=np.array([1.0 / tau_s, 0.0]),
        output_matrix=np.array([k * r3, k * (1.0 - r3)]),
        noise_intensity=_DRYDEN_NOISE_INTENSITY,
    )


def discretize_exact(shaping: ShapingFilter, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of a shaping filter over a step ``dt_s`` (s): ``(A_d, Q_d)``.

    ``x[k+1] = A_d x[k] + e[k]`` with ``e[k] ~ N(0, Q_d)`` independent, where
    ``A_d = exp(A dt)`` and ``Q_d = integral_0^dt exp(A s) B q B^T exp(A^T s) ds`` is the
    exact covariance of the noise accumulated over one step. Both come from one matrix
    exponential (Van Loan, "Computing integrals involving the matrix exponential", IEEE TAC
    1978): ``expm([[-A, BqB^T], [0, A^T]] h) = [[., A_d(h)^-1 Q_d(h)], [0, A_d(h)^T]]``.
    The block holds ``exp(-A h)``, which loses precision when ``|A| h`` is large, so it is
    evaluated on ``h = dt / 2^m`` with ``|A| h <= 1/2`` and doubled back up exactly:
    ``A_d(2h) = A_d(h)^2``, ``Q_d(2h) = A_d(h) Q_d(h) A_d(h)^T + Q_d(h)``.

    Unlike driving the filter with unit-variance discrete noise (whose output variance then
    depends on dt), this preserves the continuous process's covariance at the sample times
    for any dt.
    """
    a = shaping.state_matrix
    n = a.shape[0]
    norm_a = float(np.abs(a).sum(axis=1).max()) * dt_s
    doublings = max(0, math.ceil(math.log2(norm_a / 0.5))) if norm_a > 0.5 else 0
    h_s = dt_s / 2.0**doublings
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -a
    block[:n, n:] = shaping.process_noise_intensity
    block[n:, n:] = a.T
    exp_block = scipy.linalg.expm(block * h_s)
    a_d = exp_block[n:, n:].T
    q_d = a_d @ exp_block[:n, n:]
    for _ in range(doublings):
        q_d = a_d @ q_d @ a_d.T + q_d
        a_d = a_d @ a_d
    return a_d, 0.5 * (q_d + q_d.T)


def stationary_covariance(shaping: ShapingFilter) -> np.ndarray:
    """Stationary state covariance P of a shaping filter: ``A P + P A^T + B q B^T = 0``.

    It is also the fixed point ``P = A_d P A_d^T + Q_d`` of the exact discretisation, for
    every step.
    """
    p = scipy.linalg.solve_continuous_lyapunov(
        shaping.state_matrix, -shaping.process_noise_intensity
    )
    return 0.5 * (p + p.T)


def _covariance_factor(cov: np.ndarray) -> np.ndarray:
    """A lower-triangular ``L`` with ``L L^T = cov`` (Cholesky; eigen fallback if singular)."""
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        w, v = np.linalg.eigh(cov)
        return v * np.sqrt(np.clip(w, 0.0, None))


def _first_order_recursion(a: float, x0: float, drive: np.ndarray) -> np.ndarray:
    """``x[0] = x0``, ``x[k+1] = a x[k] + drive[k]``; returns ``x``, length ``len(drive) + 1``."""
    v = np.concatenate(([0.0], drive))
    x, _ = scipy.signal.lfilter([1.0], [1.0, -a], v, zi=[x0])
    return x


def _simulate_filter(
    shaping: ShapingFilter, dt_s: float, n_samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Output ``y`` of ``shaping`` at ``k dt_s``, k = 0 .. n_samples - 1, started stationary.

    ``x[0] ~ N(0, P)`` (stationary, so no transient), then the exact recursion of
    :func:`discretize_exact`. Since A is lower triangular, so is ``A_d``, and each state is
    a first-order recursion driven by the states before it, run in C by ``lfilter``.
    """
    a_d, q_d = discretize_exact(shaping, dt_s)
    n = a_d.shape[0]
    scale = max(float(np.abs(a_d).max()), 1.0)
    if np.abs(np.triu(a_d, 1)).max(initial=0.0) > 1e-12 * scale:
        raise ValueError("shaping filter must have a lower-triangular state matrix")
    x0 = _covariance_factor(stationary_covariance(shaping)) @ rng.standard_normal(n)
    noise = rng.standard_normal((n_samples - 1, n)) @ _covariance_factor(q_d).T
    states = np.empty((n_samples, n))
    for i in range(n):
        drive = noise[:, i] + states[:-1, :i] @ a_d[i, :i]
        states[:, i] = _first_order_recursion(float(a_d[i, i]), float(x0[i]), drive)
    return states @ shaping.output_matrix


class DrydenGusts:
    """Dryden turbulence in acceleration units, generated once on a time grid.

    d(t) = ``mean_mps2`` + g(t), where each world axis of g is an independent Dryden process
    (x: longitudinal filter, y and z: lateral/vertical filter; see
    :func:`dryden_longitudinal_filter`, :func:`dryden_lateral_filter`) of standard deviation
    ``sigma_mps2[i]`` and correlation time ``tau = L / V``.

    Discretisation: the series is generated at ``t = start_s + k dt_s`` for
    ``k dt_s <= duration_s - start_s`` with the exact zero-order-hold state-space
    discretisation and the exact discrete process-noise covariance (Van Loan's method,
    :func:`discretize_exact`), factored by Cholesky, and with the filter state drawn from
    its stationary distribution at the first sample. The samples are therefore a stationary
    sequence whose standard deviation is exactly ``sigma_mps2`` for every ``dt_s`` (a
    common mistake, driving the discretised filter with unit-variance noise not scaled by
    1/dt, makes it depend on dt), and there is no start-up transient.

    Between grid points d is held (zero-order hold); past the end of the grid the last
    value is held; before ``start_s`` d = 0. All random numbers come from
    ``np.random.default_rng(seed)``, so the series is a deterministic function of the
    arguments. The position argument of :meth:`sample` is ignored (frozen turbulence
    carried along the flight path is not modelled).
    """

    def __init__(
        self,
        *,
        mean_mps2: Sequence[float],
        sigma_mps2: Sequence[float],
        correlation_time_s: float,
        dt_s: float,
        duration_s: float,
        seed: int,
        start_s: float = 0.0,
    ) -> None:
        if not dt_s > 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s must be > 0 (got {dt_s!r})")
        if not correlation_time_s > 0.0:
            raise ValueError(f"correlation_time_s must be > 0 (got {correlation_time_s!r})")
        sigma = np.asarray(sigma_mps2, dtype=float).reshape(3)
        if np.any(sigma < 0.0):
            raise ValueError(f"sigma_mps2 must be >= 0 (got {tuple(sigma)!r})")
        span_s = max(float(duration_s) - float(start_s), 0.0)
        n_samples = math.floor(span_s / dt_s + _INDEX_EPS) + 1
        rng = np.random.default_rng(seed)
        filters = (
            dryden_longitudinal_filter(correlation_time_s),
            dryden_lateral_filter(correlation_time_s),
            dryden_lateral_filter(correlation_time_s),
        )
        values = np.empty((n_samples, 3))
        for axis, shaping in enumerate(filters):
            values[:, axis] = sigma[axis] * _simulate_filter(shaping, dt_s, n_samples, rng)
        values += np.asarray(mean_mps2, dtype=float).reshape(1, 3)
        self._values = _read_only(values)
        self._dt_s = float(dt_s)
        self._inv_dt = 1.0 / float(dt_s)
        self._last = n_samples - 1
        self._start_s = float(start_s)

    @property
    def dt_s(self) -> float:
        """Grid step of the generated series, s."""
        return self._dt_s

    @property
    def times_s(self) -> np.ndarray:
        """Grid times of the generated series, s, shape (n,)."""
        return self._start_s + self._dt_s * np.arange(self._last + 1)

    @property
    def values_mps2(self) -> np.ndarray:
        """The generated series on the grid, world frame, m/s^2, shape (n, 3) (read-only)."""
        return self._values

    def sample(self, t_s: float, position_m: np.ndarray) -> np.ndarray:
        """d(t), world frame, m/s^2, shape (3,) (a read-only view)."""
        if t_s < self._start_s:
            return _ZERO3
        k = int((t_s - self._start_s) * self._inv_dt + _INDEX_EPS)
        return self._values[k if k < self._last else self._last]

    def sample_many(self, t_s: np.ndarray) -> np.ndarray:
        """Disturbance at each time, world frame, m/s^2, shape (n, 3)."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        tau = t - self._start_s
        k = np.floor(np.maximum(tau, 0.0) * self._inv_dt + _INDEX_EPS).astype(np.int64)
        return np.where((tau >= 0.0)[:, None], self._values[np.minimum(k, self._last)], 0.0)
