"""Membership tests of feature ids, the per-frame set operation of the levels.

``np.isin`` spends most of its time, on a few hundred ids, choosing and setting up its method; the
ids of one frame are few, so one sort and one binary search answer the same question in a fraction
of that.
"""

from __future__ import annotations

import numpy as np

__all__ = ["isin_ids"]


def isin_ids(values: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """``np.isin(values, ids)``: a bool array of ``values``' shape, True where a value is one of
    ``ids`` (integers; any order, repeats allowed)."""
    values = np.asarray(values)
    ids = np.asarray(ids).ravel()
    if values.size == 0 or ids.size == 0:
        return np.zeros(values.shape, bool)
    held = np.sort(ids)
    pos = np.searchsorted(held, values)
    np.minimum(pos, held.size - 1, out=pos)
    return held[pos] == values
