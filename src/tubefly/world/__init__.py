"""Pole forests (world 1 and 2 of the paper, the thicket generator, world files) and truth.

Presets are registered in :data:`~tubefly.world.forest.PRESETS` by name: ``world1`` and
``world2`` by :mod:`tubefly.world.forest`, ``thicket`` (out-of-distribution forests) by
this package's import of :mod:`tubefly.world.thicket`.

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
from tubefly.world.thicket import thicket

PRESETS.setdefault("thicket", thicket)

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
    "thicket",
    "world1",
    "world2",
]
