"""What is seen in front of the static scene's first surface moved there: the static body does not
take the features detected on a part after it stopped."""

from __future__ import annotations

import numpy as np
from test_resting_part import _door_scene

from omip_py.config import RigidBodiesConfig
from omip_py.estimator import CameraIntrinsics
from omip_py.levels.free_space import FreeSpace
from omip_py.levels.rigid_bodies_membership import assign_free
from omip_py.models import se3

INTR = CameraIntrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)


def _pixel_point(u: float, v: float, z: float) -> np.ndarray:
    return np.array([(u - INTR.cx) * z / INTR.fx, (v - INTR.cy) * z / INTR.fy, z])


def _wall_and_box() -> np.ndarray:
    """A wall at 2 m, a box front at 1 m over columns 300-399, a hole of no depth."""
    depth = np.full((480, 640), 2.0, np.float32)
    depth[:, 300:400] = 1.0
    depth[100:140, 100:140] = np.nan
    return depth


def test_in_front_of_the_first_surface_only_by_more_than_the_noise():
    space = FreeSpace(_wall_and_box(), INTR, np.eye(4), 2, 0.03, 6.0, 1.5e-3)
    points = np.array([
        _pixel_point(200, 240, 1.5),     # 50 cm in front of the wall
        _pixel_point(200, 240, 2.01),    # on the wall, with noise
        _pixel_point(200, 240, 1.95),    # 5 cm in front: within 3 cm + 6 sigma (3.6 cm at 2 m)
        _pixel_point(200, 240, 2.6),     # behind the wall (revealed by a part that moved away)
        _pixel_point(350, 240, 0.9),     # 10 cm in front of the box
        _pixel_point(350, 240, 1.0),     # on the box
        _pixel_point(400.4, 240, 1.0),   # the box's edge, projected a pixel onto the wall
        _pixel_point(120, 120, 0.5),     # where the first frame had no depth
        _pixel_point(-50, 240, 1.0),     # outside the first view
        [0.0, 0.0, -1.0],                # behind the camera
    ])
    expected = [True, False, False, False, True, False, False, False, False, False]
    np.testing.assert_array_equal(space.in_front(points), expected)
    assert space.in_front(np.zeros((0, 3))).shape == (0,)


def test_the_first_surface_is_where_its_camera_saw_it():
    # The first depth was taken by a camera 0.1 m to the right of camera0, 0.4 m behind it and
    # turned 5 degrees: a point on that surface is about 1.6 m from camera0, in front of the
    # surface if it were read as seen from camera0.
    T_c0_cr = se3.exp(np.r_[0.0, np.radians(5.0), 0.0, 0.1, 0.0, -0.4])
    space = FreeSpace(np.full((480, 640), 2.0, np.float32), INTR, T_c0_cr, 2, 0.03, 6.0, 1.5e-3)
    in_cr = np.array([_pixel_point(320, 240, 1.5), _pixel_point(320, 240, 2.0)])
    in_c0 = se3.transform_points(T_c0_cr, in_cr)
    np.testing.assert_array_equal(space.in_front(in_c0), [True, False])
    wrong = FreeSpace(np.full((480, 640), 2.0, np.float32), INTR, np.eye(4), 2, 0.03, 6.0, 1.5e-3)
    np.testing.assert_array_equal(wrong.in_front(in_c0), [True, True])


def test_a_depth_edge_of_the_first_view_decides_nothing():
    # A static point on the box's side of its edge, projected 3 px onto the wall by the camera's
    # error, is not taken for one in front of the wall; 10 px away from the edge it is.
    space = FreeSpace(_wall_and_box(), INTR, np.eye(4), 4, 0.03, 6.0, 1.5e-3)
    points = np.array([_pixel_point(403, 240, 1.0), _pixel_point(410, 240, 1.0)])
    np.testing.assert_array_equal(space.in_front(points), [False, True])


def _coasting(body, rate_deg: float = 0.15) -> None:
    """The door's estimate still turning towards its rest while the door has stopped: its poses
    over the window swing ``rate_deg`` a frame about the hinge, up to the rest pose."""
    hinge = np.array([-0.3, 0.0, 1.6])
    frames = sorted(body.poses)
    for k in frames:
        angle = np.radians(45.0 - rate_deg * (frames[-1] - k))
        R = se3.exp(np.r_[0.0, angle, 0.0, 0.0, 0.0, 0.0])[:3, :3]
        pose = np.eye(4)
        pose[:3, :3] = R
        pose[:3, 3] = hinge - R @ hinge
        body.poses[k] = pose


def test_a_stopped_door_keeps_its_new_features_from_the_static_body():
    # The resting door of test_resting_part, its estimate still turning (1.6 degrees over the
    # window) while its new features are still: they fit the static body better than the door,
    # and join it, unless they are seen in front of the first surface (the wall and the closed
    # door, all at 1.6 m).
    static, body, history, ids = _door_scene()
    _coasting(body)
    free = np.concatenate(list(ids.values()))
    assign_free(free, static, [body], history, {}, RigidBodiesConfig())
    assert np.isin(ids["door"], static.ids).mean() > 0.5

    static, body, history, ids = _door_scene()
    _coasting(body)
    space = FreeSpace(np.full((480, 640), 1.6, np.float32), INTR, np.eye(4), 2, 0.03, 6.0,
                      1.5e-3)
    assign_free(free, static, [body], history, {}, RigidBodiesConfig(), space.in_front)
    assert not np.isin(ids["door"], static.ids).any()
    # The wall beside the door and the frame of its opening are where they were first seen.
    assert np.isin(ids["wall"], static.ids).mean() >= 0.9
    assert np.isin(ids["frame"], static.ids).mean() >= 0.9
