"""The levels' id membership test is numpy's."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.levels.ids import isin_ids


@pytest.mark.parametrize("seed", range(5))
def test_isin_ids_is_numpy_isin(seed):
    rng = np.random.default_rng(seed)
    for _ in range(50):
        n, m = rng.integers(0, 400, 2)
        top = int(rng.choice([5, 300, 10**6]))
        values = rng.integers(-3, top, n)
        ids = rng.integers(-3, top, m)  # unsorted, with repeats
        np.testing.assert_array_equal(isin_ids(values, ids), np.isin(values, ids))
    values = rng.integers(0, 20, (4, 6))
    np.testing.assert_array_equal(isin_ids(values, [3, 7, 7, 19]), np.isin(values, [3, 7, 7, 19]))
    assert isin_ids(np.zeros(0, np.int64), [1]).shape == (0,)
    assert not isin_ids(np.arange(4), np.zeros(0, np.int64)).any()
