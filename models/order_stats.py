"""The median of a small 1-D array, without ``np.median``'s per-call set-up.

``np.median`` partitions the array and averages the middle one or two values; on the few hundred
values of a frame its argument handling costs several times the partition itself. ``median`` is
the same computation: the same partition, the same mean of the middle pair in the array's own
dtype, and NaN wherever there is one.
"""

from __future__ import annotations

import numpy as np

__all__ = ["median"]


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
