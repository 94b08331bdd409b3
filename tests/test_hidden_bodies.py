"""A body out of view: its joint motion recovered from the features that come back, and its shape
laid over them along the joint."""

from __future__ import annotations

import numpy as np

from omip_py.levels.rigid_bodies_membership import joint_motion, register_along_joint
from omip_py.models import se3


def _revolute_twist(axis, point) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([axis, np.cross(np.asarray(point, float), axis)])


def _prismatic_twist(axis) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([np.zeros(3), axis])


def _door_face(rng: np.random.Generator, n: int = 60) -> np.ndarray:
    """Points on a 0.5 x 0.7 m door face in the plane y = 1.5, hinged on the line x = 0."""
    return np.column_stack([rng.uniform(0.02, 0.5, n), np.full(n, 1.5), rng.uniform(0.0, 0.7, n)])


def test_joint_motion_recovers_a_rotation_about_an_offset_axis_and_a_slide():
    rng = np.random.default_rng(0)
    p0 = _door_face(rng)
    g = _revolute_twist([0.0, 0.0, 1.0], [0.0, 1.5, 0.0])
    for q in (-1.2, 0.3, 2.0):
        p = se3.transform_points(se3.exp(g * q), p0)
        np.testing.assert_allclose(joint_motion(g, p0, p), q, atol=1e-9)
    g = _prismatic_twist([0.2, -1.0, 0.1])
    p = se3.transform_points(se3.exp(g * 0.17), p0)
    np.testing.assert_allclose(joint_motion(g, p0, p), 0.17, atol=1e-9)


def test_the_shape_of_a_hidden_door_is_laid_over_new_features_at_its_angle():
    # The door was last seen at rest; new features (other points of its face, with 3 mm noise)
    # show it 40 degrees open. Its shape swung along its hinge lies over them there.
    rng = np.random.default_rng(1)
    shape = _door_face(rng, 3000)
    g = _revolute_twist([0.0, 0.0, 1.0], [0.0, 1.5, 0.0])
    seen = se3.transform_points(se3.exp(g * np.radians(40.0)), _door_face(rng, 30))
    seen += rng.normal(0.0, 0.003, seen.shape)
    q, spread = register_along_joint(g, shape, seen, truncate=0.1)
    assert abs(np.degrees(q) - 40.0) < 1.5
    # the shape sampled about 1 cm apart: the spread is the points' noise and that spacing
    assert spread < 0.01


def test_a_drawer_front_is_found_along_its_slide_but_not_a_neighbour_beside_it():
    # A drawer front (0.4 x 0.2 m, plane y = 1.0) slides along -y. Its new features 12 cm out
    # are found at 12 cm; the features of the drawer beside it (0.5 m to the side, same plane)
    # lie on no position of this one's front.
    rng = np.random.default_rng(2)
    front = np.column_stack([rng.uniform(-0.2, 0.2, 200), np.full(200, 1.0),
                             rng.uniform(0.0, 0.2, 200)])
    g = _prismatic_twist([0.0, -1.0, 0.0])
    out = front[rng.choice(200, 25, replace=False)] + np.array([0.0, -0.12, 0.0])
    q, spread = register_along_joint(g, front, out + rng.normal(0.0, 0.002, out.shape), 0.1)
    assert abs(q - 0.12) < 0.005
    assert spread < 0.01
    beside = out + np.array([0.6, 0.0, 0.0])
    _, spread = register_along_joint(g, front, beside, 0.1)
    assert spread > 0.3
