"""The perception benchmark: a depth frame, the obstacle count and the collision check."""

from __future__ import annotations

import numpy as np

from tubefly.bench.timing import median_us
from tubefly.sensing.depth import DepthCamera
from tubefly.sensing.obstacles import count_obstacles
from tubefly.world.collision import CollisionChecker
from tubefly.world.forest import world1


def bench_perception(repeats: int = 200) -> dict[str, float]:
    """Median timings of the perception chain in world 1 (seed 0), microseconds.

    After one warm-up call each (compilation), times over ``repeats`` runs:
    ``depth_frame_world1_us`` (one noisy 64 x 48 frame, cloud included, from poses along
    y = 0, z = 1.5 m inside the forest), ``obstacle_count_us`` (:func:`count_obstacles`
    on such a cloud) and ``collision_check_us`` (one :meth:`CollisionChecker.check`,
    averaged over batches of 100 calls).
    """
    world = world1(0)
    camera = DepthCamera()
    rng = np.random.default_rng(0)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    xs = np.linspace(12.0, 64.0, 27)
    poses = []
    for x in xs:
        p = np.array([x, 0.0, 1.5])
        if np.all(np.hypot(*(world.pole_xy - p[:2]).T) - world.pole_radius > 0.5):
            poses.append(p)
    frames = [camera.render(world, p, q, p, q, rng) for p in poses]  # warm-up
    count_obstacles(frames[0].points_world)
    checker = CollisionChecker(world, 0.3)
    checker.check(poses[0])

    k = [0]

    def frame() -> None:
        p = poses[k[0] % len(poses)]
        k[0] += 1
        camera.render(world, p, q, p, q, rng)

    def count() -> None:
        count_obstacles(frames[k[0] % len(frames)].points_world)
        k[0] += 1

    def collide() -> None:
        checker.check(poses[k[0] % len(poses)])
        k[0] += 1

    return {
        "depth_frame_world1_us": median_us(frame, repeats, batch=1),
        "obstacle_count_us": median_us(count, repeats, batch=1),
        "collision_check_us": median_us(collide, repeats, batch=100),
    }
