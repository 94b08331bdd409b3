"""End to end: a moving part gets the features a body needs, whatever the texture around it."""

from __future__ import annotations

import numpy as np
from test_features_planes import Planes

from omip_py.evaluation import axis_error_deg
from omip_py.pipeline import Tracker
from omip_py.synth.options import SynthOptions
from omip_py.synth.render import Renderer
from omip_py.synth.scenes import (
    ROOM_BOXES,
    Box,
    JointSpec,
    PartSpec,
    PoseProfile,
    Profile,
    SceneSpec,
)

BIRTH_MINIMUM = 15  # rigid_bodies.min_features
_DEG = np.pi / 180.0


def _camera(target: tuple[float, float, float], distance: float, azimuth_deg: float,
            elevation_deg: float) -> dict:
    az, el = azimuth_deg * _DEG, elevation_deg * _DEG
    t = np.asarray(target, dtype=float)
    eye = t + distance * np.array([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.sin(el)])
    return {"eye": tuple(eye.tolist()), "target": tuple(t.tolist())}


def _carried_box() -> SceneSpec:
    """A box of about 3 % of the image lifted off a table and carried away, turning."""
    table = Box((-0.45, 0.2, 0.0), (0.45, 0.65, 0.45))
    box = Box((-0.1, 0.33, 0.45), (0.1, 0.53, 0.65))
    rest = Profile(((0.0, 0.0),))
    motion = PoseProfile(
        tuple(box.center.tolist()),
        tx=Profile(((0.0, 0.0), (0.2, 0.0), (0.9, 0.35), (1.0, 0.35))),
        ty=rest,
        tz=Profile(((0.0, 0.0), (0.2, 0.0), (0.5, 0.12), (1.0, 0.12))),
        roll=rest,
        pitch=rest,
        yaw=Profile(((0.0, 0.0), (0.2, 0.0), (0.9, 30 * _DEG), (1.0, 30 * _DEG))),
    )
    return SceneSpec(
        "carried_box",
        "a small box carried away",
        (
            PartSpec("static", ROOM_BOXES + (table,)),
            PartSpec("box", (box,), 0, JointSpec("disconnected", pose_profile=motion)),
        ),
        **_camera((0.0, 0.4, 0.5), 1.3, 10.0, 30.0),
    )


def _oven(drop_deg: float = 60.0, start: float = 0.2, end: float = 0.8) -> SceneSpec:
    """An oven-like door hinged at its bottom edge dropping open ``drop_deg`` degrees between
    the fractions ``start`` and ``end`` of the recording, seen from about the height of its top:
    its face turns away, losing most of its image area (edge-on near 70 degrees)."""
    carcass = Box((-0.3, 0.25, 0.0), (0.3, 0.7, 0.6))
    door = Box((-0.28, 0.228, 0.05), (0.28, 0.248, 0.55))
    handle = Box((-0.15, 0.205, 0.48), (0.15, 0.228, 0.51))
    drop = Profile(((0.0, 0.0), (start, 0.0), (end, drop_deg * _DEG), (1.0, drop_deg * _DEG)))
    return SceneSpec(
        "oven",
        "a door dropping open about its bottom hinge",
        (
            PartSpec("static", ROOM_BOXES + (carcass,)),
            PartSpec("door", (door, handle), 0,
                     JointSpec("revolute", (1.0, 0.0, 0.0), (0.0, 0.228, 0.05), drop)),
        ),
        **_camera((0.0, 0.3, 0.35), 1.3, 10.0, 5.0),
    )


def test_a_door_dropping_open_keeps_one_body_through_the_motion():
    frames = 90
    renderer = Renderer(_oven(), SynthOptions(frames=frames, seed=4))
    truth = renderer.truth()
    onset = int(np.argmax(renderer.motion.values[1] > 0))
    tracker = Tracker()
    bodies_seen: set[int] = set()
    last = None
    for k in range(frames):
        frame, labels = renderer.render(k)
        last = tracker.step(frame)
        moving = [b for b in last.bodies.bodies if not b.static]
        bodies_seen |= {b.id for b in moving}
        if k >= onset + 25:
            assert len(moving) == 1, f"frame {k}: {len(moving)} moving bodies"
    assert len(bodies_seen) == 1
    (door,) = [b for b in last.bodies.bodies if not b.static]
    fs = last.features
    cols, rows = np.rint(fs.pixels).astype(int).T
    on_door = labels.labels[rows, cols] == 1
    members = np.isin(fs.ids, door.feature_ids)
    share = (labels.labels == 1).sum() / np.isfinite(frame.depth).sum()
    assert members.sum() >= BIRTH_MINIMUM and members.sum() >= 0.6 * 300 * share
    assert on_door[members].mean() > 0.9
    result = tracker.finish()
    joint = next(j for j in result.joints if j.in_tree)
    assert joint.type == "revolute"
    assert axis_error_deg(joint.axis, truth.joint_of("door").axis) < 3.0


