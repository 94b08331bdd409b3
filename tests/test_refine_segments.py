"""The batch refinement frees the offset of every registration segment: a body whose features
were placed by its pose along a roughly known joint (after it was out of view) carries that
pose's error in every later pose, and taken as one trajectory the error shifts the hinge."""

from __future__ import annotations

import numpy as np

from omip_py.evaluation import axis_error_deg
from omip_py.models import se3
from omip_py.models.refine import refine_joint

AXIS = np.array([0.0, 1.0, 0.0])
POINT = np.array([0.3, 0.0, 1.4])  # parent frame


def _door_track(offset: np.ndarray, seed: int = 2):
    """A door opening 0 -> 1.2 rad in 60 poses; the last 30 carry a fixed right offset."""
    rng = np.random.default_rng(seed)
    xi = np.concatenate([AXIS, np.cross(POINT, AXIS)])
    T_ref = se3.make_pose(t=np.array([0.55, 0.0, 1.4]))  # the door's centre, 25 cm off the hinge
    q = np.linspace(0.0, 1.2, 60)
    poses, covs = [], []
    sigma = np.array([0.003] * 3 + [0.001] * 3)  # rad, m
    for i, qi in enumerate(q):
        T = se3.exp(xi * qi) @ T_ref
        if i >= 30:
            T = T @ offset
        poses.append(T @ se3.exp(rng.normal(0.0, sigma)))
        covs.append(np.diag(sigma**2))
    segments = (np.arange(60) >= 30).astype(int)
    return np.array(poses), np.array(covs), T_ref, q, segments


def _refine(poses, covs, T_ref, q, segments):
    return refine_joint(
        "revolute", poses, covs, T_ref, np.zeros((6, 6)),
        axis0=np.array([0.03, 1.0, 0.02]) / np.linalg.norm([0.03, 1.0, 0.02]),
        point0=POINT + np.array([0.01, 0.0, -0.01]), values0=q, segments=segments,
    )


def _hinge_error_m(res) -> float:
    d = res.point - POINT
    return float(np.linalg.norm(d - np.dot(d, AXIS) * AXIS))


def test_a_segment_placed_three_degrees_off_does_not_shift_the_hinge():
    # the second half's registration: tilted 3 degrees about the door's normal, 8 mm off
    offset = se3.exp(np.array([0.0, 0.0, np.radians(3.0), 0.008, 0.0, 0.0]))
    poses, covs, T_ref, q, segments = _door_track(offset)
    one = _refine(poses, covs, T_ref, q, None)
    two = _refine(poses, covs, T_ref, q, segments)
    # taken as one trajectory the offset shifts the hinge and tilts the axis ...
    assert _hinge_error_m(one) > 0.01 or axis_error_deg(one.axis, AXIS) > 1.0
    # ... with a reference of its own per segment it does not
    assert axis_error_deg(two.axis, AXIS) < 0.3
    assert _hinge_error_m(two) < 0.003
    # and the joint value is the joint's: not taken up by the segment's offset
    assert abs(two.values[-1] - 1.2) < 0.02


def test_segments_without_offset_refine_as_one_trajectory():
    poses, covs, T_ref, q, segments = _door_track(np.eye(4))
    one = _refine(poses, covs, T_ref, q, None)
    two = _refine(poses, covs, T_ref, q, segments)
    assert axis_error_deg(two.axis, AXIS) < 0.3
    assert _hinge_error_m(two) < 0.003
    assert abs(two.values[-1] - one.values[-1]) < 0.01


def test_poses_measured_along_the_joint_leave_the_axis_to_the_others():
    # 40 poses measured freely, then 30 that level 2 measured along the joint as level 3 knew it
    # then: 4 degrees off the true axis. Taken at their covariance they tilt the refined axis;
    # widened off the joint they give their values only.
    from omip_py.levels.joints import _without_joint_free_directions

    rng = np.random.default_rng(4)
    xi = np.concatenate([AXIS, np.cross(POINT, AXIS)])
    tilt = np.radians(4.0)
    a_old = np.array([np.sin(tilt), np.cos(tilt), 0.0])
    xi_old = np.concatenate([a_old, np.cross(POINT, a_old)])
    T_ref = se3.make_pose(t=np.array([0.55, 0.0, 1.4]))
    q = np.linspace(0.0, 1.4, 70)
    sigma = np.array([0.003] * 3 + [0.001] * 3)
    poses, along = [], np.arange(70) >= 40
    for i, qi in enumerate(q):
        if along[i]:
            # carried from the last free pose along the old axis
            T = se3.exp(xi_old * (qi - q[39])) @ se3.exp(xi * q[39]) @ T_ref
        else:
            T = se3.exp(xi * qi) @ T_ref @ se3.exp(rng.normal(0.0, sigma))
        poses.append(T)
    poses = np.array(poses)
    covs = np.tile(np.diag(sigma**2), (70, 1, 1))
    widened = _without_joint_free_directions(covs, poses, along, "revolute", a_old, POINT)

    def refined_axis(c):
        return refine_joint("revolute", poses, c, T_ref, np.zeros((6, 6)), axis0=a_old,
                            point0=POINT, values0=q).axis

    tilted = axis_error_deg(refined_axis(covs), AXIS)
    kept = axis_error_deg(refined_axis(widened), AXIS)
    assert tilted > 0.5
    assert kept < 0.2
