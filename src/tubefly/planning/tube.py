"""Coupling the controller's tube to the planner: collision buffer and Phi laws.

Lopez, Slotine, How, "Robust Collision Avoidance via Sliding Control", ICRA 2018:

- Sec. IV-C: while ``|s| <= Phi`` the tracking error obeys ``|x~| <= Phi / lambda``
  per axis (the RCI tube). Sec. V / Fig. 3a: the planner inflates the obstacles by that
  bound ("the planner adjusts the collision buffer around the vehicle to accommodate for
  large/small tracking error", Sec. VII-A). ``RTIP.md``: the authors' buffer is
  ``0.3 + Phi / lambda``, the vehicle radius plus the bound (:func:`collision_buffer`).
- Sec. V / Fig. 3b: Phi may follow the perceived clutter, tight among obstacles and loose
  in the open (:class:`CountPhiLaw`); the authors' code used a clear-path law instead
  (``RTIP.md``, :class:`ClearPathPhiLaw`); :class:`FixedPhiLaw` keeps Phi constant.

Units: Phi has the unit of the sliding variable s of the position loop, m/s; dPhi/dt is
in m/s^2.

Time-varying Phi (Slotine & Li, Applied Nonlinear Control, sec. 7.2; not in the paper):
the boundary layer stays attractive only if Phi changes slowly enough, and the controller
must add ``max(0, -dPhi/dt)`` to its robustness gain. So every law here makes Phi a
**continuous, piecewise-linear function of time** with a bounded slope: an update at a
cloud commits to a slope (``phi_dot``) until the next update, ending at the new target
if that is reached first. ``value(t)`` and ``rate(t)`` give Phi and dPhi/dt at any
controller time; ``update`` returns Phi at the update time.
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np
from pydantic import Field, model_validator

from tubefly.config import StrictModel

# --------------------------------------------------------------------------- buffer


class BufferMode(StrEnum):
    """How the planner's collision buffer is chosen."""

    TUBE = "tube"
    """Vehicle radius + the controller's current tracking-error bound Phi / lambda
    (the paper's coupling)."""
    FIXED = "fixed"
    """A fixed buffer (the authors' setup, 0.4 m); the PID baseline flies with it."""


def collision_buffer(
    mode: BufferMode | str,
    vehicle_radius_m: float,
    bound_m: float | np.ndarray,
    fixed_buffer_m: float = 0.4,
) -> float:
    """Collision buffer, m: how far the planned path must stay from every obstacle point.

    Args:
        mode: :class:`BufferMode` (``"tube"`` or ``"fixed"``).
        vehicle_radius_m: radius of the sphere holding the vehicle, m (RTIP.md: 0.3).
        bound_m: the controller's current tracking-error bound, m: a scalar (a bound on
            the horizontal error's norm), or per axis (3,) in W (Phi_i / lambda), whose
            horizontal part bounds the error's norm by sqrt(b_x^2 + b_y^2): the
            per-axis guarantee is a box, and its corner is the farthest point (obstacles
            are vertical poles; altitude has its own band).
        fixed_buffer_m: the buffer of mode ``"fixed"``, m (0.4, the authors' setup).

    Returns:
        ``vehicle_radius_m + bound`` (tube) or ``fixed_buffer_m`` (fixed).
    """
    mode = BufferMode(mode)
    if mode is BufferMode.FIXED:
        return float(fixed_buffer_m)
    b = np.asarray(bound_m, dtype=float)
    bound = float(b) if b.ndim == 0 else float(np.hypot(*b.reshape(-1)[:2]))
    return float(vehicle_radius_m) + bound


# ------------------------------------------------------------------------ Phi laws


class PhiLawKind(StrEnum):
    """Which boundary-layer thickness law runs."""

    FIXED = "fixed"
    """Phi = ``phi_fixed`` always."""
    COUNT = "count"
    """The paper's obstacle-count law (Fig. 3b): Phi(N) decreasing from ``phi_max`` at
    N = 0 to ``phi_min`` at N >= ``n_sat``, rate-limited by ``phi_rate_max``."""
    CLEAR_PATH = "clear_path"
    """The authors' clear-path law (RTIP.md): up by ``p_dot`` per cloud after more than
    ``clear_clouds`` consecutive clouds with a clear goal path, else down by ``p_dot``."""


