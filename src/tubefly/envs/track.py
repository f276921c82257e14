"""``tubefly/Track-v0``: the agent replaces the position loop on the figure-eight of ``track``.

The agent's action is what a position loop gives the rest of the stack, and tubefly's
attitude loop and mixer fly it, from nominal parameters, as they fly CASC:

- ``action="acceleration"`` (default): the desired acceleration (3,) m/s^2, W, gravity
  excluded (zeros hover). The specific thrust ``action + g e_z`` goes through the
  flatness map to a desired attitude (yaw from the reference), the sliding attitude loop
  and the mixer under the **nominal** thrust map: a vehicle that makes less thrust than
  nominal (every mismatch but ``exact``) gives less, and the agent must learn it (CASC's
  thrust-gain estimate is what does it for CASC).
- ``action="rates"``: collective specific thrust (m/s^2, under the nominal map) and body
  rates (3,) rad/s, B. The attitude loop runs with its attitude error zeroed (desired
  attitude = the estimate), so its sliding variable is the rate error and the same law
  tracks the commanded rates.

Both keep the flight controller's floor on the collective thrust (30 % of the nominal
weight) and idle the motors until the mission's reference first moves. The observation
(float32, :attr:`TrackEnv.obs_names`) is the observer's estimate (velocity, attitude,
rates, acceleration) and the reference ahead, at ``horizons_s``, relative to the
estimated position. The reward per step is ``-(|p - p_ref| + effort_weight * effort) *
step_s`` with the true position p (truth: the reward is the environment's side) and
``effort`` the squared action relative to hover, normalised (acceleration: |a / g|^2;
rates: ((c - g) / g)^2 + |w / rate_max|^2); an episode that ends early in failure
(``TRACKING_LOST``, a collision, out of bounds) loses ``tracking_limit_m`` per second
left, as if it had stayed at the limit, so ending early never pays.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from tubefly.control.attitude import attitude_sliding_control
from tubefly.control.factory import resolve_gains
from tubefly.control.mixer import allocation_matrix, commanded_wrench, mix
from tubefly.control.stack import AttitudeGains, FlightController, checked_state
from tubefly.envs.base import (
    FlightEnv,
    StepView,
    estimate_vector,
    float32,
    one_of,
    positive,
)
from tubefly.errors import ConfigError
from tubefly.params import NominalVehicle
from tubefly.sim.loop import Flight
from tubefly.sim.mission import ReferenceSource
from tubefly.sim.scenario import MissionKind, Scenario
from tubefly.types import GRAVITY_MPS2, ActuatorMode, Command, Reference, State

ACTIONS = ("acceleration", "rates")
"""The action kinds of Track-v0."""
E_Z = np.array([0.0, 0.0, 1.0])


class AgentPositionLoop:
    """The agent as a position loop (the :class:`~tubefly.control.stack.PositionLoop` contract).

    ``command`` holds the agent's desired acceleration (3,) m/s^2, W; ``step`` returns
    the specific thrust ``command + g e_z`` (no feedforward of its derivatives) and the
    nominal thrust map. The collective the mixer applied is kept (``collective``): it is
    flight software, and a CASC reference policy needs it.
    """

    name = "agent"

    def __init__(self, nominal: NominalVehicle) -> None:
        self.thrust_per_command_N = float(nominal.command_map("throttles")[0])
        self.command = np.zeros(3)
        self.collective = float("nan")

    def step(
        self, t_s: float, est: State, ref: Reference, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """The agent's specific thrust (3,) m/s^2 and zero derivatives, nominal map."""
        a = self.command + GRAVITY_MPS2 * E_Z
        return a, np.zeros(3), np.zeros(3), self.thrust_per_command_N

    def note_applied(self, collective: float) -> None:
        """The mean rotor command the mixer applied."""
        self.collective = float(collective)

    def bound_m(self) -> np.ndarray | None:
        """No tube."""
        return None

    def set_phi(self, phi: np.ndarray) -> None:
        """No boundary layer: ignored."""

    def reset(self) -> None:
        """Hover command."""
        self.command = np.zeros(3)
        self.collective = float("nan")

    def diagnostics(self) -> dict[str, np.ndarray]:
        """The agent's command, logged."""
        return {"agent_accel_mps2": self.command.copy()}


