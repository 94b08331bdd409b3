"""The camera's pose from the static features: the view's majority, not the features'."""

from __future__ import annotations

import numpy as np

from omip_py.levels.camera_motion import coverage_weights, estimate_camera_pose
from omip_py.models import se3


def _scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A wall of 30 features spread over the whole view 2 m away, and a finely textured drawer
    front of 200 features covering a small patch of it 1.2 m away."""
    wall = np.column_stack([rng.uniform(-1.1, 1.1, 30), rng.uniform(-0.8, 0.8, 30),
                            np.full(30, 2.0)])
    front = np.column_stack([rng.uniform(-0.12, 0.12, 200), rng.uniform(-0.08, 0.08, 200),
                             np.full(200, 1.2)])
    return wall, front


def _estimate(wall, front, T_true, moved, cell, rng, predicted=None, share=1.0, gen=None):
    """Camera pose from the features seen again after the camera moved by ``T_true`` (camera0
    from camera k) and the drawer was pulled by ``moved`` (m, along the camera's z)."""
    points_c0 = np.vstack([wall, front])
    T_ck_c0 = se3.inverse(T_true)
    front_now = front + np.array([0.0, 0.0, -moved])
    points_ck = se3.transform_points(T_ck_c0, np.vstack([wall, front_now]))
    points_ck = points_ck + rng.normal(0.0, 0.002, points_ck.shape)
    covs = np.tile(np.eye(3) * 0.002**2, (len(points_ck), 1, 1))
    gen = np.random.default_rng(0) if gen is None else gen
    return estimate_camera_pose(points_c0, points_ck, covs, 0.02, 200, gen, 12, 11.34, 0.002,
                                coverage_cell=cell, predicted=predicted, predicted_share=share)


def test_a_part_holding_most_features_does_not_carry_the_camera():
    rng = np.random.default_rng(3)
    wall, front = _scene(rng)
    T_true = se3.exp(np.array([0.0, 0.01, 0.0, 0.02, 0.0, 0.01]))
    fit = _estimate(wall, front, T_true, 0.05, 0.1, rng)
    assert fit is not None
    moved, turned = se3.pose_error(fit.T, T_true)
    assert moved < 0.005 and np.degrees(turned) < 0.3, (moved, np.degrees(turned))
    # counted per feature, the drawer's 200 features win and the camera follows the drawer
    fit = _estimate(wall, front, T_true, 0.05, 0.0, rng)
    assert fit is not None
    moved, _ = se3.pose_error(fit.T, T_true)
    assert moved > 0.03


def test_the_view_wins_whatever_the_ransac_seed():
    # 30 wall features against 200 on the front: drawn uniformly, an all-wall sample turns up in
    # fewer than half of the runs of 200 draws, and the camera then follows the drawer (26 of 40
    # seeds); drawn by their share of the view, every run finds the wall.
    rng = np.random.default_rng(3)
    wall, front = _scene(rng)
    T_true = se3.exp(np.array([0.0, 0.01, 0.0, 0.02, 0.0, 0.01]))
    for seed in range(20):
        noise = np.random.default_rng(100 + seed)
        fit = _estimate(wall, front, T_true, 0.05, 0.1, noise, gen=np.random.default_rng(seed))
        assert fit is not None
        moved, turned = se3.pose_error(fit.T, T_true)
        assert moved < 0.005 and np.degrees(turned) < 0.3, (seed, moved, np.degrees(turned))


def test_every_occupied_cell_of_the_view_weighs_one():
    rng = np.random.default_rng(5)
    wall, front = _scene(rng)
    w = coverage_weights(np.vstack([wall, front]), 0.1)
    assert np.all(w > 0) and np.all(w <= 1.0)
    key = np.floor(np.vstack([wall, front])[:, :2] / np.vstack([wall, front])[:, 2:] / 0.1)
    cells = {tuple(k) for k in key.astype(int).tolist()}
    assert np.isclose(w.sum(), len(cells))
    # the front's 200 features share a few cells: together they weigh far less than the wall
    assert w[30:].sum() < 0.5 * w[:30].sum()


def test_a_pose_the_prediction_explains_skips_ransac_and_gives_its_fit(monkeypatch):
    # The camera moved as predicted (to within the noise) and nothing else moved: the
    # prediction's consensus, refined as RANSAC refines its own, gives RANSAC's fit, and the
    # generator moves on as if RANSAC had run. A drawer pulled out (an eighth of the view)
    # leaves too much out of the prediction's gates: RANSAC runs.
    import omip_py.levels.camera_motion as camera_motion

    wall, front = _scene(np.random.default_rng(3))
    T_true = se3.exp(np.array([0.0, 0.01, 0.0, 0.02, 0.0, 0.01]))
    T_pred = T_true @ se3.exp(np.array([0.0, 0.0005, 0.0, 0.001, 0.0, 0.0]))
    ransac = camera_motion.ransac_rigid
    calls = []

    def counted(*args, **kwargs):
        calls.append(1)
        return ransac(*args, **kwargs)

    monkeypatch.setattr(camera_motion, "ransac_rigid", counted)
    for moved, runs in ((0.0, 0), (0.05, 1)):
        ran_gen, skip_gen = np.random.default_rng(7), np.random.default_rng(7)
        ran = _estimate(wall, front, T_true, moved, 0.1, np.random.default_rng(4), gen=ran_gen)
        calls.clear()
        fit = _estimate(wall, front, T_true, moved, 0.1, np.random.default_rng(4), T_pred, 0.95,
                        skip_gen)
        assert len(calls) == runs
        assert ran is not None and fit is not None
        np.testing.assert_allclose(fit.T, ran.T, atol=1e-12)
        np.testing.assert_array_equal(fit.inliers, ran.inliers)
        assert ran_gen.random() == skip_gen.random()
        if not moved:
            assert se3.pose_error(fit.T, T_true)[0] < 0.005


def test_compiled_kabsch_matches_the_svd_formulation():
    """The weighted Kabsch fit of one compiled pass equals the numpy SVD formulation."""
    from omip_py.models.rigid_fit import kabsch

    rng = np.random.default_rng(5)
    P = rng.normal(size=(50, 3))
    T = se3.exp(rng.normal(size=6))
    Q = se3.transform_points(T, P) + rng.normal(size=(50, 3)) * 0.01
    w = rng.random(50)
    wn = w / w.sum()
    mp, mq = wn @ P, wn @ Q
    U, _, Vt = np.linalg.svd((P - mp).T @ ((Q - mq) * wn[:, None]))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    fit = kabsch(P, Q, weights=w)
    np.testing.assert_allclose(fit[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(fit[:3, 3], mq - R @ mp, atol=1e-12)
    # a reflection is never returned: planar points whose best orthogonal map mirrors them
    flat = P.copy()
    flat[:, 2] = 0.0
    mirrored = flat * np.array([1.0, 1.0, -1.0])
    assert np.linalg.det(kabsch(flat, mirrored)[:3, :3]) > 0
