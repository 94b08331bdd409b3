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


def _bare_room(rng: np.random.Generator, moved: float = 0.0):
    """A plain wall 2.5 m away filling the view, with 12 features, and a finely textured part
    1.5 m away covering a tenth of the image, with 250 features; the part is pulled ``moved``
    (m) towards the camera. Returns the features in camera0, in camera k (the camera has not
    moved), their covariances and camera k's depth image."""
    from omip_py.estimator import CameraIntrinsics, DepthView

    intr = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
    depth = np.full((480, 640), 2.5, np.float32)
    depth[160:320, 220:420] = 1.5 - moved
    wall_uv = np.column_stack([rng.uniform(0, 639, 40), rng.uniform(0, 479, 40)])
    outside = ~((wall_uv[:, 0] >= 210) & (wall_uv[:, 0] < 430) & (wall_uv[:, 1] >= 150)
                & (wall_uv[:, 1] < 330))
    wall_uv = wall_uv[outside][:12]
    part_uv = np.column_stack([rng.uniform(222, 418, 250), rng.uniform(162, 318, 250)])
    wall = intr.backproject(wall_uv, np.full(len(wall_uv), 2.5))
    part = intr.backproject(part_uv, np.full(len(part_uv), 1.5))
    points_c0 = np.vstack([wall, part])
    points_ck = np.vstack([wall, part + np.array([0.0, 0.0, -moved])])
    points_ck = points_ck + rng.normal(0.0, 0.002, points_ck.shape)
    covs = np.tile(np.eye(3) * 0.002**2, (len(points_ck), 1, 1))
    return points_c0, points_ck, covs, DepthView(depth, intr), len(wall)


def test_a_plain_wall_weighs_as_much_of_the_view_as_it_covers():
    # 12 features on the wall (nine tenths of the view) against 250 on the part (a tenth):
    # counted by the cells their features occupy, the part outweighs the wall; with the depth,
    # the wall's empty cells count for the wall's features.
    _, points, _, view, n_wall = _bare_room(np.random.default_rng(1))
    by_features = coverage_weights(points, 0.1)
    by_view = coverage_weights(points, 0.1, view)
    assert by_features[n_wall:].sum() > by_features[:n_wall].sum()
    share = by_view[:n_wall].sum() / by_view.sum()
    assert share > 0.75, share
    # without depth the weights are the cell counts, as before
    np.testing.assert_array_equal(coverage_weights(points, 0.1, None), by_features)


def test_a_part_in_a_bare_room_does_not_carry_the_camera():
    # The part pulled 4 cm: RANSAC's consensus and its refinement go by the share of the view,
    # measured on the depth; by the features' cells alone, the camera follows the part.
    for seed in range(5):
        rng = np.random.default_rng(10 + seed)
        points_c0, points_ck, covs, view, _ = _bare_room(rng, moved=0.04)
        for with_view, follows in ((True, False), (False, True)):
            fit = estimate_camera_pose(points_c0, points_ck, covs, 0.02, 200,
                                       np.random.default_rng(seed), 10, 11.34, 0.002,
                                       coverage_cell=0.1, view=view if with_view else None)
            assert fit is not None
            moved, _ = se3.pose_error(fit.T, np.eye(4))
            assert (moved > 0.02) == follows, (seed, with_view, moved)


def test_a_part_that_has_barely_moved_drags_the_camera_by_its_share_of_the_view():
    # The part pulled 3 mm, inside every feature's gate: the prediction's consensus holds all
    # features, and the fit weighs them by their share of the view. Measured on the depth, the
    # part is a tenth of the view and the camera moves by a fraction of its travel; by the
    # features' cells alone, by most of it.
    moved = {}
    for with_view in (True, False):
        rng = np.random.default_rng(2)
        points_c0, points_ck, covs, view, _ = _bare_room(rng, moved=0.003)
        fit = estimate_camera_pose(points_c0, points_ck, covs, 0.02, 200,
                                   np.random.default_rng(0), 10, 11.34, 0.002, coverage_cell=0.1,
                                   predicted=np.eye(4), predicted_share=0.95,
                                   view=view if with_view else None)
        assert fit is not None
        moved[with_view] = se3.pose_error(fit.T, np.eye(4))[0]
    assert moved[True] < 0.0015 and moved[False] > 0.0025, moved
