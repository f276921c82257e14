"""The kernels' array helpers (tubefly/arrays.py)."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from tubefly.arrays import copy_into


@njit
def _into_row_slice(rows: np.ndarray, k: int, lo: int, hi: int, source: np.ndarray) -> None:
    copy_into(rows[k, lo:hi], source)


def test_copy_into_is_the_slice_assignment() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        rows = rng.normal(size=(4, 9))
        lo = int(rng.integers(0, 8))
        hi = int(rng.integers(lo + 1, 10))
        source = rng.normal(size=hi - lo)
        want = rows.copy()
        want[2, lo:hi] = source
        _into_row_slice(rows, 2, lo, hi, source)
        assert np.array_equal(rows, want)  # the same bits, the rest untouched


def test_copy_into_refuses_a_source_of_another_size() -> None:
    rows = np.zeros((2, 5))
    with pytest.raises(ValueError, match="differ in size"):
        _into_row_slice(rows, 0, 1, 4, np.ones(2))
    assert not rows.any()
