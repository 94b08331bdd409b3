"""Level 3 on generated pose tracks: joint types, axes, refinement, changes of mind, prediction."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.config import JointsConfig
from omip_py.estimator import BodySet, BodyState
from omip_py.levels.joints import JointLevel, estimate_track
from omip_py.models import se3
from omip_py.models.joint_models import chi2_threshold, circle_gain
from omip_py.models.joint_tracks import (
    LoggedTrackSpec,
    axis_error_deg,
    generate_track,
    line_distance,
    logged_track,
    poses_to_track,
    significant_frame,
)

NOISE = [(0.0, 0.0, 0.0), (1.0, 0.005, 0.0), (1.0, 0.005, 0.03)]


def _types(est) -> list[str]:
    return [js.joints[0].type for js in est.joint_sets]


@pytest.mark.parametrize("kind", ["prismatic", "revolute_vertical", "revolute_horizontal", "free"])
@pytest.mark.parametrize("noise", NOISE, ids=["clean", "1deg5mm", "1deg5mm+3%out"])
@pytest.mark.parametrize("seed", [1, 2])
def test_six_dof_type_right_once_motion_is_significant(kind, noise, seed):
    rot, pos, outliers = noise
    g = generate_track(kind, 100, rot_noise_deg=rot, pos_noise_m=pos, outlier_rate=outliers,
                       seed=seed)
    est = estimate_track(poses_to_track(g.poses), g.stamps, refine=False)
    start = significant_frame(g.true_poses)
    assert start is not None and start < 60
    wrong = [k for k, t in enumerate(_types(est)) if k >= start and t != g.joint_type]
    assert not wrong, f"{kind}: wrong type at frames {wrong} (motion significant from {start})"


@pytest.mark.parametrize("noise", NOISE[1:], ids=["1deg5mm", "1deg5mm+3%out"])
def test_rigid_track_stays_rigid(noise):
    rot, pos, outliers = noise
    g = generate_track("rigid", 100, rot_noise_deg=rot, pos_noise_m=pos, outlier_rate=outliers,
                       seed=3)
    est = estimate_track(poses_to_track(g.poses), g.stamps, refine=False)
    assert set(_types(est)) == {"rigid"}


@pytest.mark.parametrize("kind", ["prismatic", "revolute_vertical", "revolute_horizontal"])
def test_refined_axis_under_half_a_degree_and_3mm_at_1deg_5mm(kind):
    g = generate_track(kind, 100, rot_noise_deg=1.0, pos_noise_m=0.005, seed=4)
    est = estimate_track(poses_to_track(g.poses), g.stamps)
    assert est.refined is not None and est.refined.type == g.joint_type
    assert axis_error_deg(est.refined.axis, g.axis) < 0.5
    assert axis_error_deg(est.online.axis, g.axis) < 2.0
    assert est.refined.value == pytest.approx(g.values[-1], abs=0.01)
    if kind.startswith("revolute"):
        assert line_distance(est.refined.point, g.point, g.axis) < 0.003
        assert line_distance(est.online.point, g.point, g.axis) < 0.01


def test_refinement_resists_outliers():
    g = generate_track("revolute_vertical", 100, rot_noise_deg=1.0, pos_noise_m=0.005,
                       outlier_rate=0.05, seed=5)
    est = estimate_track(poses_to_track(g.poses), g.stamps)
    assert est.refined is not None
    assert axis_error_deg(est.refined.axis, g.axis) < 1.0
    assert line_distance(est.refined.point, g.point, g.axis) < 0.005


@pytest.mark.parametrize("kind", ["revolute_vertical", "revolute_horizontal"])
def test_positions_only_revolute_once_the_arc_sweeps_25_degrees(kind):
    # A swing of positions (35 cm radius, 2 mm noise) curves significantly (the circle's gain
    # over a line at 2 sigmas of a two-parameter test) after about 16 deg; the type then follows
    # within a few samples. Over five draws: revolute for good by 25 deg, by 20 deg typically.
    settled = []
    for seed in range(5):
        g = generate_track(kind, 150, pos_noise_m=0.002, seed=seed)
        est = estimate_track(poses_to_track(g.poses, positions_only=True), g.stamps,
                             refine=seed == 0)
        wrong = [k for k, t in enumerate(_types(est)) if t != "revolute"]
        settled.append(float(np.rad2deg(g.values[wrong[-1] + 1])) if wrong else 0.0)
        if seed == 0:
            assert axis_error_deg(est.refined.axis, g.axis) < 1.0
    assert max(settled) < 25.0, f"revolute for good from {settled} deg"
    assert np.median(settled) < 20.0, f"revolute for good from {settled} deg"


def test_a_straight_path_of_positions_is_rarely_taken_for_a_curve():
    # The curvature test that lets a circle start (and rules a slide out) adds two parameters to
    # a line: at 2 sigmas it must pass at most the 4.6 % of straight paths that a two-sided
    # 2-sigma test does (the one-parameter threshold of 4 passed about 8 %).
    rng = np.random.default_rng(0)
    threshold = chi2_threshold(JointsConfig().curvature_sigmas, 2)
    passed = []
    for _ in range(600):
        n, sigma = int(rng.integers(20, 60)), 0.003
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        pts = np.outer(np.linspace(0.0, rng.uniform(0.05, 0.4), n), d)
        pts += rng.normal(0.0, sigma, pts.shape)
        passed.append(circle_gain(pts, sigma**2)[0] >= threshold)
    assert np.mean(passed) <= 0.046


def test_positions_only_prismatic():
    g = generate_track("prismatic", 150, pos_noise_m=0.003, seed=7)
    est = estimate_track(poses_to_track(g.poses, positions_only=True), g.stamps)
    assert est.online.type == "prismatic"
    assert axis_error_deg(est.refined.axis, g.axis) < 1.0


def test_tiny_motion_keeps_a_pair_rigid():
    # 8 mm of travel and 0.8 deg, under 1 deg / 5 mm noise: indistinguishable from rest.
    g = generate_track("prismatic", 100, extent=0.008, rot_noise_deg=1.0, pos_noise_m=0.005,
                       seed=8)
    est = estimate_track(poses_to_track(g.poses), g.stamps, refine=False)
    assert set(_types(est)) == {"rigid"}
    g = generate_track("revolute_vertical", 100, extent=np.deg2rad(0.8), rot_noise_deg=1.0,
                       pos_noise_m=0.005, seed=8)
    est = estimate_track(poses_to_track(g.poses), g.stamps, refine=False)
    assert set(_types(est)) == {"rigid"}


def test_small_rotation_is_not_called_a_slide():
    # 6 deg about an axis 0.35 m away: 3.7 cm of travel, nearly straight.
    g = generate_track("revolute_vertical", 100, extent=np.deg2rad(6.0), rot_noise_deg=0.5,
                       pos_noise_m=0.003, seed=9)
    est = estimate_track(poses_to_track(g.poses), g.stamps, refine=False)
    assert "prismatic" not in _types(est)[-40:]
    assert est.online.type == "revolute"


def _slide_then_rotate(n_slide: int, n_rot: int = 60, seed: int = 10) -> tuple[np.ndarray, int]:
    """Poses of a part sliding 30 cm, then rotating 60 deg about a vertical axis."""
    rng = np.random.default_rng(seed)
    T0 = se3.make_pose(None, np.array([0.1, 0.0, 1.2]))
    a = np.array([1.0, 0.0, 0.0])
    poses = []
    for k in range(n_slide):
        q = 0.3 * k / (n_slide - 1)
        poses.append(se3.exp(np.r_[0, 0, 0, q * a]) @ T0)
    T1 = poses[-1]
    axis, point = np.array([0.0, 1.0, 0.0]), T1[:3, 3] + np.array([0.0, 0.0, 0.3])
    g = np.r_[axis, np.cross(point, axis)]
    for k in range(1, n_rot + 1):
        poses.append(se3.exp(g * np.deg2rad(60.0) * k / n_rot) @ T1)
    noisy = [T @ se3.exp(np.r_[rng.normal(0, np.deg2rad(0.5), 3), rng.normal(0, 0.003, 3)])
             for T in poses]
    return np.array(noisy), n_slide


@pytest.mark.parametrize("n_slide", [60, 240])
def test_prismatic_pair_changes_its_mind_when_it_starts_rotating(n_slide):
    poses, onset = _slide_then_rotate(n_slide)
    est = estimate_track(poses_to_track(poses), refine=False)
    types = _types(est)
    assert types[onset - 1] == "prismatic"
    # Bounded memory: within 15 frames of the rotation's onset (5 deg), whatever the length of
    # the prismatic past, the pair stops being prismatic for good.
    assert "prismatic" not in types[onset + 15 :]


def _body(i: int, pose: np.ndarray, stamp_twist=None, first: int = 0) -> BodyState:
    cov = np.diag([np.deg2rad(0.3) ** 2] * 3 + [0.002**2] * 3)
    return BodyState(
        id=i, pose=pose, twist=np.zeros(6) if stamp_twist is None else stamp_twist,
        pose_cov=cov if i else np.zeros((6, 6)), twist_cov=np.eye(6) * 1e-4,
        feature_ids=np.arange(30), centroid=pose[:3, 3] + np.array([0.0, 0.0, 1.0]),
        first_frame=first, static=i == 0,
    )


def _scene(n: int = 90, seed: int = 11):
    """Bodies: 0 static; 1 a drawer sliding along x from frame 10 to 40; 2 a door swinging about
    a vertical axis from frame 50; 3 a free object moved from frame 20."""
    rng = np.random.default_rng(seed)
    door_axis, door_point = np.array([0.0, 1.0, 0.0]), np.array([0.4, 0.0, 0.3])
    g_door = np.r_[door_axis, np.cross(door_point, door_axis)]
    frames = []
    T3 = np.eye(4)
    for k in range(n):
        q = 0.25 * np.clip((k - 10) / 30, 0, 1)
        th = 1.0 * np.clip((k - 50) / 40, 0, 1)
        if k >= 20:
            xi = np.r_[0.02 * np.sin(0.1 * k), 0.03, -0.01, 0.004, 0.002 * np.cos(0.2 * k), 0.003]
            T3 = T3 @ se3.exp(xi)
        poses = {1: se3.exp(np.r_[0, 0, 0, q, 0, 0]), 2: se3.exp(th * g_door), 3: T3.copy()}
        bodies = [_body(0, np.eye(4))]
        for i, T in poses.items():
            noise = np.r_[rng.normal(0, np.deg2rad(0.3), 3), rng.normal(0, 0.002, 3)]
            bodies.append(_body(i, T @ se3.exp(noise)))
        frames.append(BodySet(k, k / 30.0, np.eye(4), tuple(bodies)))
    return frames, door_axis, door_point


def test_tree_and_types_in_a_scene_of_bodies():
    frames, door_axis, door_point = _scene()
    level = JointLevel(JointsConfig())
    for bs in frames:
        out = level.correct(bs)
    joints = {(j.parent, j.child): j for j in out.joints}
    assert len(joints) == 6  # every unordered pair once, the lower id the parent
    assert joints[(0, 1)].type == "prismatic"
    assert joints[(0, 2)].type == "revolute"
    assert joints[(0, 3)].type == "disconnected"
    # The door hangs on the static body, not on the drawer that stood still while it moved;
    # the free object is in no tree edge with the static body or the others.
    assert set(out.tree_edges) == {(0, 1), (0, 2)}
    assert joints[(0, 2)].in_tree and not joints[(1, 2)].in_tree
    assert axis_error_deg(joints[(0, 2)].axis, door_axis) < 2.0
    assert line_distance(joints[(0, 2)].point, door_point, door_axis) < 0.01
    refined = {(j.parent, j.child): j for j in level.refine().joints}
    assert axis_error_deg(refined[(0, 2)].axis, door_axis) < 1.0
    assert level.online_joints().joints == out.joints


def test_prediction_follows_the_joint():
    g = generate_track("revolute_vertical", 80, extent=2.5, rot_noise_deg=0.3, pos_noise_m=0.002,
                       seed=12)
    level = JointLevel()
    ref = _body(0, np.eye(4))
    err_pred, err_still = [], []
    for k in range(len(g.poses) - 1):
        bs = BodySet(k, g.stamps[k], np.eye(4), (ref, _body(1, g.poses[k])))
        level.correct(bs)
        pred = level.predict(g.stamps[k + 1])
        if k > 40:
            assert 1 in pred.poses and pred.covariances[1].shape == (6, 6)
            err_pred.append(se3.pose_error(pred.poses[1], g.true_poses[k + 1])[0])
            err_still.append(se3.pose_error(g.poses[k], g.true_poses[k + 1])[0])
    # The kinematic prediction beats "no motion" (the part moves up to 2 cm a frame here) and
    # is within the noise of the pose it starts from (2 mm per axis).
    assert np.median(err_pred) < 0.4 * np.median(err_still)
    assert np.median(err_pred) < 0.006


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_free_object_put_down_is_never_a_joint(seed):
    # Carried freely for 100 frames, then 80 frames at rest: a lost joint filter restarted on
    # the still frames must not explain the pair (any one displacement is a screw motion).
    g = generate_track("free", 100, seed=seed)
    true = np.concatenate([g.true_poses, np.repeat(g.true_poses[-1:], 80, axis=0)])
    rng = np.random.default_rng(seed)
    sr, sp = np.deg2rad(0.5), 0.002
    poses = np.array([
        T @ se3.exp(np.concatenate([rng.normal(0, sr, 3), rng.normal(0, sp, 3)])) for T in true
    ])
    stamps = np.arange(len(poses)) / 30.0
    est = estimate_track(poses_to_track(poses), stamps, refine=False)
    start = significant_frame(true)
    types = _types(est)
    assert start is not None and start < 60
    wrong = [k for k, t in enumerate(types) if k >= start and t != "disconnected"]
    assert not wrong, f"wrong type at frames {wrong} (motion significant from {start})"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_door_stays_revolute_after_an_occlusion_restarts_its_filter(seed):
    # Ten gross poses in a row (a hand over the door) make the revolute filter restart from the
    # recent poses; the swing it is refitted to still counts as followed.
    g = generate_track("revolute_vertical", 150, rot_noise_deg=0.5, pos_noise_m=0.002, seed=seed)
    poses = g.poses.copy()
    rng = np.random.default_rng(seed)
    for k in range(110, 120):
        poses[k] = poses[k] @ se3.exp(np.concatenate([rng.normal(0, 0.2, 3),
                                                      rng.normal(0, 0.1, 3)]))
    est = estimate_track(poses_to_track(poses), g.stamps, refine=False)
    types = _types(est)
    assert est.joint_sets[-1].joints[0].type == "revolute"
    wrong = [k for k, t in enumerate(types) if k >= 120 and t != "revolute"]
    assert not wrong, f"wrong type at frames {wrong} after the occlusion"


def _short_positions_track(kind: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    spec = LoggedTrackSpec(
        kind=kind, positions_only=True, n=32 if kind == "revolute" else int(rng.integers(20, 60)),
        extent=float(np.deg2rad(55.0)) if kind == "revolute" else 0.3, radius=0.45,
        horizontal=False, rot_noise_deg=1.0,
        pos_noise_m=0.005 if kind == "revolute" else float(rng.uniform(0.002, 0.008)),
        outlier_rate=0.0, flip_rate=0.0, stops=0 if kind == "revolute" else int(rng.integers(0, 2)),
        reversal=False, irregular=False, seed=seed,
    )
    g = logged_track(spec)
    return poses_to_track(g.poses, positions_only=True), g.stamps


def test_a_short_fast_swing_of_positions_is_revolute():
    # 55 deg in 32 positions, 45 cm radius, 5 mm noise: the first circles, fitted to a few
    # degrees of arc, are far off and mispredict; each refit to the whole path resumes the joint
    # level with the best model instead of keeping its first circles' losses (without it 7 of
    # these 10 ended disconnected: the free motion had won by then).
    types = [estimate_track(*_short_positions_track("revolute", seed), refine=False).online.type
             for seed in range(10)]
    assert types == ["revolute"] * 10


def test_a_short_free_path_of_positions_stays_disconnected():
    # The control: free paths of 20-60 positions whose revolute filters refit their circles as
    # often do not become joints.
    types = [estimate_track(*_short_positions_track("free", seed), refine=False).online.type
             for seed in range(10)]
    assert types == ["disconnected"] * 10


def test_a_body_lost_from_view_hangs_only_from_the_static_body():
    """Two bodies on one door swing about its hinge: body 1 from frame 0, body 2 (rigid to it)
    from frame 50. Body 1 is lost from view at frame 60 and held where it was last seen while
    body 2 swings on. Body 2 never hangs from body 1's held pose by their rigid joint (it did
    for 10 frames, until its own joint with the static body was known) and ends on the static
    body by the hinge; body 1 keeps its hinge joint with the static body."""
    import dataclasses

    rng = np.random.default_rng(5)
    axis, point = np.array([0.0, 1.0, 0.0]), np.array([0.4, 0.0, 0.3])
    g = np.r_[axis, np.cross(point, axis)]
    level = JointLevel(JointsConfig())
    held = None
    for k in range(120):
        th = 1.2 * np.clip((k - 10) / 100, 0, 1)
        bodies = [_body(0, np.eye(4))]
        for i in (1, 2) if k >= 50 else (1,):
            noise = np.r_[rng.normal(0, np.deg2rad(0.3), 3), rng.normal(0, 0.002, 3)]
            bodies.append(_body(i, se3.exp(th * g) @ se3.exp(noise), first=50 * (i - 1)))
        if k == 60:
            held = bodies[1].pose
        if k >= 60:
            bodies[1] = dataclasses.replace(bodies[1], pose=held, observed=False, in_view=False,
                                            feature_ids=np.zeros(0, np.int64), last_seen=59)
        out = level.correct(BodySet(k, k / 30.0, np.eye(4), tuple(bodies)))
        if k >= 60:
            assert (1, 2) not in out.tree_edges
    joints = {(j.parent, j.child): j for j in out.joints}
    assert set(out.tree_edges) == {(0, 1), (0, 2)}
    assert joints[(0, 1)].type == joints[(0, 2)].type == "revolute"
    assert axis_error_deg(joints[(0, 2)].axis, axis) < 2.0