class PhiLawConfig(StrictModel):
    """Parameters of the Phi law (a ``[phi_law]`` table). Phi in m/s.

    Attributes:
        kind: which law (:class:`PhiLawKind`).
        phi_fixed: Phi of the fixed law, m/s (assumed 1.0).
        phi_min: tightest Phi, m/s (RTIP.md: 0.5).
        phi_max: loosest Phi, m/s (RTIP.md: 2.0).
        n_sat: obstacle count at and above which the count law gives ``phi_min``
            (assumed 6: with a 60 deg, 6 m view, 6 poles is already a forest).
        exponent: shape of the count law between 0 and ``n_sat``: Phi = phi_min +
            (phi_max - phi_min) (1 - N / n_sat)^exponent (assumed 2: convex, so the first
            obstacles tighten Phi most; 1 is linear). Fig. 3b shows a decreasing curve
            without numbers.
        phi_rate_max: max |dPhi/dt| of the count law, m/s^2 (assumed 0.6: min to max in
            2.5 s, the clear-path law's pace at 60 Hz).
        clear_clouds: clear-path law: consecutive clear clouds needed before Phi grows
            (RTIP.md: "more than 30").
        p_dot: clear-path law: change of Phi per cloud, m/s (RTIP.md: 0.01).
        cloud_period_s: clear-path law: the time over which each step of ``p_dot`` is
            spread, s (set it to the camera period: 1/60 s at the paper's 60 Hz).
        initial: Phi before the first update, m/s; None: ``phi_min`` (the tight,
            conservative start of the authors' law; ``phi_fixed`` for the fixed law).
    """

    kind: PhiLawKind = PhiLawKind.COUNT
    phi_fixed: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    phi_min: float = Field(0.5, gt=0.0, allow_inf_nan=False)
    phi_max: float = Field(2.0, gt=0.0, allow_inf_nan=False)
    n_sat: int = Field(6, ge=1)
    exponent: float = Field(2.0, gt=0.0, allow_inf_nan=False)
    phi_rate_max: float = Field(0.6, gt=0.0, allow_inf_nan=False)
    clear_clouds: int = Field(30, ge=0)
    p_dot: float = Field(0.01, gt=0.0, allow_inf_nan=False)
    cloud_period_s: float = Field(1.0 / 60.0, gt=0.0, allow_inf_nan=False)
    initial: float | None = Field(None, gt=0.0, allow_inf_nan=False)

    @model_validator(mode="after")
    def _ordered(self) -> PhiLawConfig:
        if not self.phi_min < self.phi_max:
            raise ValueError(f"phi_min ({self.phi_min:g}) must be < phi_max ({self.phi_max:g})")
        return self


class _RampedPhi:
    """Base of the laws: Phi(t) continuous and piecewise linear.

    From ``(t_k, phi_k)`` at slope ``rate`` until ``t_stop``, constant after.
    """

    config: PhiLawConfig

    def __init__(self, phi0: float) -> None:
        self._t = -math.inf
        self._phi = float(phi0)
        self._rate = 0.0
        self._t_stop = -math.inf
        self.n_updates = 0

    def value(self, t_s: float) -> float:
        """Phi at time ``t_s`` (s), m/s (constant before the first update)."""
        if not math.isfinite(self._t) or t_s <= self._t:
            return self._phi
        return self._phi + self._rate * (min(t_s, self._t_stop) - self._t)

    def rate(self, t_s: float) -> float:
        """dPhi/dt at ``t_s`` (s), m/s^2."""
        if math.isfinite(self._t) and self._t <= t_s < self._t_stop:
            return self._rate
        return 0.0

    @property
    def phi(self) -> float:
        """Phi at the last update, m/s."""
        return self._phi

    @property
    def thinnest(self) -> float:
        """The thinnest Phi this law gives, m/s (``phi_min``; the fixed law's own)."""
        return self.config.phi_min

    @property
    def phi_dot(self) -> float:
        """dPhi/dt committed at the last update, m/s^2 (0 once the target is reached)."""
        return self._rate

    def _commit(self, t_s: float, target: float, rate_max: float) -> float:
        """At ``t_s``: Phi(t_s), then head for ``target`` at ``rate_max`` (> 0)."""
        phi = self.value(t_s)
        self._t, self._phi = float(t_s), phi
        err = target - phi
        if abs(err) < 1e-15:
            self._rate, self._t_stop = 0.0, float(t_s)
        else:
            self._rate = math.copysign(rate_max, err)
            self._t_stop = float(t_s) + abs(err) / rate_max
        self.n_updates += 1
        return phi


