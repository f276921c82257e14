"""Start-up benchmarks: ``import tubefly``, ``tubefly --help``, and the first flight.

Each runs in a fresh interpreter (``sys.executable``), timed from process start to
exit. ``cold_start_s`` is the first flight with an empty compile cache (``NUMBA_CACHE_DIR``
pointed at a new temporary folder: every kernel compiled, as in a fresh install without
the warm-up); ``warm_start_s`` the same flight with the cache the warm-up
(:mod:`tubefly.bench.warm`) or any earlier flight filled.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

FIRST_FLIGHT = ("-m", "tubefly.cli", "fly", "world1", "--json")
"""The first flight of the README: ``tubefly fly world1``, summary on stdout."""


def _run_s(args: tuple[str, ...], env: dict[str, str] | None = None) -> float:
    """Wall seconds of ``python args`` from process start to exit (must succeed)."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


def bench_startup(repeats: int = 5, *, cold: bool = True) -> dict[str, float]:
    """Medians over ``repeats`` runs of the import and the help, and the first flights, s.

    ``import_s``: ``python -c "import tubefly"``; ``help_s``: ``tubefly --help``;
    ``warm_start_s``: ``tubefly fly world1 --json`` with the compile cache as it is;
    ``cold_start_s`` (with ``cold``): the same with an empty cache (one run, 30-60 s
    on a 2-core machine: every kernel compiled, the perception and planning half in
    :class:`~tubefly.bench.warm.CompileHelper`'s second process); ``casc_first_update_s``
    (with ``cold``): a process's first CASC ``update``, also with an empty cache.
    """
    out = {
        "import_s": float(np.median([_run_s(("-c", "import tubefly")) for _ in range(repeats)])),
        "help_s": float(
            np.median([_run_s(("-m", "tubefly.cli", "--help")) for _ in range(repeats)])
        ),
    }
    out["warm_start_s"] = _run_s(FIRST_FLIGHT)  # also fills the cache if it was empty
    if cold:
        for key, args in (("cold_start_s", FIRST_FLIGHT), ("casc_first_update_s", FIRST_UPDATE)):
            with tempfile.TemporaryDirectory(prefix="tubefly-numba-") as cache:
                out[key] = _run_s(args, env={**os.environ, "NUMBA_CACHE_DIR": cache})
    return out


FIRST_UPDATE = ("-c", "from tubefly.bench.startup import first_casc_update; first_casc_update()")
"""A process that builds the CASC flight controller and calls its ``update`` once."""


def first_casc_update() -> None:
    """One CASC ``update`` (position loop, attitude loop, mixer) from a fresh controller."""
    from tubefly.bench.core import bench_controller_inputs
    from tubefly.control.factory import make_flight_controller

    nominal, est, ref = bench_controller_inputs()
    make_flight_controller("casc", nominal).update(0.002, est, ref)