def test_a_door_dropping_past_edge_on_keeps_its_body_and_its_joint():
    # Dropping 100 degrees, the door's front turns edge-on near 70 and its features are lost;
    # its inner face comes into view after. The body is coasted along its joint meanwhile and
    # the features of the inner face give it back: one body, alive at the end, on the door.
    frames = 120
    renderer = Renderer(_oven(100.0, 0.15, 0.75), SynthOptions(frames=frames, seed=4))
    truth = renderer.truth()
    tracker = Tracker()
    keep = tracker.config.rigid_bodies.keep_features
    bodies_seen: set[int] = set()
    hidden = 0
    last = None
    for k in range(frames):
        frame, labels = renderer.render(k)
        last = tracker.step(frame)
        fs = last.features
        cols, rows = np.rint(fs.pixels).astype(int).T
        # frames in which the door shows too few features for its body to be measured
        hidden += int((labels.labels[rows, cols] == 1).sum() < keep)
        bodies_seen |= {b.id for b in last.bodies.bodies if not b.static}
    assert hidden >= 3, "the door must lose its features for a while"
    assert len(bodies_seen) == 1
    (door,) = [b for b in last.bodies.bodies if not b.static]
    assert door.observed
    cols, rows = np.rint(last.features.pixels).astype(int).T
    members = np.isin(last.features.ids, door.feature_ids)
    assert members.sum() >= 6
    assert (labels.labels[rows, cols] == 1)[members].mean() > 0.9
    result = tracker.finish()
    joint = next(j for j in result.joints if j.in_tree)
    assert joint.type == "revolute"
    assert axis_error_deg(joint.axis, truth.joint_of("door").axis) < 3.0
    assert abs(abs(joint.value) - np.radians(100.0)) < np.radians(6.0)


def test_a_small_box_carried_away_gets_a_body():
    # About 3 % of the image: 6 of 300 features at rest. Within 10 frames of the lift it must
    # carry the birth minimum, and a body must hold its features to the end.
    frames = 90
    renderer = Renderer(_carried_box(), SynthOptions(frames=frames, seed=3))
    onset = int(np.argmax(renderer.motion.values[1] > 0))
    tracker = Tracker()
    on_part, in_body, shares = [], [], []
    for k in range(frames):
        frame, truth = renderer.render(k)
        est = tracker.step(frame)
        fs = est.features
        cols, rows = np.rint(fs.pixels).astype(int).T
        part = truth.labels[rows, cols]
        mine = part == 1
        on_part.append(int(mine.sum()))
        shares.append((truth.labels == 1).sum() / np.isfinite(frame.depth).sum())
        moving = {b.id for b in est.bodies.bodies if not b.static}
        owners = [est.bodies.feature_body.get(int(i), -1) for i in fs.ids[mine]]
        in_body.append(sum(o in moving for o in owners))
    assert min(shares) >= 0.02
    assert max(on_part[:onset]) < BIRTH_MINIMUM  # at rest it has only its share
    assert max(on_part[onset : onset + 11]) >= BIRTH_MINIMUM, on_part[onset : onset + 11]
    assert min(on_part[onset + 10 :]) >= 0.6 * 300 * min(shares[onset + 10 :])
    assert min(in_body[-20:]) >= BIRTH_MINIMUM, in_body[-20:]


def test_a_finely_textured_front_before_a_coarse_wall_slides_and_is_found():
    # The tall-door case: the front (16 % of the image) has a finer texture than the wall
    # behind it; it slides sideways from frame 10 at 3.8 mm a frame.
    onset = 10
    planes = Planes(
        fg_rect=(200, 140, 440, 340), noise=2.0, fg_texture=(0.7, 1.0), bg_texture=(3.0, 1.0),
        fg_shift=lambda k: (2.0 * max(0, k - onset), 0.0),
    )
    share = planes.labels(0).mean()
    tracker = Tracker()
    born = None
    for k in range(50):
        est = tracker.step(planes.frame(k))
        fs = est.features
        lab = planes.labels(k)
        front = lab[np.rint(fs.pixels[:, 1]).astype(int), np.rint(fs.pixels[:, 0]).astype(int)]
        n_front = int((front == 1).sum())
        assert n_front >= 0.6 * share * 300 and n_front >= BIRTH_MINIMUM
        moving = [b for b in est.bodies.bodies if not b.static]
        if moving and born is None:
            born = k
            members = np.isin(fs.ids, moving[0].feature_ids)
            assert (front[members] == 1).mean() > 0.95
    assert born is not None and born - onset <= 25
    result = tracker.finish()
    joint = next(j for j in result.joints if j.in_tree)
    assert joint.type == "prismatic"
    assert abs(joint.axis[0]) > np.cos(np.radians(2.0))
