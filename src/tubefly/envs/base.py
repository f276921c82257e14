"""What both environments share: a scenario flown in steps, seeding, the episode's end.

An environment owns one :class:`~tubefly.sim.loop.Flight` per episode, built from a
shipped scenario (or a scenario file) with the constructor's overrides and the episode's
seed, and flies it with :meth:`~tubefly.sim.loop.Flight.advance` from one agent step to
the next. The agent's stand-in (a position loop or a planner) takes the action; the rest
of the flight is tubefly's, unchanged. Observations come from the flight software (the
observer's estimate, the depth camera's frames, the controller's tube), never from the
truth; rewards, ``terminated`` and ``truncated`` are the environment's side and may read
the truth, as tubefly's metrics do.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from tubefly.dynamics.disturbance.config import DisturbanceKind
from tubefly.errors import ConfigError
from tubefly.params import MISMATCH_PRESETS, VehicleParams
from tubefly.sim.loop import ExitStatus, Flight, FlightResult
from tubefly.sim.scenario import FlightInputs, Scenario, check_inputs, load_inputs
from tubefly.types import Reference, State

TERMINAL = frozenset(
    {
        ExitStatus.GOAL_REACHED,
        ExitStatus.COLLISION,
        ExitStatus.OUT_OF_BOUNDS,
        ExitStatus.NUMERICAL_FAILURE,
        ExitStatus.TRACKING_LOST,
    }
)
"""Statuses that end an episode as ``terminated`` (the task's own end); the others
(``TIMEOUT``, ``COMPLETED``, ``STOPPED``: the time limit) end it as ``truncated``."""

MAX_SEED = 2**63 - 1
"""Largest flight seed (the scenario's limit)."""


def one_of(field: str, value: Any, allowed: tuple[str, ...]) -> str:
    """``value`` if it is one of ``allowed``, else a one-line :class:`ConfigError`."""
    if not isinstance(value, str) or value not in allowed:
        raise ConfigError(f"{field}: {value!r} is not allowed (allowed: {', '.join(allowed)})")
    return value


def positive(field: str, value: Any, *, zero: bool = False) -> float:
    """``value`` as a finite float > 0 (>= 0 with ``zero``), or a one-line ConfigError."""
    ok = isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or value < 0 or (value == 0 and not zero):
        bound = ">= 0" if zero else "> 0"
        raise ConfigError(f"{field}: must be a finite number {bound} (got {value!r})")
    return float(value)


def scenario_overrides(
    wind: str | None, mismatch: str | None, overrides: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The scenario overrides of an environment's ``wind``, ``mismatch`` and ``overrides``.

    ``wind``: a disturbance kind (``none``, ``constant``, ``sine``, ``steps``, ``gusts``),
    as ``tubefly fly --wind``; ``mismatch``: a preset (``paper``, ``harsh``, ``exact``), as
    ``--mismatch``; ``overrides``: any scenario tables, validated like a file's.
    """
    if overrides is not None and not isinstance(overrides, Mapping):
        raise ConfigError(
            f"overrides: expected a mapping of scenario tables (got {type(overrides).__name__})"
        )
    out = dict(overrides or {})
    if wind is not None:
        one_of("wind", wind, tuple(k.value for k in DisturbanceKind))
        out["disturbance"] = {"kind": wind}
    if mismatch is not None:
        one_of("mismatch", mismatch, tuple(MISMATCH_PRESETS))
        out["mismatch"] = mismatch
    return out


@dataclass(frozen=True)
class StepView:
    """What the flight software knows at an agent step (no truth): for reference policies.

    Attributes:
        t_s: simulation time, s.
        estimate: the observer's state estimate (acceleration included).
        reference: the reference the position loop follows now (flat outputs).
        step_s: the agent step's length, s.
    """

    t_s: float
    estimate: State
    reference: Reference
    step_s: float


class FlightEnv(gym.Env):
    """A tubefly flight as a Gymnasium environment (the shared part; see the subclasses).

    Subclasses build the agent's stand-in in :meth:`_build`, apply an action in
    :meth:`_apply`, and give the observation and the reward of a step.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        scenario: str,
        *,
        wind: str | None,
        mismatch: str | None,
        overrides: Mapping[str, Any] | None,
    ) -> None:
        super().__init__()
        self._inputs: FlightInputs = load_inputs(
            scenario, **scenario_overrides(wind, mismatch, overrides)
        )
        self._truth: VehicleParams = self._inputs.truth_vehicle()
        rates = self._inputs.scenario.rates
        self.dt_s = 1.0 / rates.physics_hz
        self._ctrl_every = rates.ticks("control_hz")
        self.flight: Flight | None = None
        self.result: FlightResult | None = None
        self._next_tick = 0
        self._every = self._ctrl_every

    # ------------------------------------------------------------------ episode
    @property
    def scenario(self) -> Scenario:
        """The scenario every episode flies (with the episode's seed)."""
        return self._inputs.scenario

    @property
    def step_s(self) -> float:
        """Simulated time between two agent steps, s."""
        return self._every * self.dt_s

    def _set_step_ticks(self, every: int, field: str) -> None:
        """Agent steps every ``every`` physics ticks (a whole number of control periods)."""
        if every < self._ctrl_every or every % self._ctrl_every:
            hz = 1.0 / (self._ctrl_every * self.dt_s)
            raise ConfigError(
                f"{field}: the agent step must be a whole number of control periods "
                f"(control_hz = {hz:g} Hz divided by an integer)"
            )
        self._every = every

    def _flight_seed(self, seed: int | None) -> int:
        """The flight's seed: ``seed`` itself, or one drawn from the env's generator."""
        if seed is None:
            return int(self.np_random.integers(0, 2**31))
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise ConfigError(f"seed: must be an integer in [0, 2^63) (got {seed!r})")
        if not 0 <= int(seed) <= MAX_SEED:
            raise ConfigError(f"seed: must be an integer in [0, 2^63) (got {seed!r})")
        return int(seed)

    def _new_flight(self, seed: int) -> Flight:
        """The episode's flight: same scenario, this seed (forest, wind and noise)."""
        base = self._inputs
        scenario = base.scenario.model_copy(update={"seed": seed})
        inputs = FlightInputs(
            scenario, base.vehicle_text, base.vehicle_name, base.world_text, base.world_format
        )
        world = check_inputs(inputs, self._truth)
        return self._build(scenario, world)

    def _build(self, scenario: Scenario, world: Any) -> Flight:
        raise NotImplementedError

    def _begin(self, seed: int | None, first_tick: int) -> None:
        """Build the episode's flight and fly it to its first agent step."""
        self.flight = flight = self._new_flight(self._flight_seed(seed))
        self.result = None
        flight.start()
        first = -(-first_tick // self._every) * self._every  # the first step tick at or after
        self._next_tick = first
        if not flight.advance(first):
            self.result = flight.finish()
        self._next_tick = first + self._every

    def _advance(self) -> bool:
        """Fly to the next agent step; False (and :attr:`result` set) if the flight ended."""
        assert self.flight is not None
        alive = self.flight.advance(self._next_tick)
        self._next_tick += self._every
        if not alive:
            self.result = self.flight.finish()
        return alive

    def _ending(self) -> tuple[bool, bool, dict[str, Any]]:
        """``terminated``, ``truncated`` and the info (the flight summary) at the end."""
        assert self.result is not None
        status = self.result.status
        info = dict(self.result.summary)
        return status in TERMINAL, status not in TERMINAL, info

    def _box_action(self, action: Any) -> np.ndarray:
        """A continuous action checked (shape, finite) and clipped to the action space."""
        a = np.asarray(action, dtype=float).reshape(-1)
        space = self.action_space
        if a.shape != space.shape or not np.all(np.isfinite(a)):
            raise ValueError(
                f"action: expected {space.shape[0]} finite numbers (got {action!r:.80})"
            )
        return np.clip(a, space.low, space.high)  # type: ignore[attr-defined]

    def _estimate(self) -> State:
        """The flight software's estimate now (never the truth)."""
        flight = self.flight
        assert flight is not None
        if flight.estimate is not None and not flight.ended:
            return flight.estimate
        return flight.estimator.estimate()

    def _require_flight(self) -> Flight:
        if self.flight is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() before step()")
        if self.result is not None:
            raise RuntimeError(f"{type(self).__name__}: the episode has ended; call reset()")
        return self.flight

    def close(self) -> None:
        """Drop the episode's flight."""
        self.flight = None
        self.result = None


def float32(x: Any) -> np.ndarray:
    """``x`` as a float32 array (observations)."""
    return np.asarray(x, dtype=np.float32)


def estimate_vector(est: State) -> np.ndarray:
    """(16,) position m, velocity m/s (W), quat [w, x, y, z], omega rad/s (B), acceleration."""
    acc = np.zeros(3) if est.acceleration is None else est.acceleration
    return np.concatenate([est.position, est.velocity, est.quat, est.omega, acc])
