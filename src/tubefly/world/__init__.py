"""Pole forests (world 1 and 2 of the paper, world files) and collision truth.

The click command ``tubefly world`` lives in :mod:`tubefly.commands.world` (not imported
here, so the simulator does not pull in click, rich or matplotlib).
"""

from tubefly.world.collision import CollisionChecker, CollisionResult, Hit, check_collision_nb
from tubefly.world.forest import (
    POLE_HEIGHT_M,
    POLE_RADIUS_M,
    PRESETS,
    Section,
    World,
    WorldGeometry,
    generate_forest,
    load_world,
    preset,
    save_world,
    world1,
    world2,
)

__all__ = [
    "POLE_HEIGHT_M",
    "POLE_RADIUS_M",
    "PRESETS",
    "CollisionChecker",
    "CollisionResult",
    "Hit",
    "Section",
    "World",
    "WorldGeometry",
    "check_collision_nb",
    "generate_forest",
    "load_world",
    "preset",
    "save_world",
    "world1",
    "world2",
]
