"""Compile, and cache on disk, every kernel a flight runs: once, after installing.

numba compiles a kernel the first time it is called with a new combination of argument
types and keeps the machine code in ``__pycache__`` next to the sources (or under
``NUMBA_CACHE_DIR``), where every later process finds it. A first flight in a fresh
install would otherwise spend most of its wall time compiling (``tubefly bench``'s
``cold_start_s``); ``make``'s set-up runs this module once instead:

    .venv/bin/python -m tubefly.bench.warm

It flies the shipped scenarios a first flight or sweep meets (world 1 with CASC, the
thicket, the figure-eight track, and hover with each position loop) and prints what it
took.

Compiling is single-threaded, and a world flight's kernels fall in two halves of about
equal compile time with no kernel in common: the flight loop
(:func:`tubefly.sim.kernel.fly_ticks` and what it calls) and the perception and planning
kernels the depth frames call from Python. With an empty cache, :class:`CompileHelper`
compiles the second half in another process (:func:`perceive_along_plan`) while the
flight compiles the first, and the flight waits for it before its first frame, then
loads those kernels from the cache. ``tubefly fly`` and this warm-up use it.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tubefly.sim.loop import Flight
    from tubefly.sim.scenario import Scenario

WARM_FLIGHTS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("world1", {}),
    ("thicket", {"timeout_s": 8.0}),
    ("track", {}),
    ("hover", {"controller": {"kind": "pid"}}),
    ("hover", {"controller": {"kind": "pid-matched"}}),
    ("hover", {"controller": {"kind": "se3"}}),
    ("hover", {"disturbance": {"kind": "gusts"}}),
)
"""(scenario, overrides) of the warm-up flights: together they call every kernel."""


def warm(flights: tuple[tuple[str, dict[str, Any]], ...] = WARM_FLIGHTS) -> list[tuple[str, float]]:
    """Fly ``flights``; returns (name, wall s) of each (the first pays the compilation).

    The first flight, a world flight, compiles with a :class:`CompileHelper`.
    """
    from tubefly.sim.loop import fly
    from tubefly.sim.scenario import load_scenario

    out = []
    for name, overrides in flights:
        t0 = time.perf_counter()
        scenario = load_scenario(name, **overrides)
        helper = CompileHelper.start_if_cold(scenario)
        try:
            fly(scenario, before_first_frame=None if helper is None else helper.wait)
        finally:
            if helper is not None:
                helper.wait()
        label = name + "".join(f" {k}={v}" for k, v in overrides.items())
        out.append((label, time.perf_counter() - t0))
    return out


def perceive_along_plan(scenario: Scenario, duration_s: float = 6.0) -> Flight | None:
    """Run a world flight's perception and planning along its own plan (None: no world).

    The flight's camera, obstacle count, Phi law, map and planner are built as
    :class:`~tubefly.sim.loop.Flight` builds them, and every depth frame of the first
    ``duration_s`` (s) is seen from the planner's reference pose (perfect tracking: the
    take-off, then the cruise with its replans), so that each kernel they call is
    compiled with the argument types of the real flight. Nothing is flown: the flight
    loop's kernels are not compiled. Returns the flight, not flown, whose perception
    and planner ran.
    """
    import numpy as np

    from tubefly.dynamics.plant import POS, QUAT, VEL
    from tubefly.rotation import quat_from_yaw
    from tubefly.sim.loop import Flight
    from tubefly.types import State

    flight = Flight(scenario)
    perception = flight.perception
    if perception is None:
        return None
    planner = flight.planner
    rng = np.random.default_rng(0)
    x = flight.plant.x.copy()
    hz = scenario.rates.camera_hz
    for k in range(round(duration_s * hz) + 1):
        t = k / hz
        ref = planner.reference(t)
        quat = quat_from_yaw(ref.yaw)
        x[POS], x[VEL], x[QUAT] = ref.position, ref.velocity, quat
        perception.on_frame(t, x, State(ref.position, ref.velocity, quat, np.zeros(3)), rng)
    return flight


def _planning_cached() -> bool:
    """Whether the compile cache holds the planner's candidate search (else: cold).

    Read from numba's cache of that kernel (its index file); where numba keeps it
    elsewhere than this version knows, the cache is taken as warm (no helper). The
    search, which calls the candidate check, is the planning half's costliest compile.
    """
    from tubefly.planning.rtip import _search_grid

    index = getattr(getattr(getattr(_search_grid, "_cache", None), "_cache_file", None),
                    "_index_path", None)  # fmt: skip
    return index is None or os.path.exists(index)


class CompileHelper:
    """A second process compiling a world flight's perception and planning kernels.

    It runs :func:`perceive_along_plan` on the same scenario with the same compile cache
    (``NUMBA_CACHE_DIR``, set by ``import tubefly``), so the kernels it compiles are
    cached for this process to load. Its output is discarded: if it fails, the flight
    compiles those kernels itself (slower, the same flight).
    """

    def __init__(self, scenario: Scenario) -> None:
        fd, name = tempfile.mkstemp(prefix="tubefly-warm-", suffix=".pickle")
        with os.fdopen(fd, "wb") as f:
            pickle.dump(scenario, f)
        self._scenario_file = Path(name)
        self.returncode: int | None = None
        """The helper's exit code once :meth:`wait` returned (negative: killed)."""
        self._process: subprocess.Popen[bytes] | None = subprocess.Popen(
            [sys.executable, "-m", "tubefly.bench.warm", "--perceive", name],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    @classmethod
    def start_if_cold(cls, scenario: Scenario) -> CompileHelper | None:
        """A helper for a world ``scenario`` when the cache lacks its planning kernels."""
        if scenario.world is None or _planning_cached():
            return None
        return cls(scenario)

    def wait(self, timeout_s: float = 600.0) -> None:
        """Wait until the helper is done (killed after ``timeout_s``), and clean up."""
        if self._process is None:
            return
        try:
            self._process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        self.returncode = self._process.returncode
        self._process = None
        self._scenario_file.unlink(missing_ok=True)


def main(argv: list[str] | None = None) -> None:
    """Warm the cache and say how long each flight took (``--perceive FILE``: the helper)."""
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--perceive"] and len(args) == 2:
        with open(args[1], "rb") as f:
            perceive_along_plan(pickle.load(f))
        return
    t0 = time.perf_counter()
    for label, wall in warm():
        print(f"tubefly warm-up: {label}: {wall:.1f} s", flush=True)
    print(f"tubefly warm-up: compiled kernels cached in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
