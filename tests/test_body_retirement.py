"""A body whose joint level 3 knows stays measured while features in view fix it along its
joint: a door at rest after turning away shows only a few, and a grasp planner still wants its
joint. Features by its hinge do not fix it: it is then coasted and retired."""

from __future__ import annotations

import numpy as np

from omip_py.config import RigidBodiesConfig
from omip_py.estimator import BodyPrediction
from omip_py.levels.rigid_bodies_membership import Members
from omip_py.levels.rigid_bodies_tracking import Body, correct_body, reset_covariance
from omip_py.models import se3
from omip_py.models.body_ekf import BodyEstimate, MotionNoise

# a door turned 1.2 rad about a vertical hinge at x = 0, z = 1.5, now at rest
HINGE = np.array([0.0, 1.0, 0.0, -1.5, 0.0, 0.0])  # [omega; v], v = -omega x point
POSE = se3.exp(HINGE * 1.2)


def _door(n_in_view: int, rng: np.random.Generator) -> tuple[Body, np.ndarray]:
    config = RigidBodiesConfig()
    points_b = np.column_stack([rng.uniform(0.05, 0.5, n_in_view),
                                rng.uniform(-0.3, 0.3, n_in_view), np.full(n_in_view, 1.5)])
    centre = points_b.mean(axis=0) if n_in_view else np.array([0.3, 0.0, 1.5])
    body = Body(1, 0, BodyEstimate(POSE.copy(), np.zeros(6), reset_covariance(centre, config)),
                Members(), {})
    body.add_members(np.arange(n_in_view, dtype=np.int64), points_b)
    return body, points_b


def _run(n_in_view: int, frames: int) -> Body:
    config = RigidBodiesConfig()
    rng = np.random.default_rng(3)
    body, points_b = _door(n_in_view, rng)
    prediction = BodyPrediction(0.0, {1: POSE}, {1: np.eye(6) * 1e-6}, {1: HINGE})
    noise = MotionNoise()
    for k in range(1, frames + 1):
        z = se3.transform_points(POSE, points_b) + rng.normal(0.0, 0.002, points_b.shape)
        C = np.tile(np.eye(3) * 0.002**2, (len(z), 1, 1))
        correct_body(body, k, np.arange(len(z)), z, C, prediction, 1 / 30.0, noise,
                     np.random.default_rng(k), config)
    return body


def test_a_door_with_a_known_joint_and_three_features_in_view_is_kept():
    config = RigidBodiesConfig()
    frames = 3 * config.coast_frames
    body = _run(3, frames)  # fewer than keep_features
    assert body.articulated
    assert body.low_frames == 0
    assert len(body.members) == 3
    # the door is still where it is
    centre = body.members.points_b.mean(axis=0)
    where = se3.transform_points(body.est.pose, centre[None])[0]
    assert np.linalg.norm(where - se3.transform_points(POSE, centre[None])[0]) < 0.01


def test_a_door_with_a_known_joint_and_no_feature_in_view_is_retired_after_coasting():
    # the level retires a body with a known joint once ``low_frames`` reaches ``coast_frames``
    config = RigidBodiesConfig()
    assert _run(0, config.coast_frames - 1).low_frames < config.coast_frames
    assert _run(0, config.coast_frames).low_frames >= config.coast_frames


def test_a_door_seen_by_its_hinge_alone_is_coasted_not_measured():
    """Three features within 2 cm of the hinge (a straggler of the frame, the door's hinge edge)
    barely move as the door turns: they leave its angle tens of degrees open, so the door is
    coasted along its joint, as with none in view, and retired after ``coast_frames``; three on
    its free edge measure it."""
    config = RigidBodiesConfig()
    rng = np.random.default_rng(3)
    face = np.column_stack([rng.uniform(0.05, 0.5, 200), rng.uniform(-0.3, 0.3, 200),
                            np.full(200, 1.5)])

    def run(x_range, frames):
        body, _ = _door(0, rng)
        body.surface = face.copy()  # where its features were while it was in view
        points_b = np.column_stack([rng.uniform(*x_range, 3), rng.uniform(-0.3, 0.3, 3),
                                    np.full(3, 1.5)])
        body.add_members(np.arange(3, dtype=np.int64), points_b)
        prediction = BodyPrediction(0.0, {1: POSE}, {1: np.eye(6) * 1e-3}, {1: HINGE})
        for k in range(1, frames + 1):
            z = se3.transform_points(POSE, points_b) + rng.normal(0.0, 0.002, points_b.shape)
            C = np.tile(np.eye(3) * 0.002**2, (3, 1, 1))
            correct_body(body, k, np.arange(len(z)), z, C, prediction, 1 / 30.0, MotionNoise(),
                         np.random.default_rng(k), config)
        return body

    hinge = run((0.005, 0.02), 5)
    assert not hinge.measured and hinge.low_frames == 5
    assert run((0.005, 0.02), config.coast_frames).low_frames >= config.coast_frames
    edge = run((0.45, 0.5), 3 * config.coast_frames)
    assert edge.measured and edge.along_joint and edge.low_frames == 0


def test_a_zero_along_joint_std_is_refused_by_name():
    import dataclasses

    import pytest

    from omip_py.errors import ConfigError
    from omip_py.levels.rigid_bodies import RigidBodyLevel

    with pytest.raises(ConfigError, match="along_joint_max_std_m"):
        RigidBodyLevel(dataclasses.replace(RigidBodiesConfig(), along_joint_max_std_m=0.0))
