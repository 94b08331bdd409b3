"""The benchmark's measures do not flatter: free features are misses, a split part is spurious,
the bar checks the online axis and the latency, frames/s include the end of the run."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from omip_py.benchmark import evaluate_run, evaluate_scene
from omip_py.estimator import JointState
from omip_py.synth import SynthOptions, scene_truth

OPTS = SynthOptions(frames=20, width=64, height=48, fx=52.5, fy=52.5)


def _joint(parent: int, child: int, axis, point=None) -> JointState:
    return JointState(parent=parent, child=child, type="prismatic",
                      probabilities={"prismatic": 0.97, "rigid": 0.03}, axis=np.asarray(axis),
                      point=None if point is None else np.asarray(point), value=0.22,
                      in_tree=True)


def _drawer_grid() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A label image whose right half is the drawer (label 1), and features on a grid over it:
    the labels, the features' pixels and their ids."""
    labels = np.zeros((48, 64), np.int16)
    labels[:, 32:] = 1
    v, u = np.mgrid[2:48:4, 2:64:4]
    pixels = np.stack([u.ravel(), v.ravel()], 1).astype(float)
    return labels, pixels, np.arange(len(pixels))


def _run(body_of_drawer, *, online_tilt_deg=0.0, right_from=0, body_of_static=lambda i: 0,
         lost_from=None, straggle=0, history=False):
    """A finished run on the drawer scene: features on a grid of a label image whose right half
    is the drawer; ``body_of_drawer(i)`` gives the i-th drawer feature's body (None: free),
    ``body_of_static(i)`` the i-th static feature's. From frame ``lost_from`` the moving bodies
    hold no feature (lost from view, kept in the model), and over the ``straggle`` frames before
    it none on the drawer; ``history``: the labels under the features are given for every
    frame."""
    truth = scene_truth("drawer", OPTS)
    jt = truth.joint_of("drawer")
    labels, pixels, ids = _drawer_grid()
    feature_body, n_drawer, n_static = {}, 0, 0
    for fid, (x, _) in zip(ids, pixels, strict=True):
        if x < 32:
            feature_body[int(fid)] = body_of_static(n_static)
            n_static += 1
        else:
            b = body_of_drawer(n_drawer)
            n_drawer += 1
            if b is not None:
                feature_body[int(fid)] = b
    a = np.radians(online_tilt_deg)
    other = np.cross(jt.axis, [1.0, 0, 0])
    other /= np.linalg.norm(other)
    online_axis = np.cos(a) * jt.axis + np.sin(a) * other
    joint = _joint(0, 1, jt.axis)
    online = _joint(0, 1, online_axis)
    bodies_alive = sorted(set(feature_body.values()))
    estimates = []
    for k in range(truth.n_frames):
        est_joints = [online] if k >= max(right_from, jt.onset) else []
        held = feature_body
        if lost_from is not None and k >= lost_from:
            held = {f: b for f, b in feature_body.items() if b == 0}
        elif lost_from is not None and k >= lost_from - straggle:
            held = {f: b for f, b in feature_body.items() if b == 0 or pixels[f, 0] < 32}
        estimates.append(SimpleNamespace(
            frame_index=k, joints=SimpleNamespace(joints=est_joints),
            features=SimpleNamespace(pixels=pixels, ids=ids, lost_ids=[]),
            bodies=SimpleNamespace(feature_body=held)))
    result = SimpleNamespace(
        joints=[joint], online_joints=[online], last_frame=truth.n_frames - 1,
        frames_processed=truth.n_frames, timing={}, warnings=[],
        bodies=[SimpleNamespace(id=b, static=b == 0, centroid=np.zeros(3),
                                last_seen=truth.n_frames - 1 if lost_from is None or b == 0
                                else lost_from - 1)
                for b in bodies_alive])
    frame_labels = None
    if history:
        under = {int(f): int(labels[int(y), int(x)]) for f, (x, y) in zip(ids, pixels, strict=True)}
        frame_labels = {k: under for k in range(truth.n_frames)}
    return evaluate_run(truth, estimates, result, labels, 30.0, frame_labels), n_drawer


def test_a_clean_run_meets_the_bar():
    report, _ = _run(lambda i: 1)
    assert report.spurious == 0 and report.f_measure == pytest.approx(1.0)
    assert report.joints[0].found and report.passed


def test_a_body_lost_from_view_is_matched_by_the_features_it_held():
    # The drawer's body holds no feature over the last 5 frames (kept in the model, out of
    # view): matched by the features it held before, its joint is found; by the last frame's
    # features alone it lies on no part, and its joint is spurious.
    kept, _ = _run(lambda i: 1, lost_from=15, history=True)
    assert kept.joints[0].found and kept.spurious == 0 and kept.passed
    unseen, _ = _run(lambda i: 1, lost_from=15)
    assert not unseen.joints[0].found and unseen.spurious == 1


def test_a_lost_body_is_matched_by_most_of_its_features_not_its_last_ones():
    # Over its last 4 frames in view the drawer's body held only 3 features of the static scene
    # (stragglers by the hinge, say), before them its features on the drawer: it lies on the
    # drawer.
    report, _ = _run(lambda i: 1, body_of_static=lambda i: 1 if i < 3 else 0, lost_from=15,
                     straggle=4, history=True)
    assert report.joints[0].found and report.spurious == 0


