"""Kabsch/Umeyama fits and seeded RANSAC over 3-point fits (models/rigid_fit.py)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from omip_py.models import se3
from omip_py.models.rigid_fit import kabsch, ransac_rigid

twists = arrays(np.float64, 6, elements=st.floats(-1.5, 1.5, allow_nan=False))


@settings(max_examples=40, deadline=None)
@given(twists, st.integers(0, 2**31))
def test_kabsch_recovers_an_exact_transform(xi, seed):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-0.5, 0.5, size=(20, 3))
    T = se3.exp(xi)
    T_fit = kabsch(P, se3.transform_points(T, P))
    dt, dr = se3.pose_error(T_fit, T)
    assert dt < 1e-9 and dr < 1e-7


def _corrupted(seed: int, outlier_fraction: float):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-0.3, 0.3, size=(200, 3)) + [0, 0, 1.5]
    T = se3.exp(np.array([0.1, -0.2, 0.05, 0.03, 0.1, -0.05]))
    Q = se3.transform_points(T, P) + rng.normal(0, 0.002, size=P.shape)
    bad = rng.random(len(P)) < outlier_fraction
    Q[bad] += rng.uniform(-0.2, 0.2, size=(bad.sum(), 3))
    return P, Q, T, bad


def test_ransac_ignores_forty_percent_outliers():
    P, Q, T, bad = _corrupted(1, 0.4)
    fit = ransac_rigid(P, Q, 0.01, 100, np.random.default_rng(0))
    dt, dr = se3.pose_error(fit.T, T)
    assert dt < 0.002 and np.degrees(dr) < 0.3
    # nearly every true inlier kept, nearly every outlier rejected
    assert fit.inliers[~bad].mean() > 0.97
    assert fit.inliers[bad].mean() < 0.05
    assert fit.rms < 0.006


def test_ransac_is_reproducible_with_a_seed():
    P, Q, _, _ = _corrupted(2, 0.3)
    a = ransac_rigid(P, Q, 0.01, 50, np.random.default_rng(7))
    b = ransac_rigid(P, Q, 0.01, 50, np.random.default_rng(7))
    np.testing.assert_array_equal(a.T, b.T)
    np.testing.assert_array_equal(a.inliers, b.inliers)


def test_ransac_per_point_scale_tightens_the_gate_for_precise_points():
    P, Q, T, _ = _corrupted(3, 0.0)
    Q = se3.transform_points(T, P)
    Q[:20] += [0.0, 0.0, 0.008]  # 8 mm off: inside 1 cm, outside 3 x 1 mm
    loose = ransac_rigid(P, Q, 0.01, 50, np.random.default_rng(0))
    tight = ransac_rigid(P, Q, 3.0, 50, np.random.default_rng(0), scale=np.full(len(P), 0.001))
    assert loose.inliers[:20].all()
    assert not tight.inliers[:20].any() and tight.inliers[20:].all()


def test_weighted_ransac_draws_points_by_their_weight():
    from omip_py.models.rigid_fit import _samples

    for n in (40, 200):  # keys without replacement, and a cumulative sum with replacement
        weights = np.ones(n)
        weights[:10] = 20.0  # 10 points hold 200 of the n + 190 weight
        idx = _samples(np.random.default_rng(0), n, 4000, weights)
        share = np.isin(idx, np.arange(10)).mean()
        expected = 200.0 / (n + 190.0)
        # without replacement the heavy points' share is somewhat lower than their weight
        assert expected - 0.05 < share <= expected + 0.02, (n, share, expected)
        uniform = _samples(np.random.default_rng(0), n, 4000)
        assert abs(np.isin(uniform, np.arange(10)).mean() - 10 / n) < 0.02


def test_the_refinement_of_a_weighted_consensus_weighs_it_alike():
    """RANSAC's refinement fits its consensus by the same support the consensus was counted
    with: a few heavy correspondences (the share of the view of a plain wall's features) are
    not outvoted in the least-squares fit by many light ones that moved a little."""
    from omip_py.models.rigid_fit import kabsch, refine_consensus

    rng = np.random.default_rng(4)
    P = rng.uniform(-1.0, 1.0, (120, 3)) + np.array([0.0, 0.0, 2.0])
    Q = P.copy()
    Q[20:] += np.array([0.004, 0.0, 0.0])  # 100 light points moved 4 mm, inside the gate
    w = np.where(np.arange(120) < 20, 1.0, 0.02)
    thr2 = np.full(120, 0.01**2)
    inliers = np.ones(120, bool)
    fit = refine_consensus(P, Q, np.eye(4), inliers, thr2, w)
    np.testing.assert_allclose(fit.T, kabsch(P, Q, w), atol=1e-12)
    assert np.linalg.norm(fit.T[:3, 3]) < 0.002  # the heavy points hold the fit
    alike = refine_consensus(P, Q, np.eye(4), inliers, thr2)
    assert np.linalg.norm(alike.T[:3, 3]) > 0.003  # counted alike, the light ones carry it