class RateController:
    """Collective thrust and body rates -> tubefly's attitude loop (error zeroed) -> mixer.

    The flight controller's interface as far as the loop uses it. ``thrust_mps2`` is the
    collective specific thrust (m/s^2, under the nominal map), ``rates_radps`` the body
    rates (3,) rad/s, B. The attitude loop's desired attitude is the estimate itself,
    so its sliding variable is ``omega - rates`` and its law M = omega x J omega -
    J K_a sat(s_a / Phi_a) tracks the rates. Motors idle until the reference first moves
    (as :class:`~tubefly.control.stack.FlightController` with ``idle_until_motion``).
    """

    def __init__(
        self,
        nominal: NominalVehicle,
        attitude: AttitudeGains,
        *,
        min_thrust_ratio: float,
    ) -> None:
        self.nominal = nominal
        self.position_loop = AgentPositionLoop(nominal)
        self.attitude_gains = attitude
        self._k, self._u_max = nominal.command_map("throttles")
        self._alloc = allocation_matrix(nominal.arm_length_m, nominal.yaw_torque_coefficient_m)
        self._alloc_inv = np.linalg.inv(self._alloc)
        self._thrust_min_N = float(min_thrust_ratio) * nominal.mass_kg * GRAVITY_MPS2
        self.thrust_mps2 = GRAVITY_MPS2
        self.rates_radps = np.zeros(3)
        self.last_thrust_per_throttle = self._k
        self.last_quat_desired = np.array([1.0, 0.0, 0.0, 0.0])
        self.last_attitude_sliding = np.zeros(3)
        self._ref0: np.ndarray | None = None
        self.moving = False

    @property
    def name(self) -> str:
        """``agent-rates``."""
        return "agent-rates"

    def bound_m(self) -> np.ndarray | None:
        """No tube."""
        return None

    def set_phi(self, phi: np.ndarray | float) -> None:
        """No boundary layer: ignored."""

    def update(self, t_s: float, est: State, ref: Reference) -> Command:
        """One control step with the held thrust and rates."""
        est = checked_state(est)
        if self._ref0 is None:
            self._ref0 = ref.position.copy()
        if not self.moving:
            moved = np.abs(ref.position - self._ref0).max() > 1e-6
            self.moving = bool(moved or np.abs(ref.velocity).max() > 1e-6)
        if not self.moving:
            zeros = np.zeros(4)
            return Command(zeros, 0.0, np.zeros(3), rotor_thrusts_N=zeros)
        g = self.attitude_gains
        moment, s_att = attitude_sliding_control(
            est.quat, est.omega, est.quat, self.rates_radps, np.zeros(3),
            self.nominal.inertia, g.lam, g.gain, g.phi,
        )  # fmt: skip
        thrust = max(self.thrust_mps2 * self.nominal.mass_kg, self._thrust_min_N)
        u = mix(thrust, moment, self._alloc_inv, self._k, self._u_max)
        self.position_loop.note_applied(0.25 * float(u.sum()))
        self.last_quat_desired = est.quat
        self.last_attitude_sliding = s_att
        rotor, thrust_cmd, moment_cmd = commanded_wrench(u, self._k, self._alloc)
        return Command(
            throttles=u,
            thrust_N=thrust_cmd,
            moment_Nm=moment_cmd,
            rotor_thrusts_N=rotor,
            output=ActuatorMode.THROTTLES,
            thrust_desired_N=thrust,
            moment_desired_Nm=moment,
        )


@dataclass(frozen=True)
class TrackView(StepView):
    """:class:`StepView` of Track-v0, plus the command the mixer applied last.

    Attributes:
        collective_applied: mean rotor throttle the mixer applied at the last control
            step (NaN before the first).
    """

    collective_applied: float


