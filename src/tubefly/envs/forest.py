"""``tubefly/Forest-v0``: the agent replaces the planner in a forest flight.

The flight is a world flight of tubefly (``world1``, ``world2``, ``thicket`` or a world
file): depth camera, observer, obstacle count, Phi law, collision buffer, CASC, attitude
loop and mixer all fly as in ``tubefly fly``; only R-TIP is replaced, by
:class:`AgentPlanner`, which turns the agent's action into the continuous reference the
position loop follows. One agent step per depth frame (62.5 Hz). The take-off is R-TIP's
(wait, then a vertical climb to ``planner.takeoff_altitude_m``); the first step comes at
the first frame after it, hovering.

Actions (``action=``), held over the step from the reference's state at its start:

- ``velocity`` (default): the velocity (3,) m/s, W, the reference reaches at the end of
  the step; its velocity ramps linearly to it (acceleration constant over the step,
  at most ``accel_max_mps2`` per axis), its position is the ramp's integral. So a policy
  that gives a smooth trajectory's velocity at the step ends (the reference policy
  gives R-TIP's) is flown with the same velocity at every step end.
- ``acceleration``: the reference acceleration (3,) m/s^2, W, over the step.
- ``primitive``: ``Discrete(n + 1)``, one of R-TIP's primitives: direction i of the
  planner's sampled field of view (``n_azimuth * n_elevation``, in the level frame of
  the estimated heading, :func:`~tubefly.planning.candidates.sample_directions`) at
  R-TIP's speed toward the goal (:func:`~tubefly.planning.candidates.approach_speed`),
  or, for i = n, R-TIP's stop. Unchecked: collision checking is the agent's task.

Yaw (``yaw=``): ``agent`` (default for continuous actions): a fourth action entry, the
yaw rate, rad/s, so the action is (4,); or ``motion`` (default, and the only choice, for
``primitive``): R-TIP's step 9, toward the reference velocity, rate-limited
(:func:`~tubefly.planning.yaw.yaw_segment`), and the action (3,). The heading is the
camera's, so it is the planner's to choose: R-TIP turns in place when stuck at rest and
toward the goal near it, which ``motion`` cannot fly (world 1, seed 0: R-TIP stuck at
x = 44 m until the time-out with ``motion``).

Observation (``Dict``, float32; estimates only, never truth): ``state`` (13,) estimated
position m (W), velocity m/s, attitude quaternion [w, x, y, z] (B -> W), body rates
rad/s; ``goal`` (3,) goal minus estimated position, m; ``reference`` (9,) reference
position minus estimated position, reference velocity and acceleration now; ``depth``
(H, W) the newest depth image (z-depth, m; no return = the camera's range) reduced by
the minimum over blocks to ``depth_shape``; ``bound`` (3,) the tube CASC guarantees per
axis, m (zeros for a controller without one); ``buffer`` (1,) the collision buffer the
flight software uses (radius + tube + estimate uncertainty), m.

Reward: ``progress_weight`` times the decrease of the true distance to the goal over
the step, m; ``goal_bonus`` on reaching the goal, minus ``collision_penalty`` on a
collision (or a numerical failure), minus ``box_penalty`` on leaving the world box.
``terminated`` on those, ``truncated`` at the scenario's time-out; the last ``info`` is
the flight summary (``failure_cause`` included, :mod:`tubefly.sim.failure`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from tubefly.envs.base import FlightEnv, StepView, float32, one_of, positive
from tubefly.errors import ConfigError
from tubefly.planning.candidates import approach_speed, sample_directions
from tubefly.planning.config import PlannerConfig, PlannerCounters, PlanReport
from tubefly.planning.map import DepthView
from tubefly.planning.primitives import Primitive
from tubefly.planning.yaw import YawSegment, yaw_segment
from tubefly.rotation import yaw_of
from tubefly.sim.loop import ExitStatus, Flight
from tubefly.sim.scenario import MissionKind, Scenario
from tubefly.types import Reference, State

ACTIONS = ("velocity", "acceleration", "primitive")
"""The action kinds of Forest-v0."""
YAWS = ("motion", "agent")
"""Who steers the heading: R-TIP's yaw law on the reference velocity, or the agent."""
WORLD_SCENARIOS = {"world1": "world1", "world2": "world2", "thicket": "thicket"}
"""World presets and the shipped scenario that flies each."""


