"""A newborn body that loses some of its features at once is still followed: level 3 sees it, so
its joint can become known and keep it. (A part whose weak corners level 1 drops right after the
birth kept too few for a body of unknown joint, went unreported, and was retired.)"""

from __future__ import annotations

import numpy as np
from rigid_helpers import FPS, Part, Scene, Tracker, camera_motion, prismatic, static_motion

from omip_py.config import RigidBodiesConfig
from omip_py.estimator import FeatureSet
from omip_py.levels.joints import JointLevel
from omip_py.levels.rigid_bodies import RigidBodyLevel

AXIS = np.array([0.0, 0.0, -1.0])


def _without(fs: FeatureSet, gone: set[int]) -> FeatureSet:
    keep = ~np.isin(fs.ids, list(gone))
    lost = np.union1d(fs.lost_ids, np.intersect1d(fs.ids, list(gone)))
    return FeatureSet(fs.frame_index, fs.stamp, fs.ids[keep], fs.pixels[keep], fs.points[keep],
                      fs.covariances[keep], fs.ages[keep], fs.off_prediction[keep],
                      fs.new_ids[~np.isin(fs.new_ids, list(gone))], lost)


def test_a_newborn_drawer_left_with_ten_features_is_typed_and_kept():
    config = RigidBodiesConfig()
    parts = [
        Part((-0.9, -0.6, 2.0), (0.9, 0.6, 2.1), static_motion, 0.6),
        Part((-0.25, 0.05, 1.40), (0.15, 0.25, 1.50), prismatic(AXIS, 0.004, 8), 0.4),
    ]
    scene = Scene(parts, 90, camera_motion("static"), n_points=45, seed=3)
    level2, level3 = RigidBodyLevel(config), JointLevel()
    tracker = Tracker(scene)
    feature_pred = body_pred = None
    gone: set[int] = set()
    left = None
    for k in range(scene.frames):
        fs = _without(tracker.frame(k, feature_pred), gone)
        bodies = level2.correct(fs, body_pred)
        joints = level3.correct(bodies)
        moving = [b for b in bodies.bodies if not b.static]
        if moving and not gone:
            # right after its birth the drawer loses all but 10 of its features
            members = np.sort(moving[0].feature_ids)
            assert len(members) >= config.min_features
            gone = set(members[10:].tolist())
            left = set(members[:10].tolist())
        body_pred = level3.predict((k + 1) / FPS)
        feature_pred = level2.predict((k + 1) / FPS, body_pred)
    assert left is not None, "the drawer was born"
    assert config.keep_features <= 10 < config.min_features
    drawer = [b for b in bodies.bodies if not b.static and set(b.feature_ids.tolist()) & left]
    assert drawer, "the drawer's body is still reported at the end"
    pair = [j for j in joints.joints if drawer[0].id in (j.parent, j.child)]
    assert pair and pair[0].type == "prismatic"
    cos = abs(float(np.dot(pair[0].axis, AXIS)))
    assert np.degrees(np.arccos(min(cos, 1.0))) < 2.0
