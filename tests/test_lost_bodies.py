"""A part lost from view once its joint is known stays in the model: a door whose face turns to a
grazing angle, where the sensor returns neither corners nor depth, is still a door of the scene,
reported at the pose it was last seen with the joint it was last measured to have."""

from __future__ import annotations

import dataclasses

import numpy as np

from omip_py.config import JointsConfig, RigidBodiesConfig
from omip_py.estimator import DepthView
from omip_py.evaluation import axis_error_deg
from omip_py.levels.joints import JointLevel
from omip_py.levels.rigid_bodies import RigidBodyLevel
from omip_py.models import se3
from tests.test_depth_faces import (
    FPS,
    K,
    _door_features,
    _door_motion,
    _frame,
    _render,
    _wall_features,
)

LOST_AT = 50  # from this frame the door shows no feature and no depth
FRAMES = 130


def _door_frames(frames: int, *, stop: int = 60, back_at: int | None = None,
                 config: RigidBodiesConfig | None = None):
    """Levels 2 and 3 in their loop over a textured door that turns 0.8 degrees a frame about its
    vertical hinge from frame 10 to ``stop`` and is lost from view at LOST_AT (no feature, no
    depth where it is); from ``back_at`` it shows again, its features new ones. Yields the
    frame, the door's true motion, and the frame's bodies and joints."""
    bodies = RigidBodyLevel(config or RigidBodiesConfig(), static_camera=True)
    joints = JointLevel(JointsConfig())
    rng = np.random.default_rng(11)
    pixels, points = _wall_features()
    door = _door_features()
    for k in range(frames):
        T = _door_motion(k, stop=stop)
        depth = _render(T, rng)
        back = back_at is not None and k >= back_at
        visible = k < LOST_AT or back
        if not visible:
            # no depth where the door is: the pixels in front of the wall's hole and the wall
            depth[depth < _render(None, np.random.default_rng(k)) - 0.05] = np.nan
        d = se3.transform_points(T, door) if visible else np.zeros((0, 3))
        pts = np.concatenate([points, d])
        px = np.concatenate([pixels, K.project(d)]) if len(d) else pixels
        frame = _frame(k, px, pts)
        if back:
            ids = frame.ids.copy()
            ids[len(points):] += 1000
            frame = dataclasses.replace(frame, ids=ids)
        bs = bodies.correct(frame, joints.predict(k / FPS) if k else None, None,
                            DepthView(depth, K))
        yield k, T, bs, joints.correct(bs)


def _run(config: RigidBodiesConfig):
    """The door lost at LOST_AT and never back: the last frame's bodies and joints."""
    *_, (_, _, bs, js) = _door_frames(FRAMES, config=config)
    return bs, js


def test_a_door_lost_from_view_stays_in_the_model_with_its_joint():
    bs, js = _run(RigidBodiesConfig())
    (door,) = [b for b in bs.bodies if not b.static]
    assert not door.in_view and not door.observed
    assert LOST_AT - 5 <= door.last_seen < LOST_AT
    assert len(door.feature_ids) == 0
    # where it was last seen: the door's motion at that frame
    error = se3.inverse(_door_motion(door.last_seen)) @ door.pose
    assert np.degrees(se3.rotation_angle(error)) < 1.5
    (joint,) = [j for j in js.joints if j.in_tree]
    assert (joint.parent, joint.child, joint.type) == (0, door.id, "revolute")
    assert axis_error_deg(joint.axis, [0.0, 1.0, 0.0]) < 2.0
    # its angle as last measured (the door turned 0.8 degrees a frame from frame 10)
    assert abs(np.degrees(joint.value) - 0.8 * (door.last_seen - 10)) < 3.0


def test_without_report_lost_the_lost_door_leaves_the_model():
    bs, js = _run(dataclasses.replace(RigidBodiesConfig(), report_lost=False))
    assert [b for b in bs.bodies if not b.static] == []
    assert [j for j in js.joints if j.in_tree] == []


def test_a_lost_door_that_comes_back_is_seen_from_its_return():
    """The door, lost at LOST_AT, shows its features again from frame 90 (new ids) while it is
    still turning: it comes back under its id, and from that frame on it was last seen there,
    not where it was lost (its held pose and last_frame, should it be lost again at once)."""
    back = None
    for k, T, bs, _ in _door_frames(130, stop=200, back_at=90):
        moving = [b for b in bs.bodies if not b.static]
        if back is None and k >= 90 and moving and moving[0].in_view:
            back = k
            assert [b.id for b in moving] == [1]
            assert moving[0].last_seen == k
            error = se3.inverse(T) @ moving[0].pose
            assert np.degrees(se3.rotation_angle(error)) < 2.0
    assert back is not None and back < 110


def test_a_lost_door_that_shows_again_where_it_was_comes_back_still():
    """The door stops at frame 45 and is lost at LOST_AT (no feature, no depth); from frame 120
    it shows again where it stopped, its texture and depth back (new feature ids), and does not
    move. It comes back under its id, measured by those features, within 10 frames."""
    sets = [bs for _, _, bs, _ in _door_frames(140, stop=45, back_at=120)]
    assert not [b for b in sets[119].bodies if not b.static][0].in_view
    back = next(k for k in range(120, 140)
                if [b for b in sets[k].bodies if not b.static][0].in_view)
    assert back < 130
    (body,) = [b for b in sets[-1].bodies if not b.static]
    assert body.id == 1 and body.in_view and len(body.feature_ids) >= 30
    error = se3.inverse(_door_motion(139, stop=45)) @ body.pose
    assert np.degrees(se3.rotation_angle(error)) < 1.5
