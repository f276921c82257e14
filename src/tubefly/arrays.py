"""Small compiled array helpers shared by the kernels.

:func:`copy_into` replaces ``view[:] = source`` in compiled code: numba compiles, for
an assignment of an array into a slice, the formatting of its shape-mismatch message,
and with it about 35 string kernels, 3-4 s of a process's first compilation.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def copy_into(view: np.ndarray, source: np.ndarray) -> None:
    """``view[:] = source`` for 1-D arrays, element by element (sizes must match)."""
    if view.shape[0] != source.shape[0]:
        raise ValueError("copy_into: the source and the view differ in size")
    for i in range(source.shape[0]):
        view[i] = source[i]
