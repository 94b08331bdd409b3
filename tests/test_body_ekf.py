"""The SE(3) body EKF (models/body_ekf.py): Jacobians, motion hypotheses, update."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from omip_py.models import body_ekf, se3
from omip_py.models.body_ekf import BodyEstimate, MotionNoise

twists = arrays(np.float64, 6, elements=st.floats(-1.0, 1.0, allow_nan=False))
points = arrays(np.float64, (5, 3), elements=st.floats(-1.0, 1.0, allow_nan=False))


@settings(max_examples=50, deadline=None)
@given(twists, points)
def test_feature_jacobian_matches_numeric_differences(xi, p):
    """d/d(delta) of R^T (T Exp(delta) p - T p), the body-frame residual model."""
    T = se3.exp(xi)
    H = body_ekf.feature_jacobians(p)
    eps = 1e-6
    for j in range(6):
        d = np.zeros(6)
        d[j] = eps
        plus = se3.transform_points(T @ se3.exp(d), p)
        minus = se3.transform_points(T @ se3.exp(-d), p)
        numeric = (plus - minus) @ T[:3, :3] / (2 * eps)
        np.testing.assert_allclose(H[:, :, j], numeric, atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(twists, twists)
def test_constant_velocity_integrates_the_twist(xi, v):
    est = BodyEstimate(se3.exp(xi), v, np.eye(12) * 1e-4)
    out = body_ekf.predict_constant_velocity(est, 0.1, MotionNoise())
    np.testing.assert_allclose(out.pose, se3.exp(xi) @ se3.exp(0.1 * v), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(out.cov) > 0)


def test_kinematic_hypothesis_lands_on_the_given_pose_with_the_implied_twist():
    est = BodyEstimate(np.eye(4), np.zeros(6), np.eye(12) * 1e-4)
    target = se3.exp(np.array([0.0, 0.1, 0.0, 0.02, 0.0, 0.0]))
    out = body_ekf.predict_to_pose(est, target, 0.5, MotionNoise())
    np.testing.assert_allclose(out.pose, target)
    np.testing.assert_allclose(se3.exp(out.twist * 0.5), target, atol=1e-12)


def test_stop_keeps_the_pose_and_can_regain_velocity():
    est = BodyEstimate(np.eye(4), np.array([0, 0, 0, 0.3, 0, 0.0]), np.eye(12) * 1e-4)
    stop = body_ekf.predict_stop(est, 1 / 30, MotionNoise())
    np.testing.assert_allclose(stop.pose, np.eye(4))
    np.testing.assert_allclose(stop.twist, 0.0)
    # a pose-twist correlation survives, so a measurement of motion updates the twist
    assert np.abs(stop.cov[3:6, 9:12]).max() > 0


def test_update_recovers_the_pose_from_noisy_features():
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.2, 0.2, size=(100, 3)) + [0, 0, 1.5]
    T_true = se3.exp(np.array([0.05, -0.03, 0.02, 0.01, 0.02, -0.015]))
    cov = np.tile(np.diag([1e-6, 1e-6, 9e-6]), (100, 1, 1))
    z = se3.transform_points(T_true, p) + rng.normal(0, [1e-3, 1e-3, 3e-3], size=p.shape)
    prior = BodyEstimate(np.eye(4), np.zeros(6), np.diag([0.1] * 3 + [0.05] * 3 + [1.0] * 6) ** 2)
    out = body_ekf.update(prior, p, z, cov, MotionNoise(), iterations=3)
    _, dr = se3.pose_error(out.pose, T_true)
    # error at the features' centroid, where the pose is observed
    c = p.mean(axis=0)
    moved = se3.transform_points(out.pose, c[None]) - se3.transform_points(T_true, c[None])
    err_c = np.linalg.norm(moved)
    assert err_c < 0.002 and np.degrees(dr) < 0.5
    # honest covariance: the information of 100 features is capped at that of 30
    capped = np.sqrt(out.cov[3, 3])
    free = np.sqrt(body_ekf.update(prior, p, z, cov, MotionNoise(max_independent=1000)).cov[3, 3])
    assert capped > 1.5 * free


def _dense_innovations(est, p, z, C, noise):
    """The innovations in dense numpy: H P H^T + R^T C R + model, solved per feature."""
    R = est.pose[:3, :3]
    r = z - se3.transform_points(est.pose, p)
    H = body_ekf.feature_jacobians(p)
    S_b = H @ est.cov[:6, :6] @ H.transpose(0, 2, 1) + R.T @ C @ R + np.eye(3) * (
        noise.model_std_m**2)
    r_b = r @ R
    d2 = np.einsum("ni,ni->n", r_b, np.linalg.solve(S_b, r_b[..., None])[..., 0])
    return r, d2, R @ S_b @ R.T


def test_compiled_innovations_and_update_match_the_dense_formulation():
    """The compiled innovations, Mahalanobis distances, log determinants and update agree with
    the dense numpy products they compute (to round-off), on a random pose and covariance."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(12, 12)) * 0.01
    est = BodyEstimate(se3.exp(rng.normal(size=6) * 0.5), rng.normal(size=6), A @ A.T + 1e-6 *
                       np.eye(12))
    p = rng.normal(size=(40, 3))
    z = se3.transform_points(est.pose, p) + rng.normal(size=(40, 3)) * 0.01
    B = rng.normal(size=(40, 3, 3)) * 0.01
    C = B @ B.transpose(0, 2, 1) + 1e-6 * np.eye(3)
    noise = MotionNoise(1.0, 1.0, 2e-3, 20, 0.02)
    r, d2, S = body_ekf.innovations(est, p, z, C, noise)
    r_ref, d2_ref, S_ref = _dense_innovations(est, p, z, C, noise)
    np.testing.assert_allclose(r, r_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(d2, d2_ref, rtol=1e-9)
    np.testing.assert_allclose(S, S_ref, rtol=1e-9, atol=1e-18)
    r2 = r[::-1].copy()
    np.testing.assert_allclose(
        body_ekf.mahalanobis(r2, S),
        np.einsum("ni,ni->n", r2, np.linalg.solve(S, r2[..., None])[..., 0]), rtol=1e-9)
    np.testing.assert_allclose(body_ekf.log_det(S), np.linalg.slogdet(S)[1].sum(), rtol=1e-12)
    # one Gauss-Newton step of the update against the dense normal equations (Huber-weighted)
    out = body_ekf.update(est, p, z, C, noise, iterations=1)
    H = body_ekf.feature_jacobians(p)
    R = est.pose[:3, :3]
    W = np.linalg.inv(R.T @ C @ R + np.eye(3) * noise.model_std_m**2)
    r_b = (z - se3.transform_points(est.pose, p)) @ R
    d = np.sqrt((r_b[:, None, :] @ W @ r_b[..., None])[:, 0, 0])
    W = W * np.minimum(1.0, noise.huber_sigma / d)[:, None, None] * min(1.0, 20 / 40)
    HtW = H.transpose(0, 2, 1) @ W
    info = np.linalg.inv(est.cov)
    info[:6, :6] += (HtW @ H).sum(axis=0)
    rhs = np.zeros(12)
    rhs[:6] = (HtW @ r_b[..., None]).sum(axis=0)[:, 0]
    delta = np.linalg.solve(info, rhs)
    np.testing.assert_allclose(out.pose, est.pose @ se3.exp(delta[:6]), atol=1e-12)
    np.testing.assert_allclose(out.twist, est.twist + delta[6:], atol=1e-10)
