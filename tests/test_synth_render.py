"""The renderer checked against its own ground truth: geometry, labels, noise, texture, seeds."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from omip_py.synth import OCCLUDER_LABEL, SynthOptions, point_tracks
from omip_py.synth.kinematics import scene_motion
from omip_py.synth.render import Renderer
from omip_py.synth.scenes import get_scene


def _renderer(name: str, **kw) -> Renderer:
    return Renderer(get_scene(name), SynthOptions(**kw))


def _surface_distance(points: np.ndarray, boxes) -> np.ndarray:
    """Distance (N,) of points (N, 3) to the nearest surface of a set of boxes."""
    best = np.full(len(points), np.inf)
    for b in boxes:
        q = np.abs(points - b.center) - b.half
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        inside = -np.max(q, axis=1)
        best = np.minimum(best, np.where(q.max(axis=1) > 0, outside, inside))
    return best


def _pixels_at_rest(r: Renderer, frame, labels, part: int) -> np.ndarray:
    """The labelled pixels of a part, back-projected and carried back to W at rest (N, 3)."""
    truth = r.truth()
    v, u = np.nonzero((labels == part) & np.isfinite(frame.depth))
    X_ck = frame.intrinsics.backproject(np.stack([u, v], 1), frame.depth[v, u])
    k = frame.index
    T = r.motion.T_w_c0 @ np.linalg.inv(truth.T_c0_part[part, k]) @ truth.T_c0_ck[k]
    return X_ck @ T[:3, :3].T + T[:3, 3]


@pytest.mark.parametrize(("name", "camera"), [
    ("cabinet", "moving"), ("chain", "static"), ("free", "moving"),
])
def test_depth_of_labelled_pixels_moves_with_the_true_part_pose(name, camera):
    r = _renderer(name, frames=60, noise="none", camera=camera, hand=True)
    scene = get_scene(name)
    checked = 0
    for k in (0, 20, 40, 59):
        frame, ft = r.render(k)
        assert np.array_equal(np.isnan(frame.depth), ft.labels == -1)
        for i, part in enumerate(scene.parts):
            X = _pixels_at_rest(r, frame, ft.labels, i)
            if len(X) < 50:
                continue
            d = _surface_distance(X, part.boxes)
            assert np.max(d) < 3e-4, (name, k, part.name, np.max(d))
            assert np.median(d) < 1e-4
            checked += 1
    assert checked >= 8


def test_hand_is_labelled_as_an_occluder_and_hides_the_handle():
    r = _renderer("drawer", frames=90, noise="none", hand=True)
    m = r.motion
    k = int(np.nonzero(m.hand_present & (m.hand_part == 1))[0][len(m.hand_part) // 6])
    frame, ft = r.render(k)
    hand = ft.labels == OCCLUDER_LABEL
    assert hand.sum() > 500
    # The hand's pixels lie on the hand's boxes posed at the handle.
    v, u = np.nonzero(hand)
    X = frame.intrinsics.backproject(np.stack([u, v], 1), frame.depth[v, u])
    T = np.linalg.inv(m.T_w_hand[k]) @ m.T_w_ck[k]
    d = _surface_distance(X @ T[:3, :3].T + T[:3, 3], get_scene("drawer").hand_boxes)
    assert np.max(d) < 3e-4
    # Without the hand the same pixels show the scene.
    r2 = _renderer("drawer", frames=90, noise="none", hand=False)
    assert not np.any(r2.render(k)[1].labels == OCCLUDER_LABEL)


@pytest.mark.parametrize(("name", "child"), [("door", 1), ("lid", 1), ("chain", 2)])
def test_joint_axis_lies_on_the_hinge_edge(name, child):
    """The hinged edge of the rendered part lies on the true axis, also where a parent moved it."""
    r = _renderer(name, frames=90, noise="none")
    truth = r.truth()
    joint = truth.joint_of(child)
    frames = [0, int(np.argmax(joint.values >= 0.1 * joint.values.max()))]
    if joint.parent != 0:
        frames.append(joint.onset - 1)  # the parent has moved, the child not yet
    axis_w = np.abs(r.motion.T_w_c0[:3, :3] @ joint.axis)
    panel = get_scene(name).parts[child].boxes[0]
    edge_len = 2 * panel.half[np.argmax(axis_w)]
    for k in frames:
        frame, ft = r.render(k)
        v, u = np.nonzero((ft.labels == child) & np.isfinite(frame.depth))
        X_ck = frame.intrinsics.backproject(np.stack([u, v], 1), frame.depth[v, u])
        X_c0 = X_ck @ truth.T_c0_ck[k][:3, :3].T + truth.T_c0_ck[k][:3, 3]
        # The axis is given at frame 0; a parent that moved has carried it along.
        T_p = truth.T_c0_part[joint.parent, k]
        a, p = T_p[:3, :3] @ joint.axis, T_p[:3, :3] @ joint.point + T_p[:3, 3]
        rel = X_c0 - p
        along = rel @ a
        dist = np.linalg.norm(rel - along[:, None] * a, axis=1)
        assert dist.min() < 0.002, (k, dist.min())
        # Pixels within 4 mm of the axis run along most of the hinged edge.
        assert np.ptp(along[dist < 0.004]) > 0.8 * edge_len, k


def test_point_tracks_lie_on_the_rendered_surfaces():
    opts = SynthOptions(frames=60, noise="none", camera="moving", width=320, height=240,
                        fx=262.5, fy=262.5)
    tracks = point_tracks("cabinet", opts, n_points=200)
    r = Renderer(get_scene("cabinet"), opts)
    agree = total = 0
    for k in (0, 30, 59):
        frame, ft = r.render(k)
        _, pts, labels = tracks.at(k, camera0=False)
        uv = np.rint(frame.intrinsics.project(pts)).astype(int)
        ok = (uv[:, 0] >= 1) & (uv[:, 0] < 319) & (uv[:, 1] >= 1) & (uv[:, 1] < 239)
        for (u, v), z, lab in zip(uv[ok], pts[ok, 2], labels[ok], strict=True):
            patch = ft.labels[v - 1:v + 2, u - 1:u + 2]
            if np.all(patch == lab):  # away from silhouettes, where rounding to a pixel is unfair
                total += 1
                agree += abs(frame.depth[v, u] - z) < 0.01
        total += 0
    assert total > 300 and agree / total > 0.97


def test_texture_gives_corners_that_lk_tracks_to_the_true_motion():
    r = _renderer("drawer", frames=120, noise="none")
    truth = r.truth()
    k = truth.joints[0].onset + 15  # the drawer is moving
    f0, t0 = r.render(k)
    f1, _ = r.render(k + 1)
    g0 = cv2.cvtColor(f0.rgb, cv2.COLOR_RGB2GRAY)
    g1 = cv2.cvtColor(f1.rgb, cv2.COLOR_RGB2GRAY)
    corners = cv2.goodFeaturesToTrack(g0, 300, 0.01, 7).reshape(-1, 2)
    assert len(corners) == 300
    # Detected on the drawer alone (as an evenly spreading detector would), it has corners too.
    drawer = cv2.erode((t0.labels == 1).astype(np.uint8), np.ones((9, 9), np.uint8))
    on_drawer = cv2.goodFeaturesToTrack(g0, 100, 0.01, 7, mask=drawer).reshape(-1, 2)
    assert len(on_drawer) >= 40
    corners = np.vstack([corners, on_drawer])
    on_drawer = np.arange(len(corners)) >= 300
    p1, st, _ = cv2.calcOpticalFlowPyrLK(g0, g1, corners.astype(np.float32), None,
                                         winSize=(21, 21), maxLevel=3)
    # The true flow: back-project, move with the labelled part's motion, project.
    ui = np.rint(corners).astype(int)
    z = f0.depth[ui[:, 1], ui[:, 0]]
    lab = t0.labels[ui[:, 1], ui[:, 0]]
    X = f0.intrinsics.backproject(ui, z)
    part = np.maximum(lab, 0)
    M = truth.T_c0_part[part, k + 1] @ np.linalg.inv(truth.T_c0_part[part, k])
    Y = np.einsum("nij,nj->ni", M[:, :3, :3], X) + M[:, :3, 3]
    expected = f0.intrinsics.project(Y) + (corners - ui)
    err = np.linalg.norm(p1.reshape(-1, 2) - expected, axis=1)
    good = (st.ravel() == 1) & np.isfinite(z)
    assert np.median(err[good]) < 0.2
    assert np.median(err[good & on_drawer]) < 0.3


def test_kinect_noise_statistics():
    r = _renderer("cabinet", frames=30, width=320, height=240, fx=262.5, fy=262.5)
    frame, ft = r.render(5)
    valid = np.isfinite(frame.depth)
    assert 0.01 < 1 - valid.mean() < 0.2
    z_true = ft.depth[valid]
    err = frame.depth[valid] - z_true
    assert np.allclose(frame.depth[valid] * 1000, np.rint(frame.depth[valid] * 1000), atol=1e-3)
    sigma = np.sqrt(1.5e-3**2 * z_true**4 + 1 / 12 * 1e-6)  # noise plus millimetre rounding
    assert 0.8 < np.std(err / sigma) < 1.2
    # Holes gather on depth edges.
    edges = cv2.Canny(np.nan_to_num(ft.depth * 100).astype(np.uint8), 10, 30) > 0
    assert (~valid[edges]).mean() > 5 * (~valid[~edges]).mean()
    # Colour noise is there, and a 'none' render of the same frame is clean.
    clean, _ = _renderer("cabinet", frames=30, width=320, height=240, fx=262.5, fy=262.5,
                         noise="none").render(5)
    diff = frame.rgb.astype(float) - clean.rgb
    assert 1.5 < diff.std() < 4.0
    assert np.array_equal(clean.depth, ft.depth, equal_nan=True)


def test_rendering_is_deterministic():
    a = _renderer("lid", frames=20, width=160, height=120, fx=131.25, fy=131.25, hand=True)
    b = _renderer("lid", frames=20, width=160, height=120, fx=131.25, fy=131.25, hand=True)
    c = _renderer("lid", frames=20, width=160, height=120, fx=131.25, fy=131.25, hand=True,
                  seed=1)
    for k in (0, 10, 19):
        fa, ta = a.render(k)
        fb, tb = b.render(k)
        assert fa.rgb.tobytes() == fb.rgb.tobytes() and fa.depth.tobytes() == fb.depth.tobytes()
        assert ta.labels.tobytes() == tb.labels.tobytes() and fa.stamp == fb.stamp
    assert c.render(10)[0].rgb.tobytes() != a.render(10)[0].rgb.tobytes()


def test_frames_carry_camera_pose_intrinsics_and_stamps():
    opts = SynthOptions(frames=8, width=64, height=48, fx=52.5, fy=52.5, camera="moving")
    r = Renderer(get_scene("door"), opts, tf=True)
    frames = [f for f, _ in r]
    assert all(f.T_world_camera is None for f, _ in Renderer(get_scene("door"), opts))
    motion = scene_motion(get_scene("door"), opts)
    assert [f.index for f in frames] == list(range(8))
    assert np.allclose([f.stamp for f in frames], motion.timeline.stamps)
    for f, T in zip(frames, motion.T_c0_ck, strict=True):
        assert np.allclose(f.T_world_camera, T)
        assert f.rgb.shape == (48, 64, 3) and f.rgb.dtype == np.uint8
        assert f.depth.shape == (48, 64) and f.depth.dtype == np.float32
        assert f.intrinsics.cx == 31.5 and f.intrinsics.fx == 52.5


@pytest.mark.parametrize("name", ["drawer", "door", "lid", "cabinet", "chain", "free"])
def test_level1_finds_features_on_every_moving_part(name):
    """With level 1's defaults, every moving part gets its share of features at frame 0."""
    from omip_py.levels.features import FeatureTracker

    scene = get_scene(name)
    frame, ft = Renderer(scene, SynthOptions(frames=30)).render(0)
    features = FeatureTracker().correct(frame, None)
    uv = np.rint(features.pixels).astype(int)
    labels = ft.labels[uv[:, 1], uv[:, 0]]
    valid = np.isfinite(frame.depth).sum()
    for i in range(1, len(scene.parts)):
        assert (ft.labels == i).mean() >= 0.09  # framed so that each part is well in view
        # its share: 60 % of its part of the valid-depth area, and what a body needs
        share = np.sum(ft.labels == i) / valid
        need = max(15, 0.6 * share * len(features))
        assert np.sum(labels == i) >= need, (scene.parts[i].name, np.sum(labels == i), need)
    assert np.sum(labels == 0) >= 100  # and the static part keeps plenty for the camera motion


