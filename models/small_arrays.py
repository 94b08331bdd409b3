"""Medians and norms of the small arrays of a frame, without numpy's per-call set-up.

On a few hundred values (or three), ``np.median`` and ``np.linalg.norm`` spend several times
their arithmetic on argument handling. These are the same computations, value for value:

- ``median``: ``np.median``'s partition and mean of the middle pair in the array's own dtype,
  NaN wherever there is one;
- ``row_norms``: ``np.linalg.norm(x, axis=1)``, the square root of the summed squares;
- ``norm``: ``np.linalg.norm(v)`` of a vector, the square root of ``v.dot(v)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["median", "norm", "row_norms"]


def median(a: np.ndarray) -> np.floating:
    """``np.median`` of a 1-D float array: the value and the dtype (NaN if any value is)."""
    a = np.asarray(a)
    n = a.size
    if a.ndim != 1 or n < 2:
        return np.median(a)
    h = n // 2
    if n % 2:
        part = np.partition(a, (h, n - 1))
        mid = part[h]
    else:
        part = np.partition(a, (h - 1, h, n - 1))
        mid = (part[h - 1] + part[h]) / 2
    # the largest value is last; a NaN sorts there
    return part[n - 1] if np.isnan(part[n - 1]) else mid


def row_norms(x: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(x, axis=1)`` of a real float array (N, D)."""
    return np.sqrt(np.add.reduce(x * x, axis=1))


def norm(v: np.ndarray) -> float:
    """``np.linalg.norm(v)`` of a real float vector (D,), as a float."""
    return float(np.sqrt(v.dot(v)))
