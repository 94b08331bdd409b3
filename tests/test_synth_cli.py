"""`omip-py synth`: every scene in every format reads back as rendered, with its ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.cli import main
from omip_py.io import open_recording
from omip_py.synth import SynthOptions, list_scenes, load_truth, read_labels
from omip_py.synth.render import Renderer
from omip_py.synth.scenes import get_scene, scene_families

TINY = ["--frames", "12", "--width", "64", "--height", "48"]
TINY_OPTIONS = SynthOptions(frames=12, width=64, height=48, fx=52.5, fy=52.5)


def _out(tmp_path, fmt):
    return tmp_path / ("rec.bag" if fmt == "ros1" else f"rec_{fmt}")


def test_list_names_every_scene(capsys):
    assert main(["synth", "--list"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert listed == list_scenes() + scene_families()


@pytest.mark.parametrize("fmt", ["ros1", "mcap", "sqlite3", "tum"])
@pytest.mark.parametrize("scene", list_scenes())
def test_every_scene_renders_in_every_format_and_reads_back(tmp_path, scene, fmt):
    out = _out(tmp_path, fmt)
    assert main(["synth", scene, "--out", str(out), "--format", fmt, *TINY]) == 0
    expected = list(Renderer(get_scene(scene), TINY_OPTIONS))
    with open_recording(out) as rec:
        frames = list(rec.frames())
    assert len(frames) == len(expected) == 12
    for f, (e, _) in zip(frames, expected, strict=True):
        assert np.array_equal(f.rgb, e.rgb)
        # kinect depth is whole millimetres, which 16-bit millimetre images keep exactly
        assert np.array_equal(np.isnan(f.depth), np.isnan(e.depth))
        assert np.allclose(f.depth, e.depth, atol=1e-6, equal_nan=True)
        assert abs(f.stamp - e.stamp) < 1e-6
        assert f.intrinsics == e.intrinsics
    truth = load_truth(out)
    assert truth.scene == scene and truth.n_frames == 12
    assert truth.label_frames == (0, 10, 11)
    assert np.array_equal(read_labels(out, 11), expected[11][1].labels)


def test_moving_camera_pose_is_in_the_recording_only_with_tf(tmp_path):
    out, bare = tmp_path / "m.bag", tmp_path / "bare.bag"
    assert main(["synth", "door", "--out", str(bare), "--camera", "moving", *TINY]) == 0
    with open_recording(bare) as rec:
        assert all(f.T_world_camera is None for f in rec.frames())
    assert main(["synth", "door", "--out", str(out), "--camera", "moving", "--hand",
                 "--noise", "none", "--tf", *TINY]) == 0
    truth = load_truth(out)
    with open_recording(out) as rec:
        poses = [f.T_world_camera for f in rec.frames()]
    assert truth.options.hand and truth.options.camera == "moving"
    # The recording's world frame is camera0, so the poses read back are T_c0_ck.
    assert np.allclose(np.stack(poses), truth.T_c0_ck, atol=1e-6)
    assert np.abs(truth.T_c0_ck[-1] - np.eye(4)).max() > 1e-3


def test_compressed_topics_are_much_smaller(tmp_path):
    raw, small = tmp_path / "raw.bag", tmp_path / "small.bag"
    args = ["--frames", "6", "--width", "160", "--height", "120"]
    assert main(["synth", "cabinet", "--out", str(raw), *args]) == 0
    assert main(["synth", "cabinet", "--out", str(small), "--compressed", *args]) == 0
    assert small.stat().st_size < 0.6 * raw.stat().st_size
    with open_recording(small) as rec:
        f = next(iter(rec.frames()))
    e, _ = Renderer(get_scene("cabinet"), SynthOptions(frames=6, width=160, height=120,
                                                       fx=131.25, fy=131.25)).render(0)
    assert np.allclose(f.depth, e.depth, atol=1e-6, equal_nan=True)  # depth PNG is lossless
    assert np.abs(f.rgb.astype(int) - e.rgb).mean() < 6  # JPEG colour


def test_bad_usage_exits_2_with_a_message(tmp_path, capsys):
    assert main(["synth", "wardrobe", "--out", str(tmp_path / "w.bag")]) == 2
    assert "unknown scene 'wardrobe'" in capsys.readouterr().err
    assert main(["synth", "drawer"]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["synth", "drawer", "--out", str(tmp_path / "folder")]) == 2
    assert "--format" in capsys.readouterr().err
    assert main(["synth", "drawer", "--out", str(tmp_path / "x.bag"), "--frames", "1"]) == 2
    assert "frames" in capsys.readouterr().err
    out = tmp_path / "d.bag"
    assert main(["synth", "drawer", "--out", str(out), *TINY]) == 0
    assert main(["synth", "drawer", "--out", str(out), *TINY]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["synth", "drawer", "--out", str(out), "--force", "--seed", "3", *TINY]) == 0
    assert load_truth(out).options.seed == 3
    assert main(["synth", "drawer", "--out", str(tmp_path / "no" / "d.bag"), *TINY]) == 2
    assert "does not exist" in capsys.readouterr().err
