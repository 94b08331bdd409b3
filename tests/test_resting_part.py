"""A part that has stopped keeps the features detected on it since: a still track that the static
body and the resting part explain alike goes to the part when it lies on the part's surface and
away from the static scene."""

from __future__ import annotations

import numpy as np

from omip_py.config import RigidBodiesConfig
from omip_py.levels.rigid_bodies_membership import Members, assign_free
from omip_py.levels.rigid_bodies_tracking import Body
from omip_py.levels.rigid_bodies_tracks import FeatureHistory
from omip_py.models import se3
from omip_py.models.body_ekf import BodyEstimate

FRAMES = 12


def _door_scene(seed: int = 2):
    """A wall at 1.6 m (static members), and a 0.6 x 0.8 m door hinged on a vertical line at
    x = -0.3 of the wall, swung 45 degrees towards the camera and at rest. The door's body holds
    8 members near its hinge and the surface it held while it moved (its whole face); new
    features are detected on the door's free half, on the wall beside the door, and on the frame
    of the opening by the hinge. Every track is still (1 mm noise)."""
    rng = np.random.default_rng(seed)
    wall = np.column_stack([rng.uniform(-1.2, 1.2, 300), rng.uniform(-0.6, 0.6, 300),
                            np.full(300, 1.6)])
    wall = wall[(wall[:, 0] < -0.35) | (wall[:, 0] > 0.35) | (np.abs(wall[:, 1]) > 0.45)]
    hinge = np.array([-0.3, 0.0, 1.6])
    angle = np.radians(45.0)
    # body frame: the door's face at rest in the wall's plane; its pose swings it about the hinge
    R = se3.exp(np.r_[0.0, angle, 0.0, 0.0, 0.0, 0.0])[:3, :3]
    pose = np.eye(4)
    pose[:3, :3] = R
    pose[:3, 3] = hinge - R @ hinge
    face = lambda n, x0, x1: np.column_stack([  # noqa: E731
        rng.uniform(x0, x1, n), rng.uniform(-0.4, 0.4, n), np.full(n, 1.6)])
    surface_b = face(150, -0.3, 0.3)
    members_b = face(8, -0.3, -0.2)
    new_door = se3.transform_points(pose, face(30, 0.0, 0.3))   # the free half, in camera0
    new_frame = np.column_stack([rng.uniform(-0.5, -0.4, 10), rng.uniform(-0.4, 0.4, 10),
                                 np.full(10, 1.6)])
    new_wall = np.column_stack([rng.uniform(0.4, 1.0, 20), rng.uniform(-0.4, 0.4, 20),
                                np.full(20, 1.6)])
    static = Members()
    static.add(np.arange(len(wall), dtype=np.int64), wall)
    est = BodyEstimate(pose, np.zeros(6), np.eye(12) * 1e-6)
    body = Body(id=1, first_frame=0, est=est, members=Members(),
                poses={k: pose for k in range(FRAMES)})
    body.add_members(np.arange(1000, 1008, dtype=np.int64), members_b)
    body.surface = np.concatenate([body.surface, surface_b])
    groups = {"door": new_door, "frame": new_frame, "wall": new_wall}
    ids, start = {}, 2000
    for name, pts in groups.items():
        ids[name] = np.arange(start, start + len(pts), dtype=np.int64)
        start += len(pts)
    history = FeatureHistory(FRAMES)
    all_ids = np.concatenate(list(ids.values()))
    all_pts = np.concatenate(list(groups.values()))
    cov = np.tile(np.eye(3) * 0.002**2, (len(all_ids), 1, 1))
    for k in range(FRAMES):
        history.add(k, all_ids, all_pts + rng.normal(0, 0.001, all_pts.shape), cov)
    return static, body, history, ids


def test_new_features_on_a_resting_door_join_it_and_the_walls_do_not():
    static, body, history, ids = _door_scene()
    free = np.concatenate(list(ids.values()))
    assign_free(free, static, [body], history, {}, RigidBodiesConfig())
    door = np.isin(ids["door"], body.members.ids)
    assert door.mean() >= 0.9, f"{door.sum()} of {len(door)} door features joined the door"
    assert not np.isin(ids["wall"], body.members.ids).any()
    assert np.isin(ids["wall"], static.ids).mean() >= 0.9
    # the frame of the opening, by the hinge, 10-20 cm from the door's face
    assert not np.isin(ids["frame"], body.members.ids).any()


def test_with_no_static_member_the_door_takes_the_features_on_its_surface():
    # The same door with no static member at all: the door's features join the door by its
    # surface alone, and the wall's, which its surface does not reach, go to the static body.
    static, body, history, ids = _door_scene()
    static = Members()
    free = np.concatenate(list(ids.values()))
    assign_free(free, static, [body], history, {}, RigidBodiesConfig())
    assert np.isin(ids["door"], body.members.ids).all()
    assert np.isin(ids["wall"], static.ids).all()
    assert not np.isin(ids["door"], static.ids).any()
