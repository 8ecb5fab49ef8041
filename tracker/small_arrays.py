"""Small-array helpers of the per-frame path.

``np.count_nonzero`` and ``ndarray.nonzero`` skip the Python-level wrappers of
``ndarray.any``/``all`` and ``np.flatnonzero`` (about 3x faster on a few dozen entries, which
is what a frame's masks are); ``filled`` is ``np.full`` without its Python-level copy.
"""

from __future__ import annotations

import numpy as np


def any_true(mask: np.ndarray) -> np.bool:
    return np.count_nonzero(mask) > 0


def all_true(mask: np.ndarray) -> np.bool:
    return np.count_nonzero(mask) == mask.size


def true_indices(mask: np.ndarray) -> np.ndarray:
    """Indices of the true entries of a 1-D mask."""
    return mask.nonzero()[0]


def filled(shape, value, dtype=np.float64) -> np.ndarray:
    """``np.full`` without its Python-level copyto (a frame builds several small ones)."""
    out = np.empty(shape, dtype)
    out.fill(value)
    return out


def popcount(values: np.ndarray) -> np.ndarray:
    """Set bits of each integer (camera bit masks -> number of cameras)."""
    return np.bitwise_count(values)


def readonly(a: np.ndarray) -> np.ndarray:
    """``a``, made read-only (results share the tracker's columns, which it never mutates)."""
    a.setflags(write=False)
    return a


def with_rows(a: np.ndarray, rows: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A copy of ``a`` with ``a[rows] = values``."""
    out = a.copy()
    out[rows] = values
    return out
