"""Ground truth and point tracks of the synthetic scenes, on which the tests of every level rely."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.errors import InputError, UsageError
from omip_py.models import se3
from omip_py.synth import (
    OCCLUDER_LABEL,
    SceneTruth,
    SynthOptions,
    list_scenes,
    load_truth,
    point_tracks,
    scene_truth,
)
from omip_py.synth.kinematics import scene_motion
from omip_py.synth.scenes import get_scene
from omip_py.synth.truth import truth_dir, write_truth

SCENES = ["drawer", "door", "lid", "cabinet", "chain", "free", "static", "crossing"]


def test_every_scene_is_listed():
    assert list_scenes() == SCENES


def test_unknown_scene_names_the_known_ones():
    with pytest.raises(UsageError, match="drawer"):
        scene_truth("wardrobe")


@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize("camera", ["static", "moving"])
def test_joint_motion_follows_the_documented_convention(name, camera):
    truth = scene_truth(name, SynthOptions(frames=120, camera=camera))
    assert np.allclose(truth.T_c0_part[:, 0], np.eye(4))
    assert np.allclose(truth.T_c0_ck[0], np.eye(4))
    for j in truth.joints:
        assert 0 < j.onset < truth.n_frames - 1
        assert np.allclose(j.values[: j.onset], 0.0)
        if j.type == "disconnected":
            continue
        for k in range(0, truth.n_frames, 7):
            # D_k = T_p_c(k) T_p_c(0)^-1, with every part's frame equal to camera0 at frame 0.
            D = se3.inverse(truth.T_c0_part[j.parent, k]) @ truth.T_c0_part[j.child, k]
            q, a, p = j.values[k], j.axis, j.point
            if j.type == "revolute":
                xi = np.r_[q * a, -q * np.cross(a, p)]
            else:
                xi = np.r_[0, 0, 0, q * a]
            assert np.allclose(D, se3.exp(xi), atol=1e-9)


def test_travel_is_realistic():
    t = {n: scene_truth(n) for n in ["drawer", "door", "lid", "cabinet"]}
    assert 0.2 <= t["drawer"].joints[0].values.max() <= 0.3
    assert 60 <= np.degrees(t["door"].joints[0].values.max()) <= 90
    assert 50 <= np.degrees(t["lid"].joints[0].values.max()) <= 70
    drawer, door = t["cabinet"].joint_of("drawer"), t["cabinet"].joint_of("door")
    assert drawer.type == "prismatic" and door.type == "revolute"
    # One after the other: the drawer has stopped for good before the door starts.
    last_drawer_move = np.nonzero(np.abs(np.diff(drawer.values)) > 1e-9)[0].max()
    assert last_drawer_move < door.onset
    # A back-and-forth: the drawer goes out and comes part of the way back.
    assert drawer.values[-1] < drawer.values.max() - 0.1


@pytest.mark.parametrize(("name", "world_axis"), [
    ("drawer", (0, 1, 0)), ("door", (0, 0, 1)), ("lid", (1, 0, 0)), ("chain", (1, 0, 0)),
])
def test_axes_are_where_the_scene_puts_them(name, world_axis):
    """Door hinge vertical, lid hinge horizontal, drawer pulled straight out (room: z up)."""
    opts = SynthOptions(frames=30)
    motion = scene_motion(get_scene(name), opts)
    axis_w = motion.T_w_c0[:3, :3] @ scene_truth(name, opts).joints[0].axis
    assert abs(abs(axis_w @ np.asarray(world_axis, float)) - 1.0) < 1e-9


def test_chain_is_a_two_level_tree_whose_lid_axis_moves_with_the_box():
    truth = scene_truth("chain")
    box, lid = truth.joint_of("box"), truth.joint_of("lid")
    assert box.parent == 0 and lid.parent == truth.part_index("box")
    assert box.type == "prismatic" and lid.type == "revolute"
    # The box moves again after the lid has opened: the lid's axis is carried along.
    open_frame = int(np.argmax(lid.values))
    assert np.ptp(box.values[open_frame:]) > 0.1


def test_free_motion_twist_changes_direction():
    truth = scene_truth("free")
    T = truth.T_c0_part[1]
    j = truth.joints[0]
    twists = [se3.log(se3.inverse(T[k]) @ T[k + 5]) for k in range(j.onset, truth.n_frames - 5, 5)]
    twists = [x / np.linalg.norm(x) for x in twists if np.linalg.norm(x) > 1e-4]
    cosines = [abs(float(a @ b)) for a in twists for b in twists]
    assert min(cosines) < 0.5
    assert j.axis is None and j.point is None


def test_static_scene_has_no_motion():
    truth = scene_truth("static")
    assert truth.joints == () and truth.part_names == ("static",)
    assert np.allclose(truth.T_c0_part, np.eye(4))


def test_moving_camera_drifts_a_few_cm_and_degrees():
    truth = scene_truth("drawer", SynthOptions(camera="moving"))
    shift = np.linalg.norm(truth.T_c0_ck[:, :3, 3], axis=1).max()
    turn = max(np.degrees(se3.rotation_angle(T)) for T in truth.T_c0_ck)
    assert 0.01 < shift < 0.1 and 0.5 < turn < 6
    steps = np.linalg.norm(np.diff(truth.T_c0_ck[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 0.003  # smooth: under 3 mm a frame


def test_stamps_are_30hz_with_jitter_and_dropped_frames():
    truth = scene_truth("drawer", SynthOptions(frames=200, drop_frames=0.1, seed=3))
    dt = np.diff(truth.stamps)
    assert truth.n_frames == 200 and np.all(dt > 0)
    gaps = np.round(dt * 30.0)
    assert 8 <= np.sum(gaps >= 2) <= 40
    assert np.std(dt[gaps == 1]) > 1e-4


def test_truth_round_trips_through_json_and_the_truth_folder(tmp_path):
    truth = scene_truth("cabinet", SynthOptions(frames=40, hand=True, camera="moving"))
    back = SceneTruth.from_json(truth.to_json())
    assert back.part_names == truth.part_names and back.options == truth.options
    assert np.array_equal(back.T_c0_part, truth.T_c0_part)
    assert np.array_equal(back.T_c0_ck, truth.T_c0_ck)
    for a, b in zip(back.joints, truth.joints, strict=True):
        assert np.array_equal(a.values, b.values) and np.array_equal(a.axis, b.axis)
    rec = tmp_path / "cabinet.bag"
    assert write_truth(rec, truth) == truth_dir(rec) == tmp_path / "cabinet.bag.truth"
    assert np.array_equal(load_truth(rec).T_c0_part, truth.T_c0_part)
    with pytest.raises(InputError, match="truth.json"):
        load_truth(tmp_path / "missing.bag")


def test_point_tracks_move_rigidly_with_their_parts():
    opts = SynthOptions(frames=150, camera="moving", hand=True)
    truth = scene_truth("cabinet", opts)
    tracks = point_tracks("cabinet", opts, n_points=300, lost_per_frame=0.01)
    F, N = tracks.alive.shape
    assert np.all(tracks.alive.sum(axis=1) == 300)
    assert len(np.unique(tracks.ids)) == N > 300  # replacements got new ids
    # A point's life is one unbroken stretch: an id never comes back.
    starts = np.diff(tracks.alive.astype(int), axis=0) == 1
    assert np.all(starts.sum(axis=0) <= 1)
    for i in range(len(truth.part_names)):
        sel = tracks.labels == i
        assert sel.sum() >= 15
        expected = np.einsum("fij,nj->fni", truth.T_c0_part[i, :, :3, :3],
                             tracks.positions_c0[0, sel]) + truth.T_c0_part[i, :, None, :3, 3]
        assert np.allclose(tracks.positions_c0[:, sel], expected, atol=1e-9)
    back = np.einsum("fij,fnj->fni", truth.T_c0_ck[:, :3, :3], tracks.positions_ck)
    assert np.allclose(back + truth.T_c0_ck[:, None, :3, 3], tracks.positions_c0, atol=1e-9)
    hand = tracks.labels == OCCLUDER_LABEL
    assert hand.any() and not tracks.alive[~truth.hand_present][:, hand].any()


def test_point_tracks_are_visible_to_the_camera_and_deterministic():
    opts = SynthOptions(frames=60)
    a = point_tracks("door", opts, n_points=200, noise_m=0.002, lost_per_frame=0.02)
    b = point_tracks("door", opts, n_points=200, noise_m=0.002, lost_per_frame=0.02)
    assert np.array_equal(a.positions_c0, b.positions_c0) and np.array_equal(a.alive, b.alive)
    K = opts.intrinsics
    for k in (0, 30, 59):
        _, pts, _ = a.at(k, camera0=False)
        uv = K.project(pts)
        assert np.all((uv >= -1) & (uv <= [K.width, K.height]))
        assert np.all(pts[:, 2] > 0.4)
