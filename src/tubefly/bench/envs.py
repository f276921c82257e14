"""The Gymnasium environments' speed: steps per second, and what the wrapper adds.

Each environment is flown for whole episodes by :func:`~tubefly.envs.reference_policy`
(CASC on Track-v0, R-TIP on Forest-v0), with the wall time split three ways: inside the
flight (:meth:`~tubefly.sim.loop.Flight.advance` and ``finish``: the loop ``tubefly fly``
runs), inside the policy's planner (R-TIP's cycles, which the plain flight runs too; for
Track-v0 the policy's CASC steps, which replace the flight's own), and the rest: the
wrapper (observations, the reference from the actions, Gymnasium's wrappers, the view).
``*_overhead_pct`` is the rest over the other two. The plain flight of the same
scenario and seed is timed beside it (``*_flight_realtime_factor``); its trajectory is
not the environment's (Forest-v0's reference ramps between frames where R-TIP's is
cubic), so only the split compares the same work.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np


@contextmanager
def _timing(cls: type, names: tuple[str, ...], total: list[float]) -> Iterator[None]:
    """Add the wall time spent in ``cls``'s methods ``names`` to ``total[0]``."""
    saved = {n: getattr(cls, n) for n in names}

    def timed(fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                total[0] += time.perf_counter() - t0

        return wrapper

    for n, fn in saved.items():
        setattr(cls, n, timed(fn))
    try:
        yield
    finally:
        for n, fn in saved.items():
            setattr(cls, n, fn)


def episode_split(env: Any, seed: int, inner: tuple[type, tuple[str, ...]]) -> dict[str, float]:
    """One episode with the reference policy: steps, simulated s, and the wall time split."""
    from tubefly.envs import reference_policy
    from tubefly.sim.loop import Flight

    policy = reference_policy(env)
    flight_s, inner_s = [0.0], [0.0]
    with _timing(Flight, ("advance", "finish"), flight_s), _timing(*inner, inner_s):
        wall0 = time.perf_counter()
        obs, _ = env.reset(seed=seed)
        steps = 0
        while True:
            obs, _, term, trunc, info = env.step(policy(obs))
            steps += 1
            if term or trunc:
                break
        wall = time.perf_counter() - wall0
    return {
        "steps": float(steps),
        "sim_s": float(info["sim_time_s"]),
        "wall_s": wall,
        "flight_s": flight_s[0],
        "inner_s": inner_s[0],
        "status": info["status"],
    }


def _summarise(prefix: str, runs: list[dict[str, Any]], plain: list[float]) -> dict[str, float]:
    steps = sum(r["steps"] for r in runs)
    wall = sum(r["wall_s"] for r in runs)
    work = sum(r["flight_s"] + r["inner_s"] for r in runs)
    return {
        f"{prefix}_env_steps_per_s": steps / wall,
        f"{prefix}_env_realtime_factor": sum(r["sim_s"] for r in runs) / wall,
        f"{prefix}_env_overhead_pct": 100.0 * (wall - work) / work,
        f"{prefix}_flight_realtime_factor": float(np.median(plain)),
    }


def bench_envs(seeds: tuple[int, ...] = (1, 2)) -> dict[str, float]:
    """Steps per second of Track-v0 and Forest-v0 with the reference policy, and overheads.

    Track-v0: the ``track`` figure-eight (41 s), actions at 100 Hz; Forest-v0: world 1
    (sine crosswind), one step per depth frame (62.5 Hz). ``seeds``: one episode each.
    """
    import gymnasium as gym

    import tubefly.envs  # noqa: F401  (registers the environments)
    from tubefly.control.casc import CascPositionLoop
    from tubefly.planning.rtip import RtipPlanner
    from tubefly.sim.loop import fly
    from tubefly.sim.scenario import load_scenario

    out: dict[str, float] = {}
    cases = (
        ("track", "tubefly/Track-v0", {}, "track", (CascPositionLoop, ("step",))),
        ("forest", "tubefly/Forest-v0", {}, "world1", (RtipPlanner, ("on_cloud",))),
    )
    for prefix, env_id, kwargs, scenario, inner in cases:
        env = gym.make(env_id, **kwargs)
        episode_split(env, seeds[0], inner)  # warm-up: loads (or compiles) the machine code
        runs = [episode_split(env, s, inner) for s in seeds]
        plain = [fly(load_scenario(scenario, seed=s)).summary["realtime_factor"] for s in seeds]
        env.close()
        out.update(_summarise(prefix, runs, plain))
    return out


if __name__ == "__main__":  # pragma: no cover - a manual run
    for key, value in bench_envs().items():
        print(f"{key:36s} {value:10.2f}")
