"""The per-frame loop end to end: the predictions that go down, when they are made, and the camera
pose's source. Every run goes through ``Tracker`` on rendered frames (no stand-in level)."""

from __future__ import annotations

import dataclasses
from itertools import islice

import numpy as np
import pytest

from omip_py.benchmark import with_pipeline
from omip_py.config import Config
from omip_py.estimator import FeaturePrediction, FeatureSet
from omip_py.io import open_recording
from omip_py.models import se3
from omip_py.pipeline import Tracker, sample_path


@pytest.fixture(scope="module")
def sample_frames() -> list:
    """The first 45 frames of the bundled sample (320x240; its drawer is pulled from frame 14 at
    up to 1 cm a frame)."""
    with open_recording(sample_path()) as rec:
        return list(islice(rec.frames(), 45))


def _moving_body(tracker: Tracker):
    assert tracker.last is not None
    moving = [b for b in tracker.last.bodies.bodies if not b.static]
    assert moving, "the drawer has no body yet"
    return max(moving, key=lambda b: len(b.feature_ids))


def _median_error(pred: FeaturePrediction, features: FeatureSet, ids: np.ndarray) -> float:
    """Median distance (m) between predicted and tracked positions of the features ``ids``."""
    predicted = dict(zip(pred.ids.tolist(), pred.points, strict=True))
    tracked = dict(zip(features.ids.tolist(), features.points, strict=True))
    common = [i for i in ids.tolist() if i in predicted and i in tracked]
    assert len(common) >= 10
    d = [np.linalg.norm(predicted[i] - tracked[i]) for i in common]
    return float(np.median(d))


def test_predictions_after_dropped_frames_are_for_the_frame_that_came(sample_frames) -> None:
    """Two frames dropped while the drawer moves at 1.3 cm a frame: level 1 gets the drawer's
    features predicted for the stamp of the frame that came, not for the next 30 Hz slot."""
    tracker = Tracker()
    for frame in sample_frames[:32]:
        tracker.step(frame)
    body = _moving_body(tracker)
    last_stamp = sample_frames[31].stamp
    # what a loop predicting one nominal step ahead would have handed down
    nominal = tracker.rigid_bodies.predict(last_stamp + 1.0 / 30.0, tracker.joints.predict(
        last_stamp + 1.0 / 30.0))
    came = sample_frames[34]
    est = tracker.step(came)
    assert tracker.body_prediction is not None and tracker.body_prediction.stamp == came.stamp
    assert tracker.feature_prediction is not None
    real = _median_error(tracker.feature_prediction, est.features, body.feature_ids)
    one_step = _median_error(nominal, est.features, body.feature_ids)
    from omip_py.synth import load_truth

    values = load_truth(sample_path()).joints[0].values  # the drawer's pull (m)
    moved = abs(values[34] - values[31])
    assert moved > 0.03
    # the prediction for the real stamp accounts for most of the motion over the gap; one made for
    # the next 30 Hz slot misses most of it
    assert real < 0.3 * moved, f"{1e3 * real:.1f} mm off of a {1e3 * moved:.0f} mm motion"
    assert one_step > 0.5 * moved, f"{1e3 * one_step:.1f} mm off of a {1e3 * moved:.0f} mm motion"


def test_camera_pose_comes_from_tf_unless_told_otherwise() -> None:
    """Frames that carry the true camera pose: with TF it is used as given; with ``use_tf`` off
    (``omip-py run --no-tf``) it is estimated from the static scene, and close to the truth."""
    from omip_py.synth import SynthOptions, render_scene

    opts = SynthOptions(frames=60, width=320, height=240, fx=262.5, fy=262.5, seed=3,
                        camera="moving")
    frames = [f for f, _ in islice(render_scene("static", opts, tf=True), 20)]
    with_tf, without = Tracker(), Tracker(with_pipeline(Config(), use_tf=False))
    for frame in frames:
        a, b = with_tf.step(frame), without.step(frame)
    T_true = frames[-1].T_world_camera
    assert T_true is not None
    moved, _ = se3.pose_error(T_true, np.eye(4))
    assert moved > 0.002
    np.testing.assert_allclose(a.camera_pose, T_true, atol=1e-9)
    dt, dr = se3.pose_error(b.camera_pose, T_true)
    assert dt < 0.01 and np.degrees(dr) < 0.5
    assert not np.allclose(b.camera_pose, T_true, atol=1e-9)


def test_no_tf_option_sets_the_setting(capsys: pytest.CaptureFixture[str]) -> None:
    from omip_py.cli import main

    assert main(["run", "--no-tf", "--print-config"]) == 0
    out = capsys.readouterr().out
    assert "use_tf = false" in out
    assert main(["run", "--print-config"]) == 0
    assert "use_tf = true" in capsys.readouterr().out


