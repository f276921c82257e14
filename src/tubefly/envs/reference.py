"""The project's own stack as a policy: CASC for Track-v0, R-TIP for Forest-v0.

:func:`reference_policy` returns a callable ``policy(obs) -> action`` that flies the
environment with tubefly's method, so a learner's score sits beside it in one table.
It sees what the flight software sees and nothing else: the environment's
:meth:`view` (the observer's estimate, the reference, the depth frames with their
estimated poses, the buffer, the mission's start, goal and box), plus the stack it
owns (its own CASC position loop, or its own :class:`~tubefly.planning.rtip.RtipPlanner`
fed with the environment's frames). It never reads the truth.

- Track-v0, ``acceleration``: CASC's throttle vector u divided by the nominal b^-1, the
  acceleration that makes the nominal mixer command u (CASC's own mixer scales by its
  thrust-gain estimate instead: the thrust is the same, the moments differ by that
  factor). ``rates``: the collective of the same vector, and the body rates on the
  sliding attitude loop's surface (the desired rates plus 2 Lambda_a times the attitude
  error, as :attr:`~tubefly.control.stack.FlightController.last_rate_command`).
- Forest-v0, ``velocity``: R-TIP's reference velocity at the end of the step (so the
  environment's reference meets R-TIP's velocity at every step end and its position up
  to the ramp's quadrature error); ``acceleration``: the constant acceleration that
  reaches it; ``primitive``: the sampled direction nearest R-TIP's, or the stop when
  R-TIP is not cruising; with ``yaw="agent"``, R-TIP's yaw rate over the step. The
  policy attaches its planner to the environment (:meth:`ForestEnv.attach_planner`), so
  the boundary layer widens only when R-TIP's committed plan keeps the larger buffer,
  as in ``tubefly fly``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tubefly.control.attitude import attitude_error
from tubefly.control.casc import CascPositionLoop
from tubefly.control.factory import resolve_gains
from tubefly.control.flatness import flat_attitude
from tubefly.envs.forest import ForestEnv
from tubefly.envs.track import TrackEnv
from tubefly.errors import ConfigError
from tubefly.planning.candidates import sample_directions
from tubefly.planning.config import PlannerStatus
from tubefly.planning.rtip import RtipPlanner
from tubefly.rotation import quat_to_rotmat, rotate, yaw_of
from tubefly.types import GRAVITY_MPS2

E_Z = np.array([0.0, 0.0, 1.0])


class CascPolicy:
    """Track-v0 flown by CASC (its own position loop, on the environment's estimates)."""

    def __init__(self, env: TrackEnv) -> None:
        self.env = env
        self._episode_t = np.inf
        self.reset()

    def reset(self) -> None:
        """A fresh CASC (nominal estimates) for a new episode."""
        sc = self.env.scenario
        nominal = sc.nominal_vehicle(self.env._truth)
        gains = resolve_gains("casc")
        self.casc = CascPositionLoop(nominal, gains.position)
        self.b_inv_nominal = self.casc.b_inv_nominal
        self.attitude = gains.attitude
        self._ref0: np.ndarray | None = None
        self._last_t: float | None = None
        self._moving = False

    def __call__(self, obs: Any = None) -> np.ndarray:
        """CASC's action for the environment's state now."""
        view = self.env.view()
        if self._last_t is not None and view.t_s <= self._last_t:
            self.reset()  # the environment was reset
        ref, est = view.reference, view.estimate
        if self._ref0 is None:
            self._ref0 = ref.position.copy()
        moved = np.abs(ref.position - self._ref0).max() > 1e-6
        if not self._moving and not (moved or np.abs(ref.velocity).max() > 1e-6):
            self._last_t = view.t_s
            return self._hover()
        dt = 0.0 if not self._moving else view.t_s - float(self._last_t)  # type: ignore[arg-type]
        if self._moving and np.isfinite(view.collective_applied):
            self.casc.note_applied(view.collective_applied)
        self._moving = True
        self._last_t = view.t_s
        a, a_dot, a_ddot, _ = self.casc.step(view.t_s, est, ref, dt)
        a_nominal = a * (self.casc.b_inv_hat / self.b_inv_nominal)
        if self.env.action_kind == "acceleration":
            return (a_nominal - GRAVITY_MPS2 * E_Z).astype(np.float32)
        q_d, w_d, _ = flat_attitude(a, a_dot, a_ddot, ref.yaw, ref.yaw_rate)
        q_e = attitude_error(est.quat, q_d)
        rates = quat_to_rotmat(q_e).T @ w_d - 2.0 * self.attitude.lam * q_e[1:4]
        z_body = rotate(est.quat, E_Z)
        c = float(a_nominal @ z_body)
        return np.concatenate([[c], rates]).astype(np.float32)

    def _hover(self) -> np.ndarray:
        if self.env.action_kind == "acceleration":
            return np.zeros(3, dtype=np.float32)
        return np.array([GRAVITY_MPS2, 0.0, 0.0, 0.0], dtype=np.float32)


class RtipPolicy:
    """Forest-v0 flown by R-TIP (its own planner, fed with the environment's frames)."""

    def __init__(self, env: ForestEnv) -> None:
        self.env = env
        self.planner: RtipPlanner | None = None
        self._episode = -1
        self._fed_t = -np.inf

    def _start(self, view: Any) -> RtipPlanner:
        self.planner = RtipPlanner(
            view.planner,
            start_position=view.start_m,
            goal=view.goal_m,
            start_yaw=view.start_yaw_rad,
            fence=view.fence,
        )
        self._episode = view.episode
        self._fed_t = -np.inf
        self.env.attach_planner(self.planner)
        return self.planner

    def __call__(self, obs: Any = None) -> np.ndarray | int:
        """R-TIP's action for the frames received since the last step."""
        view = self.env.view()
        planner = self.planner
        if planner is None or view.episode != self._episode:
            planner = self._start(view)
        for f in view.frames:
            if f.t_s > self._fed_t:
                planner.on_cloud(
                    f.t_s,
                    f.points_world,
                    f.estimate,
                    f.buffer_m,
                    view=f.view,
                    floor_buffer_m=f.floor_buffer_m,
                )
                self._fed_t = f.t_s
        t1 = view.t_s + view.step_s
        r1 = planner.reference(t1)
        kind = self.env.action_kind
        if kind == "primitive":
            return self._primitive(planner, view)
        if kind == "velocity":
            out = list(r1.velocity)
        else:
            out = list((r1.velocity - view.reference.velocity) / view.step_s)
        if self.env.yaw_mode == "agent":
            out.append((r1.yaw - view.reference.yaw) / view.step_s)
        return np.asarray(out, dtype=np.float32)

    def _primitive(self, planner: RtipPlanner, view: Any) -> int:
        cfg = view.planner
        n = cfg.n_azimuth * cfg.n_elevation
        if planner.status is not PlannerStatus.CRUISE:
            return n  # R-TIP is stopping (or holding at the goal): the stop
        dirs = sample_directions(float(yaw_of(view.estimate.quat)), cfg)
        return int(np.argmax(dirs @ planner.primitive.direction))


def reference_policy(env: Any) -> CascPolicy | RtipPolicy:
    """The project's own stack as a policy for ``env`` (a Track-v0 or Forest-v0, wrapped or not).

    Returns a callable ``policy(obs) -> action`` (the observation is not needed: the
    policy reads the environment's flight-software view). Call it once per step, after
    ``reset`` and each ``step``; it notices a reset by itself.
    """
    base = getattr(env, "unwrapped", env)
    if isinstance(base, TrackEnv):
        return CascPolicy(base)
    if isinstance(base, ForestEnv):
        return RtipPolicy(base)
    raise ConfigError(
        f"env: reference_policy needs a tubefly Track-v0 or Forest-v0 (got {type(base).__name__})"
    )
