"""Bodies seen by their depth (levels/depth_faces.py): a textureless part that moves towards the
camera is founded on the samples in front of the first surface, starts at rest, and is tracked
by its planes; nothing is founded on a still scene or on a region that is no plane."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from omip_py.config import Config, RigidBodiesConfig
from omip_py.estimator import CameraIntrinsics, DepthView, FeatureSet
from omip_py.levels.depth_faces import (
    Face,
    FaceFit,
    FaceTrack,
    least_motion,
    observed_twist,
)
from omip_py.levels.free_space import FreeSpace
from omip_py.levels.rigid_bodies import RigidBodyLevel
from omip_py.models import se3

K = CameraIntrinsics(262.5, 262.5, 159.5, 119.5, 320, 240)
FPS = 30.0
WALL_Z = 2.0
HINGE = np.array([-0.35, 0.0, WALL_Z - 0.01])  # the door's left edge, 1 cm proud of the wall
DOOR_W, DOOR_H = 0.5, 0.8


def _rays() -> np.ndarray:
    v, u = np.mgrid[0:K.height, 0:K.width]
    return np.dstack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(u.shape)])


def _door_motion(k: int, onset: int = 10, deg_per_frame: float = 0.8, stop: int = 60
                 ) -> np.ndarray:
    """The door's motion from rest at frame k (camera0): about the vertical hinge, its free edge
    towards the camera."""
    angle = np.radians(deg_per_frame * (min(k, stop) - onset)) if k > onset else 0.0
    a = np.array([0.0, 1.0, 0.0])
    return se3.exp(np.concatenate([a, -np.cross(a, HINGE)]) * angle)


def _render(T_door: np.ndarray | None, rng: np.random.Generator,
            bump: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """Depth (H, W) of a wall at WALL_Z holding a door (its rest rectangle a hole 40 cm deep)
    moved by T_door, with structured-light noise; ``bump``: a sphere (centre, radius) in
    front."""
    d = _rays()
    z = np.full(d.shape[:2], WALL_Z)
    x, y = d[..., 0] * WALL_Z, d[..., 1] * WALL_Z
    hole = (x >= HINGE[0]) & (x <= HINGE[0] + DOOR_W) & (np.abs(y) <= DOOR_H / 2)
    z[hole] = WALL_Z + 0.4
    if T_door is not None:
        n = T_door[:3, :3] @ np.array([0.0, 0.0, -1.0])
        q = se3.transform_points(T_door, HINGE[None])[0]
        t = (n @ q) / (d @ n)
        p = d * t[..., None]
        local = (p - q) @ T_door[:3, :3]  # door coordinates: x along it, y up
        on = (local[..., 0] >= 0) & (local[..., 0] <= DOOR_W)
        on &= (np.abs(local[..., 1]) <= DOOR_H / 2) & (t < z)
        z[on] = t[on]
    if bump is not None:
        c, r = bump
        b = d @ c
        disc = b**2 - np.sum(d**2, axis=2) * (c @ c - r**2)
        t = (b - np.sqrt(np.maximum(disc, 0.0))) / np.sum(d**2, axis=2)
        hit = (disc > 0) & (t < z)
        z[hit] = t[hit]
    z = z + 1.5e-3 * z**2 * rng.standard_normal(z.shape)
    return z.astype(np.float32)


def _wall_features(n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (n, 2) and points (n, 3) of features on the wall, away from the door."""
    rng = np.random.default_rng(3)
    u = np.concatenate([rng.uniform(5, 80, n // 2), rng.uniform(250, 315, n - n // 2)])
    v = rng.uniform(5, 235, n)
    p = np.stack([(u - K.cx) / K.fx * WALL_Z, (v - K.cy) / K.fy * WALL_Z, np.full(n, WALL_Z)], 1)
    return np.stack([u, v], 1), p


def _frame(k: int, pixels: np.ndarray, points: np.ndarray) -> FeatureSet:
    n = len(points)
    cov = np.tile(np.diag([1e-6, 1e-6, (1.5e-3 * WALL_Z**2) ** 2]), (n, 1, 1))
    ids = np.arange(n, dtype=np.int64)
    return FeatureSet(k, k / FPS, ids, pixels, points, cov, np.full(n, min(k, 1)),
                      np.zeros(n, bool), ids if k == 0 else ids[:0], ids[:0])


def _run(motion, frames: int, config: RigidBodiesConfig | None = None, bump_at=None):
    """Level 2 over a still camera and textureless parts: the bodies at every frame."""
    level = RigidBodyLevel(config or RigidBodiesConfig(), static_camera=True)
    rng = np.random.default_rng(11)
    pixels, points = _wall_features()
    out = []
    for k in range(frames):
        bump = bump_at(k) if bump_at is not None else None
        depth = _render(motion(k) if motion is not None else None, rng, bump)
        out.append(level.correct(_frame(k, pixels, points), None, None, DepthView(depth, K)))
    return level, out


def _moving(bodies):
    return [b for b in bodies.bodies if not b.static]


def test_a_textureless_door_is_founded_on_its_depth_and_tracked_from_rest():
    """No feature lies on the door: its depth alone founds its body, which starts at rest (its
    pose counts the turn before it was founded) and follows the door's 40 degrees to within a
    degree and a centimetre at its centre."""
    level, sets = _run(_door_motion, 70)
    bodies = _moving(sets[-1])
    assert len(bodies) == 1
    b = bodies[0]
    truth = _door_motion(69)
    centre = HINGE + np.array([DOOR_W / 2, 0.0, 0.0])
    error = se3.inverse(truth) @ b.pose
    assert np.degrees(se3.rotation_angle(error)) < 1.0
    shift = se3.transform_points(b.pose, centre[None]) - se3.transform_points(truth, centre[None])
    assert np.linalg.norm(shift) < 0.01
    # founded after the door began to move, its frame at rest
    assert b.first_frame > 10
    assert np.degrees(se3.rotation_angle(b.pose)) == pytest.approx(40.0, abs=1.0)
    # reported on every frame since its founding was confirmed, and not before the door moved
    first = next(i for i, s in enumerate(sets) if _moving(s))
    assert 10 < first < 40
    assert all(len(_moving(s)) == 1 for s in sets[first:])


def _door_features(n: int = 40) -> np.ndarray:
    """Points (n, 3) on the door's face at rest."""
    rng = np.random.default_rng(4)
    s = rng.uniform(0.05, DOOR_W - 0.05, n)
    y = rng.uniform(-DOOR_H / 2 + 0.05, DOOR_H / 2 - 0.05, n)
    return np.stack([HINGE[0] + s, y, np.full(n, HINGE[2])], 1)


def test_a_textured_door_whose_features_dwindle_keeps_its_one_body():
    """A door with 40 features founds its body from them; from frame 45 they are lost (its face
    turning away), while the door keeps turning towards the camera. Its region in front is the
    body's (its held surface lies on it) and founds no second body; once the body is retired
    (no joint is known here), the region brings it back, measured by its faces."""
    level = RigidBodyLevel(RigidBodiesConfig(), static_camera=True)
    rng = np.random.default_rng(11)
    pixels, points = _wall_features()
    door = _door_features()
    sets = []
    for k in range(80):
        T = _door_motion(k)
        n_door = len(door) if k < 45 else 0
        pts = np.concatenate([points, se3.transform_points(T, door[:n_door])])
        px = np.concatenate([pixels, K.project(pts[len(points):])])
        frame = _frame(k, px, pts)
        sets.append(level.correct(frame, None, None, DepthView(_render(T, rng), K)))
    ids = {b.id for s in sets for b in _moving(s)}
    assert len(ids) == 1
    assert level._next_id == 2  # one body founded in all
    assert level._bodies[0].face is not None  # brought back on its faces
    assert _moving(sets[44])  # the door's body, from its features
    (body,) = _moving(sets[-1])
    error = se3.inverse(_door_motion(79)) @ body.pose
    assert np.degrees(se3.rotation_angle(error)) < 1.5


def _drawer_motion(k: int, onset: int = 10, per_frame: float = 0.006, stop: int = 60
                   ) -> np.ndarray:
    """The door's rectangle pulled straight out towards the camera: a drawer's front."""
    return se3.make_pose(t=[0.0, 0.0, -per_frame * (min(k, stop) - onset) if k > onset else 0.0])


def test_a_textureless_drawer_front_is_tracked_along_its_normal_from_rest():
    _, sets = _run(_drawer_motion, 70)
    (b,) = _moving(sets[-1])
    truth = _drawer_motion(69)
    assert np.degrees(se3.rotation_angle(b.pose)) < 0.5
    assert np.linalg.norm(b.pose[:3, 3] - truth[:3, 3]) < 0.005  # of 30 cm
    assert b.first_frame > 10


def test_without_depth_faces_the_textureless_door_is_not_found():
    cfg = dataclasses.replace(RigidBodiesConfig(), depth_faces=False)
    _, sets = _run(_door_motion, 70, cfg)
    assert not _moving(sets[-1])


def _board(tilt_deg: float):
    """A board put up at frame 4 before the plain wall right of the door, 40 cm from it, never
    moved: the door's rectangle turned about its hinge by ``tilt_deg`` and moved."""
    a = np.array([0.0, 1.0, 0.0])
    turn = se3.exp(np.concatenate([a, -np.cross(a, HINGE)]) * np.radians(tilt_deg))
    return lambda k: None if k < 4 else se3.make_pose(t=[0.55, 0.0, -0.4]) @ turn


@pytest.mark.parametrize("tilt_deg", [0.0, 65.0])
def test_something_put_in_front_that_never_moves_is_never_reported(tilt_deg):
    """It came in front of the first surface, but not from it. Parallel to the wall it would pass
    for a drawer pulled out 40 cm had its motion from the wall been taken (``face_rest_max_m``);
    tilted, it is founded unconfirmed, retired, and not kept to come back."""
    level, sets = _run(_board(tilt_deg), 45)
    assert not any(_moving(s) for s in sets)
    assert not level._dormant


def test_a_still_scene_founds_no_body():
    _, sets = _run(None, 40)
    assert not any(_moving(s) for s in sets)


def _ball(k: int) -> tuple[np.ndarray, float]:
    """A ball 60 cm across, 20 cm in front of the wall, coming 1 cm a frame closer."""
    return np.array([0.3, 0.0, 1.8 - 0.01 * k]), 0.3


def test_a_region_in_front_that_is_no_plane_founds_no_body():
    """A ball in front of the first surface: its cap lies within the planes' tolerance, but a
    quadratic explains it (without that test it founds a body)."""
    _, sets = _run(None, 30, bump_at=_ball)
    assert not any(_moving(s) for s in sets)
    cfg = dataclasses.replace(RigidBodiesConfig(), face_curved_ratio=0.0)
    _, sets = _run(None, 30, cfg, bump_at=_ball)
    assert any(_moving(s) for s in sets)


def test_the_grid_pass_equals_in_front_on_the_back_projected_samples():
    rng = np.random.default_rng(5)
    first = _render(None, rng)
    T_c0_cr = se3.make_pose(se3.exp(np.array([0.01, -0.02, 0.0, 0.0, 0.0, 0.0]))[:3, :3],
                            [0.05, 0.0, 0.02])
    fs = FreeSpace(first, K, T_c0_cr, 2, 0.03, 6.0, 1.5e-3)
    depth = _render(_door_motion(40), rng)
    T = se3.make_pose(t=[0.02, 0.01, 0.0])
    points, ahead = fs.grid(depth, K, T, 4)
    v, u = np.mgrid[2:K.height:4, 2:K.width:4]
    z = depth[v, u].astype(float)
    p = np.dstack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z])
    ref = se3.transform_points(T, p.reshape(-1, 3)).reshape(p.shape)
    assert np.allclose(points, ref)
    assert ahead.sum() > 100
    assert np.array_equal(ahead.reshape(-1), fs.in_front(ref.reshape(-1, 3)))


def _plane_fit(normal, offset, centre) -> FaceFit:
    n = np.asarray(normal, float)
    return FaceFit(n[None], np.array([offset]), np.asarray(centre, float)[None],
                   np.array([400]), np.array([1e-3]), np.array([1e-3]),
                   np.ones((2, 2), bool), np.asarray(centre, float)[None])


def test_the_least_motion_of_a_turned_face_is_its_turn_about_the_hinge_in_it():
    """A face turned about an axis in its plane: the least motion that lays it on its new plane
    turns it by the same angle about the same direction, and leaves its centre on the arc."""
    c = RigidBodiesConfig()
    centre = np.array([0.0, 0.0, 2.0])
    face = Face(np.array([0.0, 0.0, -1.0]), -2.0)
    samples = centre + np.stack([np.linspace(-0.25, 0.25, 50), np.zeros(50), np.zeros(50)], 1)
    track = FaceTrack([face], np.ones((2, 2), bool), centre, samples)
    a = np.array([0.0, 1.0, 0.0])
    hinge = np.array([-0.25, 0.0, 2.0])
    T = np.eye(4)
    for _ in range(10):  # 2 degrees a frame
        T_true = se3.exp(np.concatenate([a, -np.cross(a, hinge)]) * np.radians(2.0)) @ T
        n = T_true[:3, :3] @ face.normal_b
        m = se3.transform_points(T_true, centre[None])[0]
        T, _ = least_motion(track, T, _plane_fit(n, n @ m, m), [(0, 0)], c)
    truth = se3.exp(np.concatenate([a, -np.cross(a, hinge)]) * np.radians(20.0))
    assert np.degrees(se3.rotation_angle(se3.inverse(truth) @ T)) < 0.01
    moved = se3.transform_points(T, centre[None])[0] - se3.transform_points(truth, centre[None])[0]
    assert np.linalg.norm(moved) < 0.004  # second order in the step, at 25 cm from the hinge


def test_the_observed_twist_drops_what_a_plane_does_not_see():
    c = RigidBodiesConfig()
    centre = np.array([0.1, 0.0, 2.0])
    face = Face(np.array([0.0, 0.0, -1.0]), -2.0)
    track = FaceTrack([face], np.ones((2, 2), bool), centre, centre[None])
    _, H = least_motion(track, np.eye(4), _plane_fit([0.0, 0.0, -1.0], -2.0, centre), [(0, 0)],
                        c)
    # about the centre: a turn about the normal and a shift along the face are not observed
    twist = np.array([0.3, 0.2, 0.5, 0.1, -0.2, 0.4])  # body frame = camera0 here
    out = observed_twist(twist, np.eye(4), centre, H)
    omega, v_c = out[:3], out[3:] + np.cross(out[:3], centre)
    assert omega == pytest.approx([0.3, 0.2, 0.0], abs=1e-9)
    assert v_c[:2] == pytest.approx([0.0, 0.0], abs=1e-9)
    v_c_in = twist[3:] + np.cross(twist[:3], centre)
    assert v_c[2] == pytest.approx(v_c_in[2])


@pytest.mark.slow
def test_a_striped_door_is_found_by_its_depth():
    """Random scene 7: a bottom-hinged door whose stripes give level 1 almost no corners (it
    is not found without its depth faces). Its joint: revolute, the axis within 2 degrees and
    its hinge within a centimetre."""
    from omip_py.benchmark import evaluate_scene
    from omip_py.synth import SynthOptions

    report = evaluate_scene("random", SynthOptions(frames=300, seed=7), Config())
    (joint,) = report.joints
    assert joint.found and joint.est_type == "revolute"
    assert joint.axis_err_deg <= 2.0
    assert joint.axis_pos_err_mm <= 10.0
