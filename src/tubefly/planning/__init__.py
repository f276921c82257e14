"""Local planning: R-TIP's named steps, the planner composing them, tube coupling, Phi laws.

- :mod:`~tubefly.planning.config`: parameters, status and the per-cycle report;
- :mod:`~tubefly.planning.primitives`: R-TIP's closed-form, per-axis, jerk- and
  acceleration-limited velocity changes, the stops and the take-off climb;
- :mod:`~tubefly.planning.memory`: what the planner knows of the obstacles (the map);
- :mod:`~tubefly.planning.candidates`: directions, their costs, their primitives;
- :mod:`~tubefly.planning.check`: collision checking (batched sphere tracing, band);
- :mod:`~tubefly.planning.select`: the cost of checked candidates and the stops;
- :mod:`~tubefly.planning.yaw`: the rate-limited heading;
- :mod:`~tubefly.planning.rtip`: the planner (:class:`RtipPlanner`), one cycle per cloud;
- :mod:`~tubefly.planning.tube`: the collision buffer from the controller's tube and the
  boundary-layer (Phi) laws.

Contract with the simulation loop: on every depth frame call
``planner.on_cloud(t, points_world, est, buffer_m)`` (``buffer_m`` from
:func:`collision_buffer`), feed the report's ``goal_path_clear`` and the obstacle count to
the Phi law's ``update``; at the controller rate call ``planner.reference(t)``.
"""

from tubefly.planning.config import PlannerConfig, PlannerCounters, PlannerStatus, PlanReport
from tubefly.planning.primitives import AxisLimits, Primitive
from tubefly.planning.rtip import RtipPlanner
from tubefly.planning.tube import (
    BufferMode,
    ClearPathPhiLaw,
    CountPhiLaw,
    FixedPhiLaw,
    PhiLawConfig,
    PhiLawKind,
    collision_buffer,
    make_phi_law,
)

__all__ = [
    "AxisLimits",
    "BufferMode",
    "ClearPathPhiLaw",
    "CountPhiLaw",
    "FixedPhiLaw",
    "PhiLawConfig",
    "PhiLawKind",
    "PlanReport",
    "PlannerConfig",
    "PlannerCounters",
    "PlannerStatus",
    "Primitive",
    "RtipPlanner",
    "collision_buffer",
    "make_phi_law",
]
