"""What a flight can record besides its log: clouds, the planner's map, planning cycles.

Collected by the loop only when asked (``Flight(..., record_every=N)``), every N-th depth
frame, and drawn by :func:`tubefly.viz.recording.write_recording`. Plain data: the sim
layer knows nothing of how they are drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CloudEvent:
    """One depth frame's point cloud, drawn at ``world/camera/cloud`` from time ``t``.

    Attributes:
        t: simulated time of the frame, s.
        points: (n, 3) points, m, world frame (the cloud as the flight software built it).
    """

    t: float
    points: np.ndarray


@dataclass(frozen=True)
class MapEvent:
    """The planner's map (its cloud memory) at time ``t``, drawn at ``world/planner/map``.

    Attributes:
        t: simulated time, s.
        points: (n, 3) points held in the map, m, world frame.
    """

    t: float
    points: np.ndarray


@dataclass(frozen=True)
class PlanEvent:
    """One planning cycle: what was checked and what was committed, at time ``t``.

    Each path is a (k, 3) polyline, m, world frame (a primitive sampled in time).

    Attributes:
        t: simulated time of the cycle, s.
        candidates_free: candidates found free of the buffered obstacles.
        candidates_blocked: candidates found blocked.
        committed: the primitive the planner committed to (None: none).
        backup: the committed backup (stopping) primitive (None: none).
        emergency_stop: whether the cycle ended in an emergency stop.
    """

    t: float
    candidates_free: Sequence[np.ndarray] = field(default_factory=tuple)
    candidates_blocked: Sequence[np.ndarray] = field(default_factory=tuple)
    committed: np.ndarray | None = None
    backup: np.ndarray | None = None
    emergency_stop: bool = False


RecordingEvent = CloudEvent | MapEvent | PlanEvent
"""Anything :func:`~tubefly.viz.recording.write_recording` takes in ``events``."""
