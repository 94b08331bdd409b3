"""The compiled largest eigenvalue is numpy's, on covariances and on arbitrary symmetric
matrices."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.config import FeaturesConfig
from omip_py.estimator import CameraIntrinsics
from omip_py.levels.features_depth import backproject_covariance
from omip_py.models.sym3 import largest_eigenvalues


@pytest.mark.parametrize("seed", range(4))
def test_largest_eigenvalue_is_eigvalsh(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(500, 3, 3)) * rng.choice([1e-6, 1e-3, 1.0, 1e3], (500, 1, 1))
    S = A @ A.transpose(0, 2, 1)
    S[:50] = rng.normal(size=(50, 3, 3))  # indefinite
    S[:50] += S[:50].transpose(0, 2, 1)
    S[50:70] = np.eye(3) * rng.random((20, 1, 1))  # a triple eigenvalue
    S[70:90] = np.diag([2.0, 1.0, 1.0]) * rng.random((20, 1, 1))  # diagonal, a double one
    S[90:100, 0, 1] = S[90:100, 1, 0] = 1e-30  # off-diagonal far below round-off
    S[100:110] = np.outer([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])  # rank one
    expected = np.linalg.eigvalsh(S)[:, -1]
    np.testing.assert_allclose(largest_eigenvalues(S), expected, rtol=1e-13, atol=0)


def test_largest_eigenvalue_of_feature_covariances():
    # the covariances level 2 scales its gates by: back-projected features, rotated to camera0
    rng = np.random.default_rng(7)
    intr = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
    px = np.column_stack([rng.uniform(0, 640, 2000), rng.uniform(0, 480, 2000)])
    C = backproject_covariance(intr, px, rng.uniform(0.4, 6.0, 2000), FeaturesConfig())
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    for S in (C, R @ C @ R.T, C + 1e-6 * np.eye(3)):
        np.testing.assert_allclose(largest_eigenvalues(S), np.linalg.eigvalsh(S)[:, -1],
                                   rtol=1e-13, atol=0)
    assert largest_eigenvalues(np.zeros((0, 3, 3))).shape == (0,)
    with pytest.raises(ValueError):
        largest_eigenvalues(np.zeros((4, 2, 2)))
