"""Level 2 against synthetic ground truth: accuracy, segmentation, birth latency, camera motion,
the RANSAC fallback and the kinematic prediction (levels/rigid_bodies.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rigid_helpers import (
    FPS,
    Tracker,
    body_part,
    centroid_error,
    final_pose_error,
    make_scene,
    pose_errors,
    run_level,
    run_point_tracks,
    segmentation_scores,
)

from omip_py.config import RigidBodiesConfig
from omip_py.levels.rigid_bodies import RigidBodyLevel
from omip_py.models import se3

ONSET = 8  # frame at which the scenes' parts start to move


def _level(config: RigidBodiesConfig | None = None, static_camera: bool = True) -> RigidBodyLevel:
    return RigidBodyLevel(config, static_camera=static_camera)


def _summary(scene, out):
    """Per true part: birth frame, mean/max centroid error (mm), mean rotation error (deg)."""
    res = {}
    for k, bs in enumerate(out):
        for b in bs.bodies[1:]:
            part = body_part(scene, b)
            r = res.setdefault(part, {"birth": k, "ids": set(), "c": [], "rot": []})
            r["ids"].add(b.id)
            r["c"].append(centroid_error(scene, b, k))
            r["rot"].append(pose_errors(scene, b, k)[1])
    return res


@pytest.mark.parametrize("name", ["drawer", "door", "three"])
def test_bodies_are_born_segmented_and_tracked_in_static_scenes(name):
    scene = make_scene(name, frames=50, lost_per_frame=0.01)
    out = run_level(_level(), scene)
    res = _summary(scene, out)
    parts = len(scene.parts) - 1
    assert sorted(res) == list(range(1, parts + 1)), "one body per moving part"
    for part, r in res.items():
        onset = ONSET + (6 if (name, part) == ("three", 3) else 0)
        assert len(r["ids"]) == 1, "a part is never split into two bodies"
        # the parts need 5-6 frames to move 3 cm or 6 degrees, segmentation runs every 5 frames
        assert r["birth"] - onset <= 12, f"birth latency {r['birth'] - onset} frames"
        assert np.mean(r["c"]) < 3.0 and np.max(r["c"]) < 6.0
        # rotation is noise-limited by the parts' small extent across the depth axis (a 0.2 m
        # drawer front, 3.4 mm depth noise): about 0.5 degrees, 1 degree for the smallest part
        assert np.mean(r["rot"]) < 1.2
    precision, recall = segmentation_scores(scene, out[-1])
    assert precision.min() > 0.95 and recall.min() > 0.85


def _movable_frame(joint) -> int:
    """First frame at which a part has moved enough to be born (6 degrees or 3 cm)."""
    c = RigidBodiesConfig()
    need = np.radians(c.birth_min_rotation_deg) if joint.type == "revolute" else (
        c.birth_min_translation_m
    )
    return int(np.argmax(np.abs(joint.values) >= need))


@pytest.mark.parametrize("name", ["door", "lid", "cabinet", "chain"])
def test_bodies_on_point_tracks_hold_the_whole_motion_of_their_parts(name):
    """On a scene's ideal point tracks (120 frames, 2 mm noise, 1 % of the features lost a frame)
    every moving part becomes one body, born soon after it has moved enough, never split or born
    again, whose pose at the end is the part's true motion since the first frame: the motion made
    before its birth included (and, for the lid on the box of ``chain``, the box's motion it rode
    on)."""
    truth, bodies = run_point_tracks(_level(), name)
    moving = [j.child for j in truth.joints]
    by_part = {}
    for tb in bodies.values():
        by_part.setdefault(tb.part, []).append(tb)
    assert sorted(by_part) == moving, "one body per moving part, none on the static scene"
    for joint in truth.joints:
        (tb,) = by_part[joint.child]
        assert tb.frames == list(range(tb.frames[0], truth.n_frames)), "never lost or re-born"
        # the part moves enough within a few frames; segmentation runs every 5 frames
        latency = tb.frames[0] - _movable_frame(joint)
        assert latency <= 2 * RigidBodiesConfig().segment_every, f"born {latency} frames late"
        assert tb.last.first_frame <= joint.onset, "the trajectory starts while the part rests"
        centre_mm, rot_deg = final_pose_error(truth, tb)
        assert centre_mm < 8.0 and rot_deg < 1.5, (centre_mm, rot_deg)


def test_a_part_lost_from_view_comes_back_as_the_same_body_with_its_motion():
    """The door opens 21.6 degrees and stops; its features are then out of view for 18 frames
    (the body is retired), come back as new features while it rests, and it opens again: the
    body found again is the same one, and its pose holds the first opening too."""
    stop, hidden, resume, frames = 26, (28, 46), 50, 80
    hinge = np.array([0.05, 0.0, 1.45])
    twist = np.array([0.0, 1.0, 0.0, *(-np.cross([0.0, 1.0, 0.0], hinge))])

    def angle(k: int) -> float:
        opened = 1.2 * (min(k, stop) - ONSET) if k > ONSET else 0.0
        return opened + (1.2 * (k - resume) if k > resume else 0.0)

    scene = make_scene("door", frames=frames)
    door = dataclasses.replace(
        scene.parts[1], motion=lambda k: se3.exp(twist * np.radians(angle(k)))
    )
    scene = dataclasses.replace(scene, parts=[scene.parts[0], door])
    level = _level()
    tracker = Tracker(scene)
    pred, door_ids = None, []
    for k in range(frames):
        if k == hidden[1]:
            scene.replace(np.flatnonzero(scene.labels == 1))
        fs = tracker.frame(k, pred)
        if hidden[0] <= k < hidden[1]:
            keep = np.array([scene.label_of[i] == 0 for i in fs.ids.tolist()])
            fs = dataclasses.replace(
                fs, ids=fs.ids[keep], pixels=fs.pixels[keep], points=fs.points[keep],
                covariances=fs.covariances[keep], ages=fs.ages[keep],
                off_prediction=fs.off_prediction[keep],
                new_ids=fs.new_ids[np.isin(fs.new_ids, fs.ids[keep])],
            )
        bs = level.correct(fs, None)
        pred = level.predict((k + 1) / FPS)
        door_ids.append({b.id for b in bs.bodies[1:] if body_part(scene, b) == 1})
    assert door_ids[hidden[0] - 1] == {1} and door_ids[-1] == {1}, "found again as body 1"
    assert set().union(*door_ids) == {1}, "never a second body on the door"
    body = bs.body(1)
    _, rot = pose_errors(scene, body, frames - 1)
    assert body.first_frame <= ONSET and rot < 1.5, (body.first_frame, rot)
    assert centroid_error(scene, body, frames - 1) < 10.0


def test_moving_camera_known_pose_is_as_accurate_as_a_static_camera():
    static = make_scene("drawer", frames=45, camera="static", lost_per_frame=0.01)
    moving = make_scene("drawer", frames=45, camera="moving", lost_per_frame=0.01)
    e_static = _summary(static, run_level(_level(), static))[1]["c"]
    e_moving = _summary(moving, run_level(_level(static_camera=False), moving, tf=True))[1]["c"]
    assert np.mean(e_moving) < np.mean(e_static) + 1.0


def test_moving_camera_estimated_from_the_static_features():
    scene = make_scene("drawer", frames=45, camera="moving", lost_per_frame=0.01)
    out = run_level(_level(static_camera=False), scene)
    cam = [1000 * se3.pose_error(bs.T_c0_ck, scene.camera(k))[0] for k, bs in enumerate(out)]
    # The drawer (40 % of the features) starts to move along the view axis at ONSET; while its
    # motion is within the depth noise of the background it drags the camera a little (a
    # transient), once it has left the static body the camera is back to a few mm.
    assert max(cam) < 25.0
    assert np.median(cam) < 5.0 and max(cam[20:]) < 12.0
    res = _summary(scene, out)
    assert list(res) == [1]
    assert np.mean(res[1]["c"]) < 4.0


def _jerk_scene(frames: int = 36, at: int = 24):
    scene = make_scene("drawer", frames=frames)
    # 3 cm across the drawer's constant-velocity motion (it moves towards the camera, -z): a jerk
    # that neither the constant-velocity nor the stop hypothesis predicts
    scene.overrides[1] = {k: se3.make_pose(t=[0.03, 0.0, 0.0]) for k in range(at, frames)}
    return scene, at


def test_ransac_fallback_recovers_a_sudden_jerk_and_the_filter_alone_loses_it():
    scene, at = _jerk_scene()
    level = _level()
    out = run_level(level, scene)
    body_id = out[at - 1].bodies[1].id
    after = [bs.body(body_id) for bs in out[at:]]
    assert all(b is not None for b in after), "the body survives the jerk"
    # recovered in the frame of the jerk itself, and every frame after
    assert max(centroid_error(scene, b, at + i) for i, b in enumerate(after)) < 5.0
    assert level.fallback_counts()[body_id] >= 1

    scene, at = _jerk_scene()
    no_ransac = dataclasses.replace(RigidBodiesConfig(), use_ransac_fallback=False)
    out = run_level(_level(no_ransac), scene)
    after = [bs.body(body_id) for bs in out[at:]]
    lost = [b is None or centroid_error(scene, b, at + i) > 20.0 for i, b in enumerate(after)]
    # The filter alone does not follow the jerk: the body is 3 cm off, its features leave its gate
    # and are freed, and it is found again only when a later segmentation (every
    # ``segment_every`` frames) finds its freed features moving like it and joins them back --
    # at least six frames lost, against none with the fallback.
    assert all(lost[:6]), "without the fallback the body is lost or 2 cm off after the jerk"


def test_predicted_features_land_on_the_next_measurements():
    scene = make_scene("door", frames=30)
    level = _level()
    tracker = Tracker(scene)
    pred = None
    errors = []
    for k in range(scene.frames):
        fs = tracker.frame(k, pred)
        if pred is not None and k > 20:
            truth = dict(zip(scene.ids.tolist(), tracker.prev_true.values(), strict=True))
            pairs = zip(pred.ids.tolist(), pred.points, strict=True)
            errors += [np.linalg.norm(p - truth[i]) for i, p in pairs if i in truth]
        level.correct(fs, None)
        pred = level.predict((k + 1) / FPS)
    assert len(errors) > 2000
    assert np.median(errors) < 0.004


def _swinging_door(frames: int = 36, fast_at: int = 22):
    """A door whose outer half (0.25-0.45 m from the hinge) is seen, opening at 1 deg/frame and
    swung at 5 deg/frame from ``fast_at``: constant velocity then misses its features by 2-3 cm and
    a feature moves 2-4 cm from its previous position."""
    hinge = np.array([0.05, 0.0, 1.45])
    twist = np.array([0.0, 1.0, 0.0, *(-np.cross([0.0, 1.0, 0.0], hinge))])

    def angle(k: int) -> float:
        if k <= ONSET:
            return 0.0
        if k <= fast_at:
            return 1.0 * (k - ONSET)
        return 1.0 * (fast_at - ONSET) + 5.0 * (k - fast_at)

    scene = make_scene("door", frames=frames)
    door = dataclasses.replace(
        scene.parts[1], lo=(0.30, -0.45, 1.40), hi=(0.50, -0.05, 1.45),
        motion=lambda k: se3.exp(twist * np.radians(angle(k))),
    )
    return dataclasses.replace(scene, parts=[scene.parts[0], door]), fast_at


@pytest.mark.parametrize("kinematic", [True, False])
def test_kinematic_prediction_keeps_a_body_through_a_fast_swing(kinematic):
    scene, fast_at = _swinging_door()
    # level 1 loses a feature when neither its predicted nor its previous position lies within
    # 1.5 cm (about 5 px here) of where it went
    out = run_level(_level(), scene, kinematic=kinematic, capture_m=0.015)
    body = out[fast_at - 1].body(1)
    assert body is not None and body_part(scene, body) == 1
    after = [bs.body(1) for bs in out[fast_at + 1 :]]
    if kinematic:
        assert all(b is not None for b in after), "the body survives the fast swing"
        errs = [centroid_error(scene, b, fast_at + 1 + i) for i, b in enumerate(after)]
        assert max(errs) < 5.0
    else:
        assert any(b is None for b in after), "constant velocity loses the body"