def _full_cast(r: Renderer):
    """The same renderer casting every triangle at every pixel each frame (no static cache)."""
    r._hits = lambda verts, tri_idx: r._cast(verts, tri_idx)
    return r


def _flush_drawer_scene():
    """The drawer scene with the drawer's front flush with the carcass front at rest, so that
    a static and a moving face are hit at exactly the same depths in the first frames."""
    scene = get_scene("drawer")
    drawer, handle = scene.parts[1].boxes
    flush = dataclasses.replace(drawer, lo=(drawer.lo[0], 0.25, drawer.lo[2]))
    part = dataclasses.replace(scene.parts[1], boxes=(flush, handle))
    return dataclasses.replace(scene, parts=(scene.parts[0], part))


@pytest.mark.parametrize(("scene", "hand"), [
    (get_scene("cabinet"), True), (get_scene("chain"), False), (get_scene("free"), True),
    (_flush_drawer_scene(), True),
])
def test_static_camera_cache_renders_the_frames_of_the_full_cast(scene, hand):
    opts = SynthOptions(frames=40, width=320, height=240, fx=262.5, fy=262.5, hand=hand)
    fast, full = Renderer(scene, opts), _full_cast(Renderer(scene, opts))
    for k in (0, 1, 2, 5, 12, 20, 27, 33, 39):
        (fa, ta), (fb, tb) = fast.render(k), full.render(k)
        assert fa.rgb.tobytes() == fb.rgb.tobytes(), k
        assert fa.depth.tobytes() == fb.depth.tobytes(), k
        assert ta.labels.tobytes() == tb.labels.tobytes(), k
        assert ta.depth.tobytes() == tb.depth.tobytes(), k
    assert fast._static_hits is not None  # the cache was used
    if scene.parts[1].boxes[0].lo[1] == 0.25:
        # The flush front is hit at the carcass front's depth: ties the full scene decides.
        verts, tri_idx = fast._posed_mesh(0)
        static = fast._cast(verts, fast._static_tris)
        moving = fast._cast(verts, tri_idx[fast.tri_owner[tri_idx] != 0])
        assert np.sum((static.z == moving.z) & np.isfinite(static.z)) > 100


