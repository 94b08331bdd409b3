"""A textured part in a bare room: the estimated camera stays with the room, not the part."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.benchmark import with_pipeline
from omip_py.config import Config
from omip_py.models import se3
from omip_py.pipeline import Tracker
from omip_py.synth import SynthOptions, render_scene, scene_truth


@pytest.mark.parametrize("seed, kind", [(12, "prismatic"), (18, "revolute")])
def test_a_part_holding_nearly_every_feature_does_not_carry_the_camera(seed, kind):
    # Two scenes of the randomised family whose room is plain; the camera is static and
    # estimated. Seed 12: a pane sliding 2.6 m away holds 268 of the 300 features at frame 0;
    # counted by the view cells their features occupy it outweighed the room, and the camera
    # followed it (35 cm off at the end) until the room was tracked as the moving body; the
    # depth image shows the room fills 86 % of the view. Seed 18: a lid holds 270 of 286; a
    # least-squares refinement that counted the features alike let it drag the camera within
    # its gates (36 degrees off at the end).
    options = SynthOptions(frames=300, seed=seed)
    tracker = Tracker(with_pipeline(Config(), use_tf=False))
    worst = 0.0
    for frame, _ in render_scene("random", options, tf=True):
        est = tracker.step(frame)
        worst = max(worst, float(np.degrees(se3.rotation_angle(est.camera_pose))))
    result = tracker.finish(refine=False)
    truth = scene_truth("random", options)
    assert truth.joints[0].type == kind
    assert worst < 2.0, worst
    assert np.linalg.norm(est.camera_pose[:3, 3]) < 0.03
    joint = next(j for j in result.joints if (j.parent, j.child) in result.tree_edges)
    assert joint.parent == 0 and joint.type == kind
