"""The numerical platform a flight ran on: what, besides the code, decides its last bits.

A scenario and a seed give the same flight, bit for bit, on one machine. Across machines
they need not: OpenBLAS picks its kernels for the CPU at run time (numpy's dot products
go through it), numpy its SIMD routines (``arccos``, ``arctan2``, ``sin``, ``exp``...), and
their last bits differ; in a forest one bit can send the planner down another path. A
sweep row records this platform so that a report can say when its rows come from more
than one (README: Conventions, determinism).
"""

from __future__ import annotations

import functools
import os
import platform

import numpy as np


def _numpy_simd() -> str:
    """The SIMD dispatch targets numpy has enabled here (after ``NPY_DISABLE_CPU_FEATURES``)."""
    try:  # numpy >= 2 keeps them in numpy._core, numpy 1.26 in numpy.core
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # pragma: no cover - numpy 1.26
        from numpy.core import _multiarray_umath as umath  # type: ignore[no-redef]
    features = getattr(umath, "__cpu_features__", {})
    baseline = list(getattr(umath, "__cpu_baseline__", []))
    dispatch = [t for t in getattr(umath, "__cpu_dispatch__", []) if features.get(t)]
    return "+".join(dispatch) or ("baseline " + "+".join(baseline) if baseline else "unknown")


def _blas() -> str:
    """The BLAS library numpy links: its name, version and kernel (OpenBLAS's choice).

    Only the library numpy links (found by its path), so that another package's BLAS,
    loaded in some processes and not in others, does not change the line; all loaded
    BLAS libraries where numpy's is not told apart (a system BLAS).
    """
    from threadpoolctl import threadpool_info

    blas = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    numpy_dir = os.path.dirname(os.path.realpath(np.__file__))  # wheels: numpy.libs beside it
    own = [i for i in blas if os.path.realpath(i.get("filepath", "")).startswith(numpy_dir)]
    libs = sorted(
        {
            f"{i.get('internal_api', '?')} {i.get('version') or '?'} {i.get('architecture') or '?'}"
            for i in (own or blas)
        }
    )
    return ", ".join(libs) or "none loaded"


@functools.cache
def numerical_platform() -> str:
    """One line naming what decides a flight's last bits besides tubefly's own code.

    The machine's architecture, numpy's version and SIMD targets, numpy's BLAS (with the
    kernel OpenBLAS chose for this CPU), numba's version and the C library. Two processes
    whose lines differ may fly a scenario and seed differently; the line does not name
    every such cause (the CPU model, say), so equal lines make equal flights likely, not
    certain. Computed once a process.
    """
    import numba

    libc, libc_version = platform.libc_ver()
    return (
        f"{platform.machine() or '?'}; numpy {np.__version__} (SIMD {_numpy_simd()}); "
        f"BLAS {_blas()}; numba {numba.__version__}; {libc or 'libc'} {libc_version or '?'}"
    )