def test_free_features_on_a_part_count_as_misses():
    report, n = _run(lambda i: 1 if i % 4 else None)
    recall = (n - len(range(0, n, 4))) / n
    assert report.f_measure == pytest.approx((1.0 + 2 * recall / (1 + recall)) / 2)


def test_a_part_split_into_two_bodies_is_spurious():
    report, _ = _run(lambda i: 1 if i % 2 else 2)
    assert report.spurious == 1


def test_a_body_on_the_static_scene_is_spurious_and_leaves_the_joint_to_the_static_body():
    # A piece of the static scene split off as body 2: the drawer's joint is still judged
    # between the static body and the drawer's body, and the piece fails the bar.
    report, _ = _run(lambda i: 1, body_of_static=lambda i: 2 if i < 10 else 0)
    assert report.spurious == 1 and not report.passed
    assert report.joints[0].found and report.joints[0].axis_err_deg == pytest.approx(0.0, abs=1e-6)
    assert not report.passed


def test_the_bar_checks_the_online_axis_and_the_latency():
    tilted, _ = _run(lambda i: 1, online_tilt_deg=4.0)
    assert tilted.joints[0].axis_err_deg == pytest.approx(0.0, abs=1e-6)
    assert tilted.joints[0].axis_err_online_deg == pytest.approx(4.0, abs=1e-6)
    assert not tilted.passed
    late, _ = _run(lambda i: 1, right_from=10_000)
    assert late.joints[0].latency_frames is None and not late.passed


def test_frames_per_second_include_the_end_of_the_run(monkeypatch: pytest.MonkeyPatch):
    import time

    from omip_py import pipeline

    finish = pipeline.Tracker.finish

    def slow_finish(self, **kwargs):
        time.sleep(1.0)
        return finish(self, **kwargs)

    monkeypatch.setattr(pipeline.Tracker, "finish", slow_finish)
    opts = SynthOptions(frames=6, width=64, height=48, fx=52.5, fy=52.5, noise="none")
    report = evaluate_scene("static", opts)
    assert report.fps < 6.0  # 6 frames and at least a second in finish()
    assert report.camera_source == "estimated"


def test_a_part_in_view_without_features_scores_zero():
    truth = scene_truth("drawer", OPTS)
    labels = np.zeros((48, 64), np.int16)
    labels[:, 48:] = 1  # the drawer in view, but every feature on the static part
    pixels = np.array([[u, v] for v in range(2, 48, 4) for u in range(2, 40, 4)], float)
    ids = np.arange(len(pixels))
    est = SimpleNamespace(frame_index=truth.n_frames - 1, joints=SimpleNamespace(joints=[]),
                          features=SimpleNamespace(pixels=pixels, ids=ids, lost_ids=[]),
                          bodies=SimpleNamespace(feature_body={int(i): 0 for i in ids}))
    result = SimpleNamespace(joints=[], online_joints=[], last_frame=truth.n_frames - 1,
                             frames_processed=truth.n_frames, timing={}, warnings=[],
                             bodies=[SimpleNamespace(id=0, static=True, centroid=np.zeros(3))])
    report = evaluate_run(truth, [est], result, labels, 30.0)
    assert report.f_measure == pytest.approx(0.5)


def test_the_body_on_a_part_at_the_last_frame_is_judged_before_a_lost_one():
    """Body 1 held the drawer over frames 0-9 and was lost; body 2 holds it from frame 10 to the
    end. The drawer's joint is judged on body 2 (the one on it at the last frame), even though
    body 1 held more features over the run; body 1 is the part's second body, spurious."""
    truth = scene_truth("drawer", OPTS)
    jt = truth.joint_of("drawer")
    labels, pixels, ids = _drawer_grid()
    on_drawer = pixels[:, 0] >= 32
    under = {int(f): int(d) for f, d in zip(ids, on_drawer, strict=True)}
    right, wrong = _joint(0, 2, jt.axis), _joint(0, 1, np.cross(jt.axis, [1.0, 0.0, 0.0]))
    estimates = []
    for k in range(truth.n_frames):
        owner = 1 if k < 10 else 2
        fb = {int(f): (owner if d else 0) for f, d in zip(ids, on_drawer, strict=True)}
        estimates.append(SimpleNamespace(
            frame_index=k, joints=SimpleNamespace(joints=[right] if k >= jt.onset else []),
            features=SimpleNamespace(pixels=pixels, ids=ids, lost_ids=[]),
            bodies=SimpleNamespace(feature_body=fb)))
    result = SimpleNamespace(
        joints=[wrong, right], online_joints=[wrong, right], last_frame=truth.n_frames - 1,
        frames_processed=truth.n_frames, timing={}, warnings=[],
        bodies=[SimpleNamespace(id=0, static=True, centroid=np.zeros(3), last_seen=19),
                SimpleNamespace(id=1, static=False, centroid=np.zeros(3), last_seen=9),
                SimpleNamespace(id=2, static=False, centroid=np.zeros(3), last_seen=19)])
    frame_labels = {k: under for k in range(truth.n_frames)}
    report = evaluate_run(truth, estimates, result, labels, 30.0, frame_labels)
    (joint,) = report.joints
    assert joint.found and joint.axis_err_deg == pytest.approx(0.0, abs=1e-6)
    assert report.spurious == 1
