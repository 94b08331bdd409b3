"""The LLE and subspace segmenters on generated chains, their selection, and the batch joint.

Documented F-measures (mean over the true parts at the last frame, ``articulated_chain`` with
300 points, 90 frames, depth noise 1.5e-3 z^2, seed 0, ``segment`` every 5 frames), also in the
README's segmentation table:

==========  ======  ======  ======  ======
method      2 parts         4 parts
----------  --------------  --------------
camera      static  moving  static  moving
==========  ======  ======  ======  ======
lle         0.95    0.95    0.65    0.50
subspace    0.95    0.95    0.70    0.60
==========  ======  ======  ======  ======
"""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.config import Config, SegmentationConfig
from omip_py.levels.rigid_bodies import RigidBodyLevel
from omip_py.levels.segmentation.avped import AvpedSegmenter
from omip_py.levels.segmentation.chain import articulated_chain
from omip_py.levels.segmentation.delaunay import DelaunaySegmenter
from omip_py.levels.segmentation.factory import make_segmenter
from omip_py.levels.segmentation.lle import LleSegmenter
from omip_py.levels.segmentation.metrics import segmentation_scores
from omip_py.levels.segmentation.subspace import SubspaceSegmenter
from omip_py.models.joint_from_segments import joint_from_segments
from omip_py.pipeline import Tracker

DOCUMENTED_F = {
    ("lle", 2, False): 0.95,
    ("lle", 2, True): 0.95,
    ("lle", 4, False): 0.65,
    ("lle", 4, True): 0.50,
    ("subspace", 2, False): 0.95,
    ("subspace", 2, True): 0.95,
    ("subspace", 4, False): 0.70,
    ("subspace", 4, True): 0.60,
}


def _run(method: str, every: int = 5, **kwargs):
    c = articulated_chain(n_points=300, **kwargs)
    seg = make_segmenter(SegmentationConfig(method=method))
    calls = []
    for f in range(c.n_frames):
        seg.update(c.ids[f], c.points[f])
        if (f + 1) % every == 0:
            calls.append(seg.segment())
    return c, calls


@pytest.mark.parametrize(("method", "parts", "moving"), sorted(DOCUMENTED_F))
def test_documented_f_measure_on_chains(method, parts, moving):
    c, calls = _run(method, n_parts=parts, moving_camera=moving)
    s = segmentation_scores(c.labels[-1], calls[-1].labels)
    assert s["mean_f_measure"] >= DOCUMENTED_F[(method, parts, moving)]
    # Not a trivial answer: more than one segment, never more than twice the parts.
    assert 2 <= s["n_segments"] <= 2 * parts


@pytest.mark.parametrize("method", ["lle", "subspace"])
def test_a_part_keeps_its_label_across_calls(method):
    c, calls = _run(method, n_parts=2)
    last = calls[-6:]
    for part in (0, 1):
        ids = c.ids[-1][c.labels[-1] == part]
        majority = []
        for seg in last:
            lab = seg.label_of()
            values, counts = np.unique([lab[i] for i in ids.tolist()], return_counts=True)
            majority.append(int(values[np.argmax(counts)]))
        assert len(set(majority)) == 1, majority
    # The two parts hold different labels.
    lab = last[-1].label_of()
    a = np.median([lab[i] for i in c.ids[-1][c.labels[-1] == 0].tolist()])
    b = np.median([lab[i] for i in c.ids[-1][c.labels[-1] == 1].tolist()])
    assert a != b


@pytest.mark.parametrize("method", ["lle", "subspace"])
def test_static_scene_is_one_segment(method):
    c, calls = _run(method, every=30, n_parts=4, amplitude_deg=0.0)
    assert calls[-1].n_segments == 1


@pytest.mark.parametrize("method", ["lle", "subspace"])
def test_replaced_tracks_are_labelled(method):
    c, calls = _run(method, n_parts=2, lost_per_frame=3)
    seg = calls[-1]
    assert np.array_equal(seg.ids, c.ids[-1])
    assert np.all(seg.labels >= 0)
    assert segmentation_scores(c.labels[-1], seg.labels)["mean_f_measure"] >= 0.9


def test_method_setting_picks_the_segmenter():
    kinds = {"avped": AvpedSegmenter, "lle": LleSegmenter, "subspace": SubspaceSegmenter,
             "delaunay": DelaunaySegmenter}
    for method, cls in kinds.items():
        assert isinstance(make_segmenter(SegmentationConfig(method=method)), cls)
        level = RigidBodyLevel(segmentation=SegmentationConfig(method=method))
        assert isinstance(level._segmenter, cls)
    assert isinstance(RigidBodyLevel()._segmenter, AvpedSegmenter)
    tracker = Tracker(Config(segmentation=SegmentationConfig(method="subspace")))
    assert isinstance(tracker.rigid_bodies._segmenter, SubspaceSegmenter)


@pytest.mark.parametrize("moving", [False, True])
def test_joint_from_segments_finds_the_chain_hinge(moving):
    c = articulated_chain(n_parts=2, n_points=300, moving_camera=moving)
    lab = c.labels[0]
    j = joint_from_segments(c.points[:, lab == 0], c.points[:, lab == 1])
    assert j.type == "revolute" and j.dof == 1
    # The hinge: the z axis through the chain's base, in the coordinates of frame 0.
    assert np.degrees(np.arccos(min(abs(j.axis[2]), 1.0))) < 1.0
    assert np.linalg.norm(j.point[:2] - [-0.30, 0.05]) < 0.005


def test_joint_from_segments_prismatic_rigid_and_free():
    rng = np.random.default_rng(0)
    F = 60
    A = rng.random((100, 3)) * [1.0, 0.5, 0.3] + [-0.5, -0.2, 1.2]
    B = rng.random((80, 3)) * [0.3, 0.2, 0.2] + [0.0, 0.0, 1.0]
    u = np.array([0.6, 0.0, -0.8])
    q = np.linspace(0.0, 0.2, F)
    ta = np.repeat(A[None], F, axis=0) + rng.normal(0, 2e-3, (F, 100, 3))
    tb = B[None] + q[:, None, None] * u + rng.normal(0, 2e-3, (F, 80, 3))
    j = joint_from_segments(ta, tb)
    assert j.type == "prismatic"
    assert np.degrees(np.arccos(min(float(j.axis @ u), 1.0))) < 2.0
    assert joint_from_segments(ta, ta[:, :40]).type == "rigid"
    # A tumbling body: a rotation about a moving axis and a translation, no shared point.
    angles = np.linspace(0.0, 1.0, F)
    tumble = np.empty_like(tb)
    for f, a in enumerate(angles):
        Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        Rx = np.array([[1, 0, 0], [0, np.cos(2 * a), -np.sin(2 * a)],
                       [0, np.sin(2 * a), np.cos(2 * a)]])
        tumble[f] = (B - B.mean(0)) @ (Rz @ Rx).T + B.mean(0) + [0.3 * a, 0.1 * a, 0.0]
    assert joint_from_segments(ta, tumble).type == "free"
