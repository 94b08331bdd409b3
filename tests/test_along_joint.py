"""A body with a known joint that shows only a few features is corrected along its joint: a door
turned nearly edge-on keeps some features along one edge, which fix its opening but not its
other five degrees of freedom."""

from __future__ import annotations

import numpy as np

from omip_py.config import RigidBodiesConfig
from omip_py.estimator import BodyPrediction
from omip_py.levels.rigid_bodies_membership import Members
from omip_py.levels.rigid_bodies_tracking import Body, correct_body, reset_covariance
from omip_py.models import se3
from omip_py.models.body_ekf import BodyEstimate, MotionNoise

# a door about a vertical hinge at x = 0, z = 1.5 (camera0), opening 0.6 rad/s at 30 frames/s
HINGE = np.array([0.0, 1.0, 0.0, -1.5, 0.0, 0.0])  # [omega; v], v = -omega x point
RATE = 0.02
Q0 = 0.3


def _opening_door(points_b: np.ndarray, frames: int, predicted_rate: float, noise_m: float
                  ) -> tuple[list[float], list[float]]:
    """Follow the door for ``frames`` frames, level 3 predicting it at ``predicted_rate`` per
    frame; the rotation error (deg) and the centre's error (m) of the body at every frame."""
    config = RigidBodiesConfig()
    rng = np.random.default_rng(5)
    centre = points_b.mean(axis=0)
    body = Body(1, 0, BodyEstimate(se3.exp(HINGE * Q0), np.zeros(6),
                                   reset_covariance(centre, config)), Members(), {})
    body.add_members(np.arange(len(points_b), dtype=np.int64), points_b)
    noise = MotionNoise()
    rot_err, centre_err = [], []
    for k in range(1, frames + 1):
        truth = se3.exp(HINGE * (Q0 + RATE * k))
        # as level 3 predicts: the pose advanced along the joint, its covariance the body's
        # plus the step's (half the rate, 1 sigma) along the joint
        T_pred = se3.exp(HINGE * predicted_rate) @ body.est.pose
        g_b = se3.adjoint(se3.inverse(T_pred)) @ HINGE
        cov = body.est.cov[:6, :6] + np.outer(g_b, g_b) * (0.5 * RATE) ** 2
        prediction = BodyPrediction(k / 30.0, {1: T_pred}, {1: cov}, {1: HINGE})
        z = se3.transform_points(truth, points_b) + rng.normal(0.0, noise_m, points_b.shape)
        C = np.tile(np.eye(3) * noise_m**2, (len(z), 1, 1))
        correct_body(body, k, np.arange(len(z)), z, C, prediction, 1 / 30.0, noise,
                     np.random.default_rng(k), config)
        rot_err.append(np.degrees(se3.rotation_angle(se3.inverse(truth) @ body.est.pose)))
        c_true = se3.transform_points(truth, centre[None])[0]
        centre_err.append(float(np.linalg.norm(
            se3.transform_points(body.est.pose, centre[None])[0] - c_true)))
    return rot_err, centre_err


def test_a_door_showing_four_features_along_its_edge_follows_its_hinge():
    # four features along the far edge (a line parallel to the hinge, 0.45 m from it), with
    # 3 mm of noise; level 3 predicts the door 25 % slower than it opens
    config = RigidBodiesConfig()
    assert config.keep_features > 4
    y = np.array([-0.3, -0.1, 0.1, 0.3])
    points_b = np.column_stack([np.full(4, 0.45), y, np.full(4, 1.5)])
    rot_err, centre_err = _opening_door(points_b, 60, 0.75 * RATE, 0.003)
    # the opening is followed (the slow prediction alone lags 0.3 rad = 17 degrees after 60
    # frames) and the door does not tilt off its hinge
    assert max(rot_err) < 1.0
    assert max(centre_err) < 0.005


def test_a_door_showing_features_on_a_line_follows_its_hinge():
    # eight features, enough to be measured freely, but all on one line across the door: the
    # rotation about that line is not determined by them
    config = RigidBodiesConfig()
    n = 8
    assert n >= config.keep_features
    x = np.linspace(0.05, 0.45, n)
    points_b = np.column_stack([x, np.full(n, 0.2), np.full(n, 1.5)])
    rot_err, centre_err = _opening_door(points_b, 60, 0.75 * RATE, 0.003)
    assert max(rot_err) < 1.0
    assert max(centre_err) < 0.005
