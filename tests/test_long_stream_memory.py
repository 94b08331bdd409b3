"""A live estimator runs in constant memory: levels 2 and 3 over a long generated stream."""

from __future__ import annotations

import dataclasses
import tracemalloc

import numpy as np
from rigid_helpers import FPS, Part, Scene, Tracker, camera_motion, static_motion

from omip_py.config import JointsConfig
from omip_py.levels.joints import JointLevel
from omip_py.levels.rigid_bodies import RigidBodyLevel
from omip_py.models import se3

FRAMES = 600
TRACE_FROM = 150
MAX_HISTORY = 100
POINTS = 100
CHECK_AT = 400


def _sliding(k: int) -> np.ndarray:
    """A drawer pulled out and pushed back in, over and over (12 cm, every 3 s)."""
    q = 0.06 * (1.0 - np.cos(2.0 * np.pi * max(k - 10, 0) / 90.0))
    return se3.make_pose(t=np.array([0.0, 0.0, -1.0]) * q)


def test_levels_2_and_3_hold_constant_memory_over_a_long_stream():
    """Features come and go (new ids every frame), the drawer never stops: the feature history,
    the record of freed features, the joint histories (thinned beyond ``max_history``) and the
    body poses kept for references stay bounded, and so does the memory."""
    parts = [
        Part((-0.9, -0.6, 2.0), (0.9, 0.6, 2.1), static_motion, 0.6),
        Part((-0.25, 0.05, 1.40), (0.15, 0.25, 1.50), _sliding, 0.4),
    ]
    scene = Scene(parts, FRAMES, camera_motion("static"), n_points=POINTS, lost_per_frame=0.02)
    level2 = RigidBodyLevel()
    level3 = JointLevel(dataclasses.replace(JointsConfig(), max_history=MAX_HISTORY))
    tracker = Tracker(scene)
    feature_pred = body_pred = None
    memory = {}
    try:
        for k in range(FRAMES):
            if k == TRACE_FROM:
                # traced from here on: what is still held later was allocated since
                tracemalloc.start()
            fs = tracker.frame(k, feature_pred)
            bodies = level2.correct(fs, body_pred)
            level3.correct(bodies)
            body_pred = level3.predict((k + 1) / FPS)
            feature_pred = level2.predict((k + 1) / FPS, body_pred)
            if k in (CHECK_AT, FRAMES - 1):
                memory[k] = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert scene.next_id > 3 * POINTS, "features were replaced all along"
    pairs = level3._pairs.values()
    assert any(len(p.history) > MAX_HISTORY // 2 for p in pairs), "the joint level saw the motion"
    assert all(len(p.history) <= MAX_HISTORY for p in pairs)
    assert all(len(p.poses) == len(p.history) for p in pairs)
    assert len(level2._freed_from) <= POINTS
    assert level2._history.capacity <= 4 * POINTS
    assert all(len(poses) <= 400 for poses in level3._pose_history.values())
    half, end = memory[CHECK_AT], memory[FRAMES - 1]
    assert end < 1.1 * half + 200_000, f"memory grew from {half} to {end} bytes"
