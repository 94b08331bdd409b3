"""Property tests of the SE(3) convention (models/se3.py)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from omip_py.models import se3

twists = arrays(np.float64, 6, elements=st.floats(-2.0, 2.0, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(twists)
def test_exp_log_roundtrip(xi):
    if np.linalg.norm(xi[:3]) > 3.0:  # stay inside the principal branch
        xi = xi.copy()
        xi[:3] *= 3.0 / np.linalg.norm(xi[:3])
    np.testing.assert_allclose(se3.log(se3.exp(xi)), xi, atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(twists, twists)
def test_adjoint_moves_right_perturbation_to_the_left(xi, d):
    T = se3.exp(xi)
    np.testing.assert_allclose(T @ se3.exp(d), se3.exp(se3.adjoint(T) @ d) @ T, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(twists)
def test_right_jacobian_matches_numeric(xi):
    if np.linalg.norm(xi[:3]) > 3.0:
        xi = xi.copy()
        xi[:3] *= 3.0 / np.linalg.norm(xi[:3])
    J = se3.right_jacobian(xi)
    eps = 1e-6
    num = np.zeros((6, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        num[:, k] = se3.log(se3.inverse(se3.exp(xi)) @ se3.exp(xi + d)) / eps
    np.testing.assert_allclose(J, num, atol=1e-4)


def test_relative_pose_covariance_matches_sampling():
    rng = np.random.default_rng(0)
    T_w_p = se3.exp(np.array([0.1, 0.4, -0.2, 0.3, -0.1, 1.0]))
    T_w_c = se3.exp(np.array([-0.3, 0.2, 0.5, 0.0, 0.2, 1.2]))
    cov_p = np.diag([1e-4, 2e-4, 1e-4, 4e-6, 1e-6, 2e-6])
    cov_c = np.diag([2e-4, 1e-4, 3e-4, 1e-6, 3e-6, 1e-6])
    T_p_c = se3.relative_pose(T_w_p, T_w_c)
    samples = []
    for _ in range(20000):
        dp = rng.multivariate_normal(np.zeros(6), cov_p)
        dc = rng.multivariate_normal(np.zeros(6), cov_c)
        T = se3.relative_pose(T_w_p @ se3.exp(dp), T_w_c @ se3.exp(dc))
        samples.append(se3.log(se3.inverse(T_p_c) @ T))
    emp = np.cov(np.array(samples).T)
    pred = se3.relative_pose_covariance(T_w_p, cov_p, T_w_c, cov_c)
    np.testing.assert_allclose(emp, pred, atol=2e-5, rtol=0.1)