@dataclass(frozen=True)
class Frame:
    """One depth frame as the planner receives it (flight software: estimated pose).

    Attributes: t_s s; points_world (n, 3) m, W, the cloud (ground returns removed);
    estimate, the state estimate it was taken with; buffer_m, the collision buffer, m;
    view, the depth image with its estimated camera pose; floor_buffer_m, how far above
    the ground planned positions must stay, m (radius plus the vertical tube).
    """

    t_s: float
    points_world: np.ndarray
    estimate: State
    buffer_m: float
    view: DepthView | None
    floor_buffer_m: float = 0.0


class AgentPlanner:
    """The planner's place in the loop (:class:`~tubefly.sim.loop.Planner`), taken by the agent.

    It flies R-TIP's take-off, then follows :meth:`command` (one per agent step). It keeps
    the frames it receives (``frames``, cleared by the environment at each step) and
    reports a cycle that certified nothing. ``plan_check``: who answers
    :meth:`plan_clear` (the boundary layer may widen only if the committed plan keeps the
    wider buffer); None: nothing is committed, so yes.
    """

    record_checks = False

    def __init__(
        self,
        config: PlannerConfig,
        *,
        start: np.ndarray,
        goal: np.ndarray,
        start_yaw: float,
        action: str,
        yaw: str,
        step_s: float,
        accel_max_mps2: float,
    ) -> None:
        self.config = config
        self.goal = np.asarray(goal, dtype=float)
        self.action, self.yaw_mode = action, yaw
        self.step_s, self.accel_max = float(step_s), float(accel_max_mps2)
        self.takeoff = Primitive.takeoff(
            0.0,
            np.asarray(start, dtype=float),
            config.takeoff_altitude_m,
            wait_s=config.takeoff_wait_s,
            speed_mps=config.takeoff_speed_mps,
            j_max=config.j_max_mps3,
            a_max=config.a_max_mps2,
        )
        self._prim: Primitive = self.takeoff
        self._ramp: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._yaw = YawSegment(0.0, float(start_yaw))
        self.frames: list[Frame] = []
        self.plan_check: Callable[[float, float], bool] | None = None
        self._clouds = 0

    @property
    def n_directions(self) -> int:
        """Sampled directions of the ``primitive`` action (the stop is one more)."""
        return self.config.n_azimuth * self.config.n_elevation

    def state(self, t_s: float) -> np.ndarray:
        """(4, 3) reference position m, velocity m/s, acceleration m/s^2, jerk m/s^3 at t."""
        if self._ramp is None:
            return self._prim.state(t_s)
        t0, p0, v0, a = self._ramp
        tau = max(t_s - t0, 0.0)
        return np.stack([p0 + v0 * tau + 0.5 * a * tau * tau, v0 + a * tau, a, np.zeros(3)])

    def reference(self, t_s: float) -> Reference:
        """Flat outputs at ``t_s`` (s); snap zero, yaw from the yaw segment."""
        s = self.state(t_s)
        yaw, rate = self._yaw.at(t_s)
        return Reference(s[0], s[1], s[2], s[3], np.zeros(3), yaw=yaw, yaw_rate=rate)

    def command(self, t_s: float, action: np.ndarray | int, est: State) -> None:
        """Follow ``action`` from ``t_s`` (s) on, from the reference's state there."""
        cfg = self.config
        p, v, a, _ = self.state(t_s)
        yaw_now, _ = self._yaw.at(t_s)
        if self.action == "primitive":
            i = int(action)  # type: ignore[arg-type]
            if i >= self.n_directions:
                self._prim = Primitive.stop(
                    t_s, p, v, a, a_stop=cfg.a_stop_mps2, j_max=cfg.j_stop_mps3
                )
            else:
                d = sample_directions(float(yaw_of(est.quat)), cfg)[i]
                speed = approach_speed(float(np.linalg.norm(self.goal - p)), cfg)
                self._prim = Primitive.velocity_change(t_s, p, v, a, speed * d, limits=cfg.limits)
            self._ramp = None
            v_now = v
        else:
            u = np.asarray(action, dtype=float)
            if self.action == "velocity":
                acc = (u[:3] - v) / self.step_s
            else:
                acc = u[:3]
            acc = np.clip(acc, -self.accel_max, self.accel_max)
            self._ramp = (float(t_s), p.copy(), v.copy(), acc)
            v_now = v
        if self.yaw_mode == "agent":
            w = cfg.yaw_rate_max_radps
            rate = float(np.clip(np.asarray(action)[3], -w, w))
            self._yaw = YawSegment(t_s, yaw_now, rate, math.inf)
        else:
            self._yaw = yaw_segment(t_s, yaw_now, v_now, cfg)

    def on_cloud(
        self,
        t_s: float,
        points_world: np.ndarray,
        est: State,
        buffer_m: float,
        *,
        view: DepthView | None = None,
        floor_buffer_m: float = 0.0,
        layer_can_thin: bool = False,
    ) -> PlanReport:
        """Keep the frame for the observation; report a cycle that certified nothing.

        ``layer_can_thin`` is not the agent's concern.
        """
        self._clouds += 1
        self.frames.append(
            Frame(float(t_s), points_world, est, float(buffer_m), view, float(floor_buffer_m))
        )
        status = "takeoff" if t_s < self.takeoff.end_s else "cruise"
        return PlanReport(
            t_s=float(t_s),
            latency_ms=0.0,
            replanned=False,
            emergency=False,
            n_candidates_checked=0,
            direction=np.zeros(3),
            goal_path_clear=False,
            status=status,
            buffer_m=float(buffer_m),
        )

    def plan_clear(self, t_s: float, buffer_m: float) -> bool:
        """Whether the committed plan keeps ``buffer_m``: ``plan_check``'s answer, else True."""
        return True if self.plan_check is None else bool(self.plan_check(t_s, buffer_m))

    @property
    def counters(self) -> PlannerCounters:
        """Clouds received (nothing is planned here)."""
        return PlannerCounters(clouds=self._clouds)