def test_level_protocol_is_what_the_loop_drives() -> None:
    tracker = Tracker()
    features, bodies, joints = tracker.levels
    assert (features, bodies, joints) == (tracker.features, tracker.rigid_bodies, tracker.joints)
    assert features.predict(0.0, None) is None
    assert dataclasses.is_dataclass(joints.predict(0.0, None))


def _yanked_drawer(frames: int, fast_frames: float):
    """The drawer scene crept 8 cm, then pulled 18 cm in ``fast_frames`` frames."""
    from omip_py.synth.scenes import Profile, get_scene

    spec = get_scene("drawer")
    u0 = 0.1 + 42.0 / frames
    profile = Profile(((0.0, 0.0), (0.1, 0.0), (u0, 0.08), (u0 + fast_frames / frames, 0.26),
                       (1.0, 0.26)))
    parts = list(spec.parts)
    joint = parts[1].joint
    assert joint is not None
    parts[1] = dataclasses.replace(parts[1], joint=dataclasses.replace(joint, profile=profile))
    return dataclasses.replace(spec, parts=tuple(parts))


def _run(truth, frames, config: Config):
    from omip_py.benchmark import evaluate_run

    tracker = Tracker(config)
    estimates, on_part, part_lost = [], set(), 0
    for frame, ft in frames:
        est = tracker.step(frame)
        estimates.append(est)
        part_lost += len(on_part & set(est.features.lost_ids.tolist()))
        uv = np.round(est.features.pixels).astype(int)
        on_part = set(est.features.ids[ft.labels[uv[:, 1], uv[:, 0]] == 1].tolist())
    result = tracker.finish()
    return evaluate_run(truth, estimates, result, frames[-1][1].labels, 1.0), part_lost


@pytest.mark.slow
def test_a_yanked_drawer_is_followed_only_with_the_predictions_fed_down() -> None:
    """A drawer that creeps 8 cm, then is yanked 18 cm in 7 frames (up to 5.4 cm a frame): with
    the predictions fed down its features are tracked through the yank, the joint meets the bar
    and its value is within 2 cm; with no prediction below level 2 (plain LK from the previous
    position, the jump measured from there) the yank loses the drawer's features and its
    motion."""
    from omip_py.synth import SynthOptions
    from omip_py.synth.kinematics import scene_motion
    from omip_py.synth.render import Renderer
    from omip_py.synth.truth import truth_from_motion

    spec = _yanked_drawer(120, 7.0)
    opts = SynthOptions(frames=120, width=320, height=240, fx=262.5, fy=262.5, seed=0)
    motion = scene_motion(spec, opts)
    step = np.abs(np.diff(motion.values[1])).max()
    assert 0.05 < step < 0.055
    truth = truth_from_motion(spec, opts, motion)
    frames = list(Renderer(spec, opts, motion))
    config = with_pipeline(Config(), use_tf=False)
    full, lost_full = _run(truth, frames, config)
    cut, lost_cut = _run(truth, frames, with_pipeline(config, use_joint_prediction=False,
                                                      use_feature_prediction=False))
    # Type and refined axis as in the bar; the online axis and the latency of a drawer that
    # creeps before its yank are not what this test is about (README limits).
    joint = full.joints[0]
    assert joint.found and joint.est_type == "prismatic", full.joints
    assert joint.axis_err_deg is not None and joint.axis_err_deg <= 2.0, full.joints
    value_full, value_cut = full.joints[0].value_err, cut.joints[0].value_err
    assert value_full is not None and value_full <= 0.02
    assert value_cut is None or value_cut > 0.02
    assert lost_cut > 1.5 * lost_full


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["drawer", "door"])
def test_moving_camera_without_tf_meets_the_bar(scene: str) -> None:
    """The camera's motion estimated from the static scene (the true poses the frames carry are
    ignored): the same bar as with a static camera, and a value within 2 cm / 3 degrees."""
    from omip_py.benchmark import evaluate_scene, format_reports
    from omip_py.synth import SynthOptions

    report = evaluate_scene(scene, SynthOptions(frames=120, seed=1, camera="moving"),
                            with_pipeline(Config(), use_tf=False))
    assert report.passed, format_reports([report])
    joint = report.joints[0]
    assert joint.value_err is not None
    assert joint.value_err <= (0.02 if joint.true_type == "prismatic" else np.radians(3.0))
    assert joint.latency_frames is not None and joint.latency_frames <= 40
