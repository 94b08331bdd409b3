"""Round trips: frames written in every format read back with the same content."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from omip_py.estimator import CameraIntrinsics, Frame
from omip_py.io import FORMATS, open_recording, write_recording

INTR = CameraIntrinsics(52.5, 53.0, 15.5, 11.5, 32, 24)


def make_frames(n: int, seed: int = 0, poses: bool = True) -> list[Frame]:
    """Frames of random colour and depth, with a rotating and moving camera."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        depth = rng.uniform(0.3, 8.0, (24, 32)).astype(np.float32)
        depth[rng.random((24, 32)) < 0.1] = np.nan
        T = None
        if poses:
            T = np.eye(4)
            T[:3, :3] = Rotation.from_rotvec([0.01 * i, -0.02 * i, 0.3]).as_matrix()
            T[:3, 3] = [0.1 * i, -0.05, 1.0 + 0.01 * i]
        out.append(Frame(i, 1000.0 + i / 30.0, rng.integers(0, 256, (24, 32, 3), np.uint8),
                         depth, INTR, T))
    return out


def target(tmp_path: Path, fmt: str, name: str = "rec") -> Path:
    return tmp_path / (f"{name}.bag" if fmt == "ros1" else name)


def assert_same(written: list[Frame], read: list[Frame], lossless_rgb: bool, depth_tol: float,
                stamp_tol: float) -> None:
    assert len(read) == len(written)
    for a, b in zip(written, read, strict=True):
        assert b.index == a.index
        assert abs(b.stamp - a.stamp) <= stamp_tol
        assert b.rgb.dtype == np.uint8 and b.rgb.shape == a.rgb.shape
        if lossless_rgb:
            assert np.array_equal(b.rgb, a.rgb)
        assert b.depth.dtype == np.float32
        assert np.array_equal(np.isnan(b.depth), np.isnan(a.depth))
        assert np.nanmax(np.abs(b.depth - a.depth)) <= depth_tol
        assert b.intrinsics == a.intrinsics
        if a.T_world_camera is None:
            assert b.T_world_camera is None
        else:
            assert b.T_world_camera is not None
            np.testing.assert_allclose(b.T_world_camera, a.T_world_camera, atol=1e-6)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("compressed", [False, True])
def test_round_trip(tmp_path: Path, fmt: str, compressed: bool) -> None:
    frames = make_frames(12)
    path = target(tmp_path, fmt)
    write_recording(path, iter(frames), fmt, compressed=compressed, rgb_format="png", tf=True)
    with open_recording(path) as rec:
        read = list(rec.frames())
        assert rec.complete and rec.warnings == []
    # 16UC1 and compressedDepth hold millimetres (0.5 mm rounding); TUM holds 1/5000 m.
    depth_tol = 1e-4 + 1e-6 if fmt == "tum" else 5e-4 + 1e-6
    stamp_tol = 1e-6 if fmt == "tum" else 1e-9
    assert_same(frames, read, lossless_rgb=True, depth_tol=depth_tol, stamp_tol=stamp_tol)


@pytest.mark.parametrize("fmt", FORMATS)
def test_camera_poses_are_written_only_when_asked(tmp_path: Path, fmt: str) -> None:
    frames = make_frames(4)
    assert all(f.T_world_camera is not None for f in frames)
    path = target(tmp_path, fmt)
    write_recording(path, iter(frames), fmt)
    with open_recording(path) as rec:
        read = list(rec.frames())
    assert len(read) == 4 and all(f.T_world_camera is None for f in read)


@pytest.mark.parametrize("fmt", ["ros1", "mcap", "tum"])
def test_jpeg_colour_is_close(tmp_path: Path, fmt: str) -> None:
    rng = np.random.default_rng(3)
    smooth = np.clip(np.cumsum(rng.normal(0, 2, (24, 32, 3)), axis=1) + 128, 0, 255)
    frames = [Frame(i, 5.0 + i * 0.1, smooth.astype(np.uint8), np.full((24, 32), 1.5, np.float32),
                    INTR) for i in range(3)]
    path = target(tmp_path, fmt)
    write_recording(path, iter(frames), fmt, compressed=True)
    with open_recording(path) as rec:
        read = list(rec.frames())
    assert len(read) == 3
    err = np.abs(read[1].rgb.astype(int) - frames[1].rgb.astype(int))
    assert err.mean() < 6
    assert np.allclose(read[1].depth, 1.5)
    assert all(f.T_world_camera is None for f in read)


def test_frames_window_and_limit(tmp_path: Path) -> None:
    frames = make_frames(30, poses=False)
    path = target(tmp_path, "mcap")
    write_recording(path, iter(frames), "mcap")
    with open_recording(path) as rec:
        assert [f.index for f in rec.frames(max_frames=4)] == [0, 1, 2, 3]
        window = list(rec.frames(start=0.5, duration=0.2))
    stamps = [f.stamp - 1000.0 for f in window]
    assert len(window) == 6
    assert min(stamps) >= 0.5 - 1e-6 and max(stamps) < 0.7


def test_writer_refuses_existing_target(tmp_path: Path) -> None:
    path = target(tmp_path, "ros1")
    write_recording(path, iter(make_frames(2)), "ros1")
    with pytest.raises(FileExistsError):
        write_recording(path, iter(make_frames(2)), "ros1")
    with pytest.raises(ValueError, match="format"):
        write_recording(tmp_path / "x", iter(make_frames(2)), "rosbag3")


@pytest.mark.parametrize(("fmt", "compression"), [("ros1", "bz2"), ("ros1", "lz4"),
                                                  ("mcap", "zstd"), ("sqlite3", "zstd")])
def test_round_trip_of_compressed_bags(tmp_path: Path, fmt: str, compression: str) -> None:
    frames = make_frames(6)
    path = target(tmp_path, fmt)
    write_recording(path, iter(frames), fmt, bag_compression=compression, tf=True)
    with open_recording(path) as rec:
        read = list(rec.frames())
    assert_same(frames, read, lossless_rgb=True, depth_tol=5e-4 + 1e-6, stamp_tol=1e-9)