@pytest.mark.parametrize("name", ["door", "cabinet", "chain"])
def test_moving_camera_casts_the_faces_turned_towards_it_with_the_full_casts_hits(name):
    opts = SynthOptions(frames=300, camera="moving", hand=True, noise="none")
    r = Renderer(get_scene(name), opts)
    differing = 0
    for k in range(0, 300, 30):
        verts, tri_idx = r._posed_mesh(k)
        front = r._front_faces(verts, tri_idx)
        # a box seen from outside shows one to three of its six faces
        per_box = np.bincount(r._tri_box[front], minlength=len(tri_idx) // 12)
        assert per_box.min() >= 2 and per_box.max() <= 6
        full, culled = r._cast(verts, tri_idx), r._cast(verts, front)
        differing += int(np.sum((full.tri != culled.tri) | (full.z != culled.z)))
    # a ray grazing a box's outline, or two faces hit at one point, may differ
    assert differing <= 10


def test_wide_triangle_indices_render_the_same_frames_as_byte_indices():
    # Scenes of more than 21 boxes index their triangles with intp instead of a byte (cv2.LUT).
    opts = SynthOptions(frames=20, width=320, height=240, fx=262.5, fy=262.5, hand=True)
    scene = get_scene("cabinet")
    byte, wide = Renderer(scene, opts), Renderer(scene, opts)
    assert byte._index_dtype == np.uint8
    wide._index_dtype = np.intp
    for k in (0, 3, 12, 19):
        (fa, ta), (fb, tb) = byte.render(k), wide.render(k)
        assert fa.rgb.tobytes() == fb.rgb.tobytes(), k
        assert fa.depth.tobytes() == fb.depth.tobytes(), k
        assert ta.labels.tobytes() == tb.labels.tobytes(), k