@dataclass(frozen=True)
class ForestView(StepView):
    """:class:`StepView` of Forest-v0: the frames since the last step and the mission.

    Attributes:
        frames: depth frames received since the last step (at reset: the take-off's).
        buffer_m: the collision buffer now, m.
        start_m, goal_m: (3,) start and goal, m, W; start_yaw_rad: initial heading, rad.
        fence: ``(lo, hi)`` (3,) the world box, m, W.
        planner: the scenario's planner parameters.
        episode: counts resets (a reference policy restarts its planner when it changes).
    """

    frames: tuple[Frame, ...]
    buffer_m: float
    start_m: np.ndarray
    goal_m: np.ndarray
    start_yaw_rad: float
    fence: tuple[np.ndarray, np.ndarray]
    planner: PlannerConfig
    episode: int


class ForestEnv(FlightEnv):
    """``tubefly/Forest-v0``: fly a forest to its goal as the planner.

    Args:
        world: ``world1`` (default), ``world2``, ``thicket`` (each with its shipped
            scenario) or a world file (``.toml``/``.json``, flown with ``world1``'s).
        action: ``velocity`` (default), ``acceleration`` or ``primitive`` (module
            docstring).
        yaw: ``agent`` (a fourth action entry, the yaw rate, rad/s; the default for
            continuous actions) or ``motion`` (the default for ``primitive``).
        wind: disturbance kind (None: the scenario's, ``sine`` for the shipped worlds).
        mismatch: ``paper``, ``harsh`` or ``exact`` (None: the scenario's).
        depth_shape: (rows, columns) of the depth observation; must divide the camera's
            (48, 64).
        speed_max_mps: bound of the velocity action, m/s (per axis).
        accel_max_mps2: bound of the acceleration action and of the velocity ramp's
            acceleration, m/s^2 (per axis).
        progress_weight, goal_bonus, collision_penalty, box_penalty: the reward's terms.
        overrides: further scenario tables (e.g. ``{"timeout_s": 30, "world":
            {"n_poles": 50}}``), validated like a file's.
    """

    def __init__(
        self,
        world: str = "world1",
        *,
        action: str = "velocity",
        yaw: str | None = None,
        wind: str | None = None,
        mismatch: str | None = None,
        depth_shape: Sequence[int] = (24, 32),
        speed_max_mps: float = 10.0,
        accel_max_mps2: float = 12.0,
        progress_weight: float = 1.0,
        goal_bonus: float = 100.0,
        collision_penalty: float = 100.0,
        box_penalty: float = 100.0,
        overrides: Mapping[str, Any] | None = None,
    ) -> None:
        self.action_kind = one_of("action", action, ACTIONS)
        if yaw is None:
            yaw = "motion" if self.action_kind == "primitive" else "agent"
        self.yaw_mode = one_of("yaw", yaw, YAWS)
        if self.action_kind == "primitive" and self.yaw_mode == "agent":
            raise ConfigError(
                "yaw: 'agent' needs a continuous action (allowed with action 'primitive': motion)"
            )
        if not isinstance(world, str) or not world:
            raise ConfigError(f"world: expected a preset name or a world file (got {world!r})")
        ov = dict(overrides or {}) if isinstance(overrides, Mapping) else overrides
        scenario = WORLD_SCENARIOS.get(world)
        if scenario is None:
            if not world.lower().endswith((".toml", ".json")):
                raise ConfigError(
                    f"world: unknown world {world!r} (allowed: {', '.join(WORLD_SCENARIOS)}, "
                    "or a .toml/.json world file)"
                )
            scenario = "world1"
            if isinstance(ov, dict):
                ov["world"] = {**dict(ov.get("world", {})), "name": world}
        super().__init__(scenario, wind=wind, mismatch=mismatch, overrides=ov)
        sc = self.scenario
        if sc.mission.kind is not MissionKind.WORLD:
            raise ConfigError("overrides: Forest-v0 flies world missions (mission.kind 'world')")
        self._set_step_ticks(sc.rates.ticks("camera_hz"), "overrides.rates.camera_hz")
        cam = sc.camera
        try:
            rows, cols = (int(n) for n in depth_shape)
        except (TypeError, ValueError):
            raise ConfigError(
                f"depth_shape: expected (rows, columns) (got {depth_shape!r})"
            ) from None
        if rows < 1 or cols < 1 or cam.height_px % rows or cam.width_px % cols:
            raise ConfigError(
                f"depth_shape: ({rows}, {cols}) must divide the camera's "
                f"({cam.height_px}, {cam.width_px}) (rows, columns)"
            )
        self.depth_shape = (rows, cols)
        self.max_range_m = float(cam.max_range_m)
        self.speed_max_mps = positive("speed_max_mps", speed_max_mps)
        self.accel_max_mps2 = positive("accel_max_mps2", accel_max_mps2)
        self.progress_weight = positive("progress_weight", progress_weight, zero=True)
        self.goal_bonus = positive("goal_bonus", goal_bonus, zero=True)
        self.collision_penalty = positive("collision_penalty", collision_penalty, zero=True)
        self.box_penalty = positive("box_penalty", box_penalty, zero=True)
        cfg = sc.planner
        if self.action_kind == "primitive":
            self.action_space = gym.spaces.Discrete(cfg.n_azimuth * cfg.n_elevation + 1)
        else:
            bound = self.speed_max_mps if self.action_kind == "velocity" else self.accel_max_mps2
            lo = [-bound] * 3 + ([-cfg.yaw_rate_max_radps] if self.yaw_mode == "agent" else [])
            hi = [-x for x in lo]
            self.action_space = gym.spaces.Box(
                np.array(lo, dtype=np.float32), np.array(hi, dtype=np.float32), dtype=np.float32
            )
        vec = lambda n: gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)  # noqa: E731
        self.observation_space = gym.spaces.Dict(
            {
                "state": vec(13),
                "goal": vec(3),
                "reference": vec(9),
                "depth": gym.spaces.Box(
                    0.0, self.max_range_m, shape=self.depth_shape, dtype=np.float32
                ),
                "bound": gym.spaces.Box(0.0, np.inf, shape=(3,), dtype=np.float32),
                "buffer": gym.spaces.Box(0.0, np.inf, shape=(1,), dtype=np.float32),
            }
        )
        self.planner: AgentPlanner | None = None
        self.episode = 0
        self._companion: Any = None
        self._goal = np.zeros(3)
        self._distance = 0.0

    # ----------------------------------------------------------------- building
    def _build(self, scenario: Scenario, world: Any) -> Flight:
        start = np.array(world.start, dtype=float)
        self._goal = np.array(world.goal, dtype=float)
        self._fence = (world.bounds_min.copy(), world.bounds_max.copy())
        self.planner = AgentPlanner(
            scenario.planner,
            start=start,
            goal=self._goal,
            start_yaw=scenario.initial.yaw_rad,
            action=self.action_kind,
            yaw=self.yaw_mode,
            step_s=self.step_s,
            accel_max_mps2=self.accel_max_mps2,
        )
        self._start = start
        return Flight(scenario, truth=self._truth, world=world, planner=self.planner)

    def attach_planner(self, planner: Any) -> None:
        """Let a planner agent that commits to plans take part in the boundary-layer logic.

        As R-TIP does in ``tubefly fly``: its ``plan_clear(t, buffer)`` decides whether
        the layer may widen, and its ``last_report`` (of the newest frame it planned on)
        is the cycle report the Phi law reads at the next frame. None detaches. Reset
        detaches too.
        """
        self._companion = planner
        if self.planner is not None:
            self.planner.plan_check = None if planner is None else planner.plan_clear

    # ------------------------------------------------------------------ episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """A new flight: ``seed`` gives the forest (preset worlds), the wind and the noise."""
        super().reset(seed=seed)
        self.episode += 1
        self._companion = None
        cfg = self.scenario.planner
        takeoff = Primitive.takeoff(
            0.0,
            np.zeros(3),
            cfg.takeoff_altitude_m,
            wait_s=cfg.takeoff_wait_s,
            speed_mps=cfg.takeoff_speed_mps,
            j_max=cfg.j_max_mps3,
            a_max=cfg.a_max_mps2,
        )
        self._begin(seed, math.ceil(takeoff.end_s / self.dt_s - 1e-9))
        assert self.flight is not None
        self._distance = float(np.linalg.norm(self.flight.plant.x[0:3] - self._goal))
        return self._observation(), {"t_s": self._t()}

    def _t(self) -> float:
        assert self.flight is not None
        return max(self.flight.tick, 0) * self.dt_s

    def step(
        self, action: np.ndarray | int
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Follow ``action`` for one frame; (obs, reward, terminated, truncated, info)."""
        flight = self._require_flight()
        planner = self.planner
        assert planner is not None
        action = self._checked(action)
        est = flight.estimate
        assert est is not None
        planner.command(self._t(), action, est)
        planner.frames = []
        companion = self._companion
        if companion is not None and getattr(companion, "last_report", None) is not None:
            assert flight.perception is not None
            flight.perception.last_report = companion.last_report
        alive = self._advance()
        d = float(np.linalg.norm(flight.plant.x[0:3] - self._goal))
        reward = self.progress_weight * (self._distance - d)
        self._distance = d
        obs = self._observation()
        if alive:
            return obs, reward, False, False, {"t_s": self._t()}
        terminated, truncated, info = self._ending()
        status = self.result.status  # type: ignore[union-attr]
        if status is ExitStatus.GOAL_REACHED:
            reward += self.goal_bonus
        elif status in (ExitStatus.COLLISION, ExitStatus.NUMERICAL_FAILURE):
            reward -= self.collision_penalty
        elif status is ExitStatus.OUT_OF_BOUNDS:
            reward -= self.box_penalty
        return obs, reward, terminated, truncated, info

    def _checked(self, action: Any) -> np.ndarray | int:
        if self.action_kind == "primitive":
            n = int(self.action_space.n)  # type: ignore[attr-defined]
            i = int(np.asarray(action).reshape(()))
            if not 0 <= i < n:
                raise ValueError(f"action: expected an integer in [0, {n}) (got {action!r})")
            return i
        return self._box_action(action)

    # ------------------------------------------------------------- observation
    def _depth(self) -> np.ndarray:
        """The newest depth image, no return = range, min over blocks, (rows, cols) float32."""
        flight = self.flight
        assert flight is not None and self.planner is not None
        rows, cols = self.depth_shape
        frames = self.planner.frames
        view = frames[-1].view if frames else None
        if view is None:
            return np.full(self.depth_shape, self.max_range_m, dtype=np.float32)
        d = np.where(np.isfinite(view.depth), view.depth, self.max_range_m)
        h, w = d.shape
        d = d.reshape(rows, h // rows, cols, w // cols).min(axis=(1, 3))
        return float32(np.clip(d, 0.0, self.max_range_m))

    def _observation(self) -> dict[str, np.ndarray]:
        flight = self.flight
        assert flight is not None and self.planner is not None
        est = self._estimate()
        ref = self.planner.state(self._t())
        bound = flight.controller.bound_m()
        p = flight.perception
        buffer = p.buffer_m if p is not None and np.isfinite(p.buffer_m) else 0.0
        return {
            "state": float32(np.concatenate([est.position, est.velocity, est.quat, est.omega])),
            "goal": float32(self._goal - est.position),
            "reference": float32(np.concatenate([ref[0] - est.position, ref[1], ref[2]])),
            "depth": self._depth(),
            "bound": float32(np.zeros(3) if bound is None else np.maximum(bound, 0.0)),
            "buffer": float32([max(buffer, 0.0)]),
        }

    def view(self) -> ForestView:
        """What the flight software knows now (for :func:`~tubefly.envs.reference_policy`)."""
        flight = self._require_flight()
        planner = self.planner
        assert planner is not None and flight.perception is not None
        t = self._t()
        return ForestView(
            t_s=t,
            estimate=self._estimate(),
            reference=planner.reference(t),
            step_s=self.step_s,
            frames=tuple(planner.frames),
            buffer_m=float(flight.perception.buffer_m),
            start_m=self._start.copy(),
            goal_m=self._goal.copy(),
            start_yaw_rad=float(self.scenario.initial.yaw_rad),
            fence=(self._fence[0].copy(), self._fence[1].copy()),
            planner=self.scenario.planner,
            episode=self.episode,
        )
