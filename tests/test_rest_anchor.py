"""A body founded after its part moved starts at its rest pose: the features that founded it were
the static body's, whose coordinates say where they were at rest, so the motion made before the
birth's window (a segmentation that took its time, a history that did not reach back to the
onset) is counted in its pose and its joint value."""

from __future__ import annotations

import dataclasses

import numpy as np
from rigid_helpers import FPS, Part, Scene, Tracker, camera_motion, prismatic, static_motion

from omip_py.config import RigidBodiesConfig
from omip_py.levels.joints import JointLevel
from omip_py.levels.rigid_bodies import RigidBodyLevel

AXIS = np.array([0.0, 0.0, -1.0])
ONSET, SPEED = 8, 0.004  # the drawer opens 4 mm a frame from frame 8


def _run(config: RigidBodiesConfig, frames: int = 70):
    parts = [
        Part((-0.9, -0.6, 2.0), (0.9, 0.6, 2.1), static_motion, 0.6),
        Part((-0.25, 0.05, 1.40), (0.15, 0.25, 1.50), prismatic(AXIS, SPEED, ONSET), 0.4),
    ]
    scene = Scene(parts, frames, camera_motion("static"), n_points=60, seed=5)
    level2, level3 = RigidBodyLevel(config), JointLevel()
    tracker = Tracker(scene)
    feature_pred = body_pred = None
    for k in range(scene.frames):
        fs = tracker.frame(k, feature_pred)
        bodies = level2.correct(fs, body_pred)
        joints = level3.correct(bodies)
        body_pred = level3.predict((k + 1) / FPS)
        feature_pred = level2.predict((k + 1) / FPS, body_pred)
    moving = [b for b in bodies.bodies if not b.static]
    assert len(moving) == 1, "the drawer is one body"
    pair = [j for j in joints.joints if moving[0].id in (j.parent, j.child)]
    assert pair and pair[0].type == "prismatic"
    return moving[0], pair[0], (frames - 1 - ONSET) * SPEED


def test_a_drawer_segmented_late_counts_its_motion_from_rest():
    # The segmenter runs every 30 frames over a 12-frame history: the first window the birth
    # can fit begins about 10 frames (4 cm) after the onset.
    config = dataclasses.replace(RigidBodiesConfig(), segment_every=30, history_frames=12)
    body, joint, travel = _run(config)
    assert abs(joint.value - travel) < 0.005, (joint.value, travel)
    assert body.first_frame < 30 - 12, "the body starts at rest, before its window"
    # its pose is the drawer's motion from rest
    assert abs(float(body.pose[:3, 3] @ AXIS) - travel) < 0.005