class FixedPhiLaw(_RampedPhi):
    """Phi constant (``phi_fixed``); dPhi/dt = 0."""

    def __init__(self, config: PhiLawConfig) -> None:
        super().__init__(config.phi_fixed)
        self.config = config

    def update(
        self, t_s: float, n_obstacles: int, goal_path_clear: bool, *, squeeze: bool = False
    ) -> float:
        """Phi (m/s) at ``t_s``; the inputs are ignored (and so is ``initial``)."""
        return self._commit(t_s, self.config.phi_fixed, 1.0)

    @property
    def thinnest(self) -> float:
        """The thinnest Phi this law gives, m/s (``phi_fixed``)."""
        return self.config.phi_fixed


def phi_of_count(n_obstacles: int, config: PhiLawConfig) -> float:
    """The count law's target, Fig. 3b: Phi as a decreasing function of N, m/s.

    ``phi_min + (phi_max - phi_min) (1 - min(N, n_sat) / n_sat)^exponent``: ``phi_max``
    at N = 0, ``phi_min`` at N >= ``n_sat``, strictly decreasing in between.
    """
    c = config
    frac = 1.0 - min(max(int(n_obstacles), 0), c.n_sat) / c.n_sat
    return c.phi_min + (c.phi_max - c.phi_min) * frac**c.exponent


class CountPhiLaw(_RampedPhi):
    """The paper's obstacle-count law (Fig. 3b), rate-limited (not in paper).

    On each cloud the target is :func:`phi_of_count` of the obstacle count N
    (:mod:`tubefly.sensing.obstacles`: by default the obstacles of the new cloud and of
    the map within 6 m); Phi moves toward it at ``phi_rate_max`` (m/s^2), continuously.
    """

    def __init__(self, config: PhiLawConfig) -> None:
        super().__init__(config.phi_min if config.initial is None else config.initial)
        self.config = config

    def update(
        self, t_s: float, n_obstacles: int, goal_path_clear: bool, *, squeeze: bool = False
    ) -> float:
        """Phi (m/s) at ``t_s`` after seeing ``n_obstacles``; ``goal_path_clear`` unused.

        ``squeeze``: the planner could commit to no candidate; the target is ``phi_min``
        (clutter tightens the layer; not in the paper).
        """
        c = self.config
        target = c.phi_min if squeeze else phi_of_count(n_obstacles, c)
        return self._commit(t_s, target, c.phi_rate_max)


class ClearPathPhiLaw(_RampedPhi):
    """The authors' clear-path law (RTIP.md, "Coupling with the controller").

    Start at ``phi_min``. On each cloud: if the goal-directed primitive is collision-free
    (and no detour is followed: with :class:`~tubefly.planning.rtip.RtipPlanner` a clear
    goal path is always taken, so the report's ``goal_path_clear`` carries both), count
    it; once more than ``clear_clouds`` consecutive clouds were clear, Phi rises by
    ``p_dot``; any other cloud resets the count and lowers Phi by ``p_dot``; Phi stays in
    ``[phi_min, phi_max]``. Each step of ``p_dot`` is spread linearly over one
    ``cloud_period_s`` (so dPhi/dt = p_dot / period, 0.6 m/s^2 at 60 Hz).
    """

    def __init__(self, config: PhiLawConfig) -> None:
        super().__init__(config.phi_min if config.initial is None else config.initial)
        self.config = config
        self.clear_count = 0
        self.target = self.phi

    def update(
        self, t_s: float, n_obstacles: int, goal_path_clear: bool, *, squeeze: bool = False
    ) -> float:
        """Phi (m/s) at ``t_s``; ``n_obstacles`` unused.

        ``target`` follows the authors' discrete law exactly (one step of ``p_dot`` per
        cloud); Phi(t) ramps to it within one ``cloud_period_s``. ``squeeze`` (nothing
        could be committed to) counts as a cloud that is not clear.
        """
        c = self.config
        clear = goal_path_clear and not squeeze
        self.clear_count = self.clear_count + 1 if clear else 0
        step = c.p_dot if self.clear_count > c.clear_clouds else -c.p_dot
        self.target = min(max(self.target + step, c.phi_min), c.phi_max)
        return self._commit(t_s, self.target, c.p_dot / c.cloud_period_s)


PhiLaw = FixedPhiLaw | CountPhiLaw | ClearPathPhiLaw


def make_phi_law(config: PhiLawConfig) -> PhiLaw:
    """The Phi law the config asks for."""
    if config.kind is PhiLawKind.FIXED:
        return FixedPhiLaw(config)
    if config.kind is PhiLawKind.COUNT:
        return CountPhiLaw(config)
    return ClearPathPhiLaw(config)
