"""tubefly's tasks as Gymnasium environments (the ``gym`` extra: ``pip install tubefly[gym]``).

Importing this package registers two environments:

- ``tubefly/Track-v0`` (:class:`~tubefly.envs.track.TrackEnv`): the agent replaces the
  position loop on the ``track`` figure-eight, under the chosen wind and mismatch.
- ``tubefly/Forest-v0`` (:class:`~tubefly.envs.forest.ForestEnv`): the agent replaces the
  R-TIP planner in a world-1, world-2, thicket or world-file flight.

``gymnasium.make("tubefly.envs:tubefly/Forest-v0")`` imports it on the way.
:func:`reference_policy` flies either with the project's CASC + R-TIP stack.
Vectorised: ``gymnasium.make_vec(id, num_envs=n, vectorization_mode="sync")`` (or
``"async"``, one process per environment); there is no batched kernel yet.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as err:  # pragma: no cover - the extra is missing
    raise ImportError(
        "tubefly.envs needs Gymnasium: pip install 'tubefly[gym]' (gymnasium>=1.0)"
    ) from err

from tubefly.envs.forest import ForestEnv
from tubefly.envs.reference import CascPolicy, RtipPolicy, reference_policy
from tubefly.envs.track import TrackEnv

ENV_IDS = ("tubefly/Track-v0", "tubefly/Forest-v0")
"""The registered environments."""


def register_envs() -> None:
    """Register Track-v0 and Forest-v0 with Gymnasium (again is harmless)."""
    entry = {
        "tubefly/Track-v0": "tubefly.envs.track:TrackEnv",
        "tubefly/Forest-v0": "tubefly.envs.forest:ForestEnv",
    }
    for env_id, entry_point in entry.items():
        if env_id not in gymnasium.registry:
            # no max_episode_steps: the scenario's time limit ends an episode (truncated)
            gymnasium.register(id=env_id, entry_point=entry_point, disable_env_checker=False)


register_envs()

__all__ = [
    "ENV_IDS",
    "CascPolicy",
    "ForestEnv",
    "RtipPolicy",
    "TrackEnv",
    "reference_policy",
    "register_envs",
]
