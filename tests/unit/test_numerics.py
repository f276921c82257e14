"""The numerical platform line: it changes with what changes a flight's last bits."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import numba
import numpy as np
import pytest

from tubefly.numerics import _numpy_simd, numerical_platform

_LINE = "from tubefly.numerics import numerical_platform; print(numerical_platform())"


def _line_with(**env: str) -> str:
    return subprocess.run(
        [sys.executable, "-c", _LINE],
        env={**os.environ, **env},
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()


def test_the_line_names_the_machine_numpy_blas_and_numba() -> None:
    line = numerical_platform()
    assert line.startswith(platform.machine() + ";")
    assert f"numpy {np.__version__} (SIMD " in line
    assert f"numba {numba.__version__}" in line
    assert "BLAS " in line and "BLAS none loaded" not in line  # numpy links one
    assert numerical_platform() is numerical_platform()  # once a process
    assert _line_with() == line  # and the same in another process


def test_numpys_simd_routines_turned_off_change_the_line() -> None:
    enabled = _numpy_simd()
    if enabled.startswith(("baseline", "unknown")):
        pytest.skip(f"numpy dispatches no SIMD targets on this CPU ({enabled})")
    # arccos's last bits change with them (seen: AVX2 against the X86_V2 baseline)
    off = _line_with(NPY_DISABLE_CPU_FEATURES=enabled.replace("+", " "))
    assert f"(SIMD {enabled})" not in off and "(SIMD baseline " in off


@pytest.mark.skipif(platform.machine() != "x86_64", reason="OpenBLAS kernel names of x86-64")
def test_another_openblas_kernel_changes_the_line() -> None:
    # Prescott's kernels run on any x86-64; world 1 seed 0 flew 27.34 s with them, 28.34
    # s with Haswell's (README: Conventions, determinism)
    assert "openblas" in numerical_platform()
    assert _line_with(OPENBLAS_CORETYPE="Prescott") != numerical_platform()
