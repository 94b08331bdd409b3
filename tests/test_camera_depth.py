"""The camera pose refined on the depth image: the bare room's planes fix the camera's turn that
static features crowded into one part of the view leave loose, and a part that moves across the
view does not carry the camera with it."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.config import RigidBodiesConfig
from omip_py.estimator import CameraIntrinsics, DepthView
from omip_py.levels.camera_depth import make_reference, refine_camera
from omip_py.models import se3

K = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
# A room in camera0 (y down): floor, back wall, two side walls; planes n . X = d.
ROOM = [(np.array([0.0, -1.0, 0.0]), -0.6), (np.array([0.0, 0.0, 1.0]), 3.2),
        (np.array([1.0, 0.0, 0.0]), 1.6), (np.array([-1.0, 0.0, 0.0]), 1.7)]
# A box front (a drawer) 1.6 m away, covering about 15 % of the image at rest.
FRONT = (np.array([0.0, 0.0, 1.0]), 1.6, (-0.35, 0.25), (-0.15, 0.3))


def _render(T_c0_ck: np.ndarray, front_shift: float = 0.0, seed: int = 0) -> DepthView:
    """Depth (H, W) of the room and the box front (moved ``front_shift`` m towards the camera
    of camera0) seen from camera k, with depth noise of 1.5e-3 z^2."""
    v, u = np.mgrid[0:K.height, 0:K.width].astype(float)
    rays = np.dstack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)])  # camera k
    R, t = T_c0_ck[:3, :3], T_c0_ck[:3, 3]
    rays_c0 = rays @ R.T
    depth = np.full(u.shape, np.inf)
    for n, d in ROOM:
        den = rays_c0 @ n
        s = (d - n @ t) / np.where(np.abs(den) > 1e-9, den, np.nan)
        depth = np.where((s > 0) & (s < depth), s, depth)
    n, d, (x0, x1), (y0, y1) = FRONT
    d = d - front_shift
    den = rays_c0 @ n
    s = (d - n @ t) / np.where(np.abs(den) > 1e-9, den, np.nan)
    X = t + rays_c0 * s[..., None]
    hit = (s > 0) & (X[..., 0] > x0) & (X[..., 0] < x1) & (X[..., 1] > y0) & (X[..., 1] < y1)
    depth = np.where(hit & (s < depth), s, depth)
    rng = np.random.default_rng(seed)
    depth = depth + rng.normal(0.0, 1.0, depth.shape) * 1.5e-3 * depth**2
    return DepthView(np.where(np.isfinite(depth), depth, np.nan).astype(np.float32), K)


def _errors(T: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    E = se3.inverse(T_true) @ T
    return float(np.degrees(se3.rotation_angle(E))), float(np.linalg.norm(E[:3, 3]))


def _patch_features(T_c0_ck: np.ndarray, n: int = 60, seed: int = 1):
    """Static features crowded on the box front's carcass around it (camera k and camera0),
    with their noise: most of the view holds none."""
    rng = np.random.default_rng(seed)
    c0 = np.column_stack([rng.uniform(-0.45, 0.05, n), rng.uniform(-0.25, 0.1, n),
                          np.full(n, 1.61)])
    ck = se3.transform_points(se3.inverse(T_c0_ck), c0)
    sz = 1.5e-3 * ck[:, 2] ** 2
    covs = np.array([np.diag([(0.001 * z) ** 2, (0.001 * z) ** 2, s**2])
                     for z, s in zip(ck[:, 2], sz, strict=True)])
    ck = ck + rng.normal(0.0, 1.0, ck.shape) * np.sqrt(np.diagonal(covs, axis1=1, axis2=2))
    return ck, c0, covs, np.ones(n)


# the camera turned 2 degrees and moved 5 cm; the start is off along the patch's loose direction
T_TRUE = se3.exp(np.array([0.004, 0.035, -0.006, 0.05, -0.01, 0.02]))
LOOSE = se3.exp(np.array([0.0, 0.02, 0.0, -0.032, 0.0, 0.0]))  # 1.1 deg turn, 32 mm shift


def test_the_depth_fixes_the_turn_that_crowded_features_leave_loose():
    config = RigidBodiesConfig()
    ref = make_reference(_render(np.eye(4)), np.eye(4), config)
    start = LOOSE @ T_TRUE
    assert _errors(start, T_TRUE)[0] > 1.0
    T, fits, lands = refine_camera(ref, _render(T_TRUE, seed=2), start, config,
                                   _patch_features(T_TRUE))
    rot, shift = _errors(T, T_TRUE)
    assert fits > 0.8 and lands >= fits
    assert rot < 0.1 and shift < 0.005, (rot, shift)


def test_a_part_moving_across_the_view_does_not_carry_the_camera():
    config = RigidBodiesConfig()
    ref = make_reference(_render(np.eye(4)), np.eye(4), config)
    _, fits_still, _ = refine_camera(ref, _render(T_TRUE, seed=3), T_TRUE, config,
                                     _patch_features(T_TRUE))
    # the box front came 12 cm closer: its samples are off their reference plane
    view = _render(T_TRUE, front_shift=0.12, seed=3)
    T, fits, lands = refine_camera(ref, view, LOOSE @ T_TRUE, config, _patch_features(T_TRUE))
    rot, shift = _errors(T, T_TRUE)
    assert rot < 0.1 and shift < 0.005, (rot, shift)
    # the front's samples (about 15 % of the view) dropped out; they still land on the reference
    assert fits < fits_still - 0.08 and lands > fits_still - 0.02, (fits, fits_still, lands)


def test_no_depth_leaves_the_pose_as_it_was():
    config = RigidBodiesConfig()
    ref = make_reference(_render(np.eye(4)), np.eye(4), config)
    empty = DepthView(np.full((K.height, K.width), np.nan, np.float32), K)
    T, fits, lands = refine_camera(ref, empty, T_TRUE, config)
    assert fits == 0.0 and lands == 0.0
    np.testing.assert_allclose(T, T_TRUE, atol=1e-12)


def _worst_camera_error(config, options) -> tuple[float, float]:
    from omip_py.benchmark import with_pipeline
    from omip_py.pipeline import Tracker
    from omip_py.synth import render_scene, scene_truth

    truth = scene_truth("random", options)
    tracker = Tracker(with_pipeline(config, use_tf=False))
    worst = (0.0, 0.0)
    for frame, _ in render_scene("random", options):
        est = tracker.step(frame)
        rot, shift = _errors(est.camera_pose, truth.T_c0_ck[est.frame_index])
        worst = (max(worst[0], rot), max(worst[1], shift))
    return worst


@pytest.mark.slow
def test_a_moving_camera_over_a_bare_room_is_held_by_its_depth():
    # Randomised scene 17 with the camera moving: a cabinet 1.8 m away holds most of the static
    # features, the room's walls are bare. The feature fit alone is a degree off within 60 frames.
    import dataclasses

    from omip_py.config import Config
    from omip_py.synth import SynthOptions

    options = SynthOptions(frames=60, seed=17, camera="moving")
    rot, shift = _worst_camera_error(Config(), options)
    assert rot < 0.3 and shift < 0.012, (rot, shift)
    off = Config()
    off = dataclasses.replace(off, rigid_bodies=dataclasses.replace(off.rigid_bodies,
                                                                    camera_depth=False))
    rot_off, _ = _worst_camera_error(off, options)
    assert rot_off > 3 * rot, (rot_off, rot)
