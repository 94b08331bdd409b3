"""Output files: URDF that a standard parser loads, features.csv, atomic JSON, result schema."""

from __future__ import annotations

import json

import numpy as np
import pytest

from omip_py.estimator import FeatureSet, JointState
from omip_py.models import se3
from omip_py.output.features_csv import features_csv
from omip_py.output.result import write_json_atomic
from omip_py.output.urdf import urdf_string


def _joint(parent, child, kind, axis=None, point=None, rng=(0.0, 0.0), in_tree=True):
    return JointState(parent=parent, child=child, type=kind, probabilities={kind: 1.0},
                      axis=None if axis is None else np.asarray(axis, float),
                      point=None if point is None else np.asarray(point, float),
                      value=rng[1], range=rng, in_tree=in_tree)


def test_urdf_loads_with_estimated_axes_and_limits(tmp_path):
    yourdfpy = pytest.importorskip("yourdfpy")
    # a drawer (body 1) sliding along -z, a lid (body 2) hinged on it, a door (3) on the carcass
    T_drawer = se3.make_pose(t=[0.0, 0.0, -0.2])  # the drawer has moved 0.2 m towards the camera
    joints = [
        _joint(0, 1, "prismatic", [0, 0, -1], [0.1, 0.2, 1.1], (0.0, 0.2)),
        # the lid's axis, in camera0 at the last frame, has been carried by the drawer
        _joint(1, 2, "revolute", [1, 0, 0], [0.1, 0.0, 0.9], (0.0, 1.0)),
        _joint(0, 3, "revolute", [0, 1, 0], [-0.3, 0.0, 1.2], (-0.1, 1.2)),
        _joint(0, 2, "disconnected", in_tree=False),
    ]
    poses = {0: np.eye(4), 1: T_drawer, 2: np.eye(4), 3: np.eye(4)}
    path = tmp_path / "model.urdf"
    path.write_text(urdf_string([0, 1, 2, 3], joints, poses))
    robot = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=False)
    by_name = {j.name: j for j in robot.robot.joints}
    assert set(by_name) == {"joint_0_1", "joint_1_2", "joint_0_3"}
    slide, lid, door = by_name["joint_0_1"], by_name["joint_1_2"], by_name["joint_0_3"]
    assert slide.type == "prismatic" and np.allclose(slide.axis, [0, 0, -1])
    assert slide.limit.lower == pytest.approx(0.0) and slide.limit.upper == pytest.approx(0.2)
    assert lid.parent == "body_1" and np.allclose(lid.axis, [1, 0, 0])
    # the lid's axis point in the drawer's reference frame is 0.2 m further back than at the end;
    # its origin is relative to the drawer's link origin (the drawer's centroid)
    lid_origin_c0 = np.asarray(slide.origin)[:3, 3] + np.asarray(lid.origin)[:3, 3]
    np.testing.assert_allclose(lid_origin_c0, [0.1, 0.0, 1.1], atol=1e-9)
    assert door.type == "revolute" and door.limit.lower == pytest.approx(-0.1)


def test_urdf_hangs_bodies_without_a_joint_from_the_root_as_floating():
    text = urdf_string([0, 1], [_joint(0, 1, "disconnected", in_tree=False)], {})
    assert 'type="floating"' in text and '<child link="body_1" />' in text


def test_features_csv_is_in_camera0():
    T = se3.make_pose(t=[0.5, 0.0, 0.0])
    fs = FeatureSet(3, 0.1, np.array([7, 9]), np.array([[10.0, 20.0], [30.0, 40.0]]),
                    np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 2.0]]), np.zeros((2, 3, 3)),
                    np.array([3, 0]), np.zeros(2, bool), np.array([9]), np.array([], int))
    rows = features_csv(fs, T, {7: 1}).strip().splitlines()
    assert rows[0] == "id,u,v,x,y,z,body"
    assert rows[1] == "7,10.00,20.00,0.50000,0.00000,1.00000,1"
    assert rows[2].endswith(",-1") and rows[2].startswith("9,30.00,40.00,0.60000")


def test_json_written_atomically_replaces_and_never_leaves_temporaries(tmp_path):
    path = tmp_path / "result.json"
    write_json_atomic(path, {"a": np.float64(1.5), "b": np.array([1, 2]), "c": float("nan")})
    write_json_atomic(path, {"a": 2})
    assert json.loads(path.read_text()) == {"a": 2}
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]
    with pytest.raises(TypeError):
        write_json_atomic(path, {"bad": object()})
    assert json.loads(path.read_text()) == {"a": 2}
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]
