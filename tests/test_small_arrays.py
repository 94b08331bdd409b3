"""The levels' medians and norms are numpy's: value and dtype."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.models.small_arrays import median, norm, row_norms


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_median_is_numpy_median(dtype):
    rng = np.random.default_rng(3)
    for trial in range(3000):
        n = int(rng.integers(1, 400))
        a = (rng.normal(size=n) * 10 ** rng.uniform(-5, 5)).astype(dtype)
        if trial % 5 == 0:
            a = np.round(a)  # ties
        if trial % 7 == 0:
            a[rng.integers(0, n)] = np.nan
        got, expected = median(a), np.median(a)
        assert np.asarray(got).dtype == np.asarray(expected).dtype
        if np.isnan(expected):
            assert np.isnan(got)
        else:
            assert got == expected
    assert median(np.array([4.0, 1.0])) == 2.5 and median(np.array([7.0])) == 7.0


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_norms_are_numpy_norms(dtype):
    rng = np.random.default_rng(4)
    for _ in range(200):
        n = int(rng.integers(0, 400))
        x = (rng.normal(size=(n, 3)) * 10 ** rng.uniform(-5, 5)).astype(dtype)
        got, expected = row_norms(x), np.linalg.norm(x, axis=1)
        assert got.dtype == expected.dtype
        np.testing.assert_array_equal(got, expected)
        v = x[0] if len(x) else np.zeros(3, dtype)
        assert norm(v) == float(np.linalg.norm(v))