class TrackEnv(FlightEnv):
    """``tubefly/Track-v0``: fly the ``track`` figure-eight as the position loop.

    Args:
        action: ``"acceleration"`` (default) or ``"rates"`` (see the module docstring).
        scenario: a shipped hover or track scenario, or a scenario file (``track``).
        wind: disturbance kind (``none``, ``constant``, ``sine``, ``steps``, ``gusts``;
            None: the scenario's).
        mismatch: nominal-vs-true preset (``paper``, ``harsh``, ``exact``; None: the
            scenario's, ``paper`` for the shipped ones).
        action_hz: agent steps per second (must divide ``rates.control_hz``, 500 Hz);
            each action is held until the next step, the loops below it run at 500 Hz.
        horizons_s: times ahead of now, s, of the reference samples in the observation.
        effort_weight: weight of the effort term of the reward.
        accel_max_mps2: action bound of the acceleration (per axis) and of the
            collective's excess over g (rates), m/s^2.
        rate_max_radps: action bound of the body rates, rad/s.
        overrides: further scenario tables (e.g. ``{"mission": {"eight_s": 10.0}}``),
            validated like a file's. The fault monitor's reaction is ``none`` unless
            given (it would slow the reference the observation looks ahead on).

    Episodes start when the mission's wait on the ground ends (the motors idle before it
    whatever the action) and end with the mission (``truncated``) or with
    ``TRACKING_LOST``, a collision or out of bounds (``terminated``); the last ``info``
    is the flight summary (``status``, ``failure_cause``, the tracking metrics, ...).
    """

    def __init__(
        self,
        action: str = "acceleration",
        *,
        scenario: str = "track",
        wind: str | None = None,
        mismatch: str | None = None,
        action_hz: float = 100.0,
        horizons_s: Sequence[float] = (0.0, 0.1, 0.2, 0.5, 1.0),
        effort_weight: float = 0.01,
        accel_max_mps2: float = 20.0,
        rate_max_radps: float = 6.0,
        overrides: Mapping[str, Any] | None = None,
    ) -> None:
        self.action_kind = one_of("action", action, ACTIONS)
        ov = dict(overrides or {}) if isinstance(overrides, Mapping) else overrides
        if isinstance(ov, dict):
            ov.setdefault("monitor", {"reaction": "none"})
        super().__init__(scenario, wind=wind, mismatch=mismatch, overrides=ov)
        sc = self.scenario
        if sc.mission.kind is MissionKind.WORLD:
            raise ConfigError(
                "scenario: Track-v0 flies hover or track missions (for a world, use Forest-v0)"
            )
        hz = positive("action_hz", action_hz)
        every = sc.rates.physics_hz / hz
        if abs(every - round(every)) > 1e-9 * every:
            raise ConfigError(
                f"action_hz: {hz:g} Hz does not divide physics_hz = {sc.rates.physics_hz:g} Hz "
                "(allowed: control_hz divided by an integer)"
            )
        self._set_step_ticks(round(every), "action_hz")
        try:
            hs = tuple(float(h) for h in horizons_s)
        except (TypeError, ValueError):
            raise ConfigError(
                f"horizons_s: expected numbers >= 0, s (got {horizons_s!r})"
            ) from None
        if not hs or any(not (np.isfinite(h) and h >= 0.0) for h in hs):
            raise ConfigError(f"horizons_s: expected one or more numbers >= 0, s (got {hs!r})")
        self.horizons_s = hs
        self.effort_weight = positive("effort_weight", effort_weight, zero=True)
        self.accel_max_mps2 = positive("accel_max_mps2", accel_max_mps2)
        self.rate_max_radps = positive("rate_max_radps", rate_max_radps)
        limit = sc.mission.tracking_limit_m
        self.failure_cost_per_s = 1.0 if limit is None else float(limit)
        a = self.accel_max_mps2
        if self.action_kind == "acceleration":
            self.action_space = gym.spaces.Box(-a, a, shape=(3,), dtype=np.float32)
        else:
            w = self.rate_max_radps
            lo = np.array([0.0, -w, -w, -w], dtype=np.float32)
            hi = np.array([GRAVITY_MPS2 + a, w, w, w], dtype=np.float32)
            self.action_space = gym.spaces.Box(lo, hi, dtype=np.float32)
        names = ["v_x", "v_y", "v_z", "q_w", "q_x", "q_y", "q_z", "w_x", "w_y", "w_z"]
        names += ["acc_x", "acc_y", "acc_z", "ref_acc_x", "ref_acc_y", "ref_acc_z"]
        for h in hs:
            names += [f"ref_{q}_{ax}@{h:g}s" for q in ("dp", "v") for ax in "xyz"]
        self.obs_names: tuple[str, ...] = tuple(names)
        """Names of the observation's entries, in order (dp: reference minus estimate)."""
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(len(names),), dtype=np.float32
        )
        self._loop: AgentPositionLoop | None = None
        self._ctrl: FlightController | RateController | None = None
        self._mission: ReferenceSource | None = None

    # ----------------------------------------------------------------- building
    def _build(self, scenario: Scenario, world: Any) -> Flight:
        nominal = scenario.nominal_vehicle(self._truth)
        gains = resolve_gains(scenario.controller.kind)
        if self.action_kind == "acceleration":
            loop = AgentPositionLoop(nominal)
            ctrl: FlightController | RateController = FlightController(
                nominal,
                loop,
                gains.attitude,
                output=ActuatorMode.THROTTLES,
                acceleration_filter_s=gains.acceleration_filter_s,
                idle_until_motion=True,
                min_thrust_ratio=gains.min_thrust_ratio,
            )
        else:
            assert gains.attitude is not None
            ctrl = RateController(nominal, gains.attitude, min_thrust_ratio=gains.min_thrust_ratio)
            loop = ctrl.position_loop
        self._loop, self._ctrl = loop, ctrl
        flight = Flight(scenario, truth=self._truth, world=world, controller=ctrl)  # type: ignore[arg-type]
        self._mission = flight.slowdown.inner if flight.slowdown is not None else flight.reference
        return flight

    # ----------------------------------------------------------------- episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """A new flight (``seed``: forest-free here; wind phases and sensor noise)."""
        super().reset(seed=seed)
        first = round(self.scenario.mission.wait_s / self.dt_s)
        self._begin(seed, first)
        return self._observation(), {"t_s": self._t()}

    def _t(self) -> float:
        assert self.flight is not None
        return max(self.flight.tick, 0) * self.dt_s

    def _apply(self, action: np.ndarray) -> float:
        """Hold the action in the stand-in; its effort (normalised, squared)."""
        a = self._box_action(action)
        if self.action_kind == "acceleration":
            assert self._loop is not None
            self._loop.command = a
            return float(a @ a) / GRAVITY_MPS2**2
        ctrl = self._ctrl
        assert isinstance(ctrl, RateController)
        ctrl.thrust_mps2, ctrl.rates_radps = float(a[0]), a[1:].copy()
        w = a[1:] / self.rate_max_radps
        return ((a[0] - GRAVITY_MPS2) / GRAVITY_MPS2) ** 2 + float(w @ w)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``action`` for one agent step; (obs, reward, terminated, truncated, info)."""
        flight = self._require_flight()
        effort = self._apply(action)
        alive = self._advance()
        t = self._t() if alive else float(self.result.summary["sim_time_s"])  # type: ignore[union-attr]
        assert self._mission is not None
        err = float(np.linalg.norm(flight.plant.x[0:3] - self._mission.reference(t).position))
        reward = -(err + self.effort_weight * effort) * self.step_s
        obs = self._observation()
        if alive:
            return obs, reward, False, False, {"t_s": t, "tracking_error_m": err}
        terminated, truncated, info = self._ending()
        if terminated:
            left = max(self.scenario.duration_s - t, 0.0)
            reward -= self.failure_cost_per_s * left
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------- observation
    def _observation(self) -> np.ndarray:
        est = self._estimate()
        t = self._t()
        assert self._mission is not None
        now = self._mission.reference(t)
        parts = [estimate_vector(est)[3:], now.acceleration]
        for h in self.horizons_s:
            r = now if h == 0.0 else self._mission.reference(t + h)
            parts += [r.position - est.position, r.velocity]
        return float32(np.concatenate(parts))

    def view(self) -> TrackView:
        """What the flight software knows now (for :func:`~tubefly.envs.reference_policy`)."""
        flight = self._require_flight()
        assert self._mission is not None and self._loop is not None
        t = self._t()
        return TrackView(
            t_s=t,
            estimate=self._estimate(),
            reference=flight.reference.reference(t),  # what the controller gets at t
            step_s=self.step_s,
            collective_applied=self._loop.collective,
        )
