"""Bad and awkward input: each exits 2 with a message naming what is wrong, or is read with a
warning where docs/contract.md says the readable part is used."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from omip_py.cli import main
from omip_py.estimator import CameraIntrinsics, Frame
from omip_py.io import messages as m
from omip_py.io import open_recording, write_recording
from omip_py.io.bag_writer import BagWriter

INTR = CameraIntrinsics(52.5, 53.0, 15.5, 11.5, 32, 24)
RGB = "/camera/rgb/image_raw"
INFO = "/camera/rgb/camera_info"
REG = "/camera/depth_registered/image_raw"
FRAME = "camera_rgb_optical_frame"


def colour(i: int, h: int = 24, w: int = 32) -> np.ndarray:
    rng = np.random.default_rng(i)
    return rng.integers(0, 256, (h, w, 3), np.uint8)


def depth_mm(i: int, h: int = 24, w: int = 32) -> np.ndarray:
    rng = np.random.default_rng(100 + i)
    return rng.integers(400, 5000, (h, w)).astype(np.uint16)


def write_bag(path: Path, fmt: str = "ros1", n: int = 8, *, rgb: tuple[str, str] | None = (
        RGB, "rgb8"), depths: tuple[tuple[str, str], ...] = ((REG, "16UC1"),),
        infos: tuple[str, ...] = (INFO,), depth_intr: dict[str, CameraIntrinsics] | None = None,
        stamps: list[float] | None = None, depth_value: np.ndarray | None = None) -> None:
    """A bag with the given colour topic/encoding, depth topics/encodings and CameraInfo topics.

    ``stamps`` are header stamps in write order (log time stays increasing), so that they can be
    out of order or repeated.
    """
    stamps = stamps if stamps is not None else [10.0 + i / 30 for i in range(n)]
    depth_intr = depth_intr or {}
    with BagWriter(path, fmt) as bag:
        s = bag.store
        for k, t in enumerate(stamps):
            log = 10.0 + k / 30
            for topic in infos:
                bag.write(topic, m.CAMERA_INFO, log, m.make_camera_info(s, t, FRAME, INTR))
            for topic, intr in depth_intr.items():
                bag.write(topic, m.CAMERA_INFO, log, m.make_camera_info(s, t, FRAME, intr))
            if rgb is not None:
                topic, enc = rgb
                img = colour(k)
                if enc == "bgr8":
                    img = img[:, :, ::-1]
                elif enc in ("mono8", "yuv422"):
                    img = img[:, :, 0] if enc == "mono8" else img[:, :, :2]
                bag.write(topic, m.IMAGE, log, m.make_image(s, t, FRAME, img, enc))
            for topic, enc in depths:
                size = depth_intr.get(topic.rsplit("/", 1)[0] + "/camera_info", INTR)
                d = depth_mm(k, size.height, size.width)
                if depth_value is not None:
                    d = depth_value.copy()
                if enc == "compressedDepth":
                    msg = m.make_compressed_depth(s, t, FRAME, d.astype(np.float32) / 1000)
                    bag.write(topic, m.COMPRESSED, log, msg)
                    continue
                if enc == "32FC1":
                    d = d.astype(np.float32) / 1000
                elif enc == "8UC1":
                    d = (d % 256).astype(np.uint8)
                bag.write(topic, m.IMAGE, log, m.make_image(s, t, FRAME, d, enc))


def run_info(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["info", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def assert_exit2(capsys: pytest.CaptureFixture[str], *argv: str, says: tuple[str, ...]) -> str:
    code, _, err = run_info(capsys, *argv)
    assert code == 2
    assert "Traceback" not in err
    for text in says:
        assert text in err, err
    return err


# -- not a recording ---------------------------------------------------------------------------
def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "nothere.bag"
    assert_exit2(capsys, str(path), says=(str(path), "no such file"))


@pytest.mark.parametrize("name", ["junk.bag", "junk.mcap", "junk.db3", "notes.txt"])
def test_not_a_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    path = tmp_path / name
    path.write_bytes(b"this is not a bag\n" * 100)
    assert_exit2(capsys, str(path), says=(str(path), "not a"))


def test_folder_that_is_no_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "empty").mkdir()
    assert_exit2(capsys, str(tmp_path / "empty"), says=("metadata.yaml", "rgb.txt"))


# -- unsuitable content ------------------------------------------------------------------------
def test_no_depth_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "nodepth.bag"
    write_bag(path, depths=())
    assert_exit2(capsys, str(path), says=("no depth image topic", "--depth-topic", RGB))


def test_unknown_colour_encoding(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "yuv.bag"
    write_bag(path, rgb=(RGB, "yuv422"))
    assert_exit2(capsys, str(path), says=("'yuv422' is not supported", RGB, "--rgb-topic"))


def test_unknown_depth_encoding_named_by_flag(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "d8"
    write_bag(path, "mcap", depths=((REG, "8UC1"),))
    assert_exit2(capsys, str(path), "--depth-topic", REG, says=("'8UC1'", REG, "16UC1"))
    assert_exit2(capsys, str(path), says=("no depth image topic", "'8UC1' is not supported"))


def test_all_invalid_depth(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "zeros.bag"
    write_bag(path, depth_value=np.zeros((24, 32), np.uint16))
    assert_exit2(capsys, str(path), says=(REG, "no valid pixel", "--depth-topic"))


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3"])
def test_empty_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str) -> None:
    path = tmp_path / ("empty.bag" if fmt == "ros1" else "empty")
    with BagWriter(path, fmt):
        pass
    assert_exit2(capsys, str(path), says=("empty recording",))


def test_empty_tum_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("rgb.txt", "depth.txt"):
        (tmp_path / name).write_text("# timestamp filename\n")
    assert_exit2(capsys, str(tmp_path), says=("empty recording",))


def test_no_camera_info_needs_intrinsics(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "noinfo.bag"
    write_bag(path, infos=())
    assert_exit2(capsys, str(path), says=("no CameraInfo", "--intrinsics fx,fy,cx,cy"))
    code, out, _ = run_info(capsys, str(path), "--intrinsics", "50,51,16,12")
    assert code == 0 and "fx=50.00" in out
    with open_recording(path, intrinsics=CameraIntrinsics(50, 51, 16, 12, 0, 0)) as rec:
        f = next(rec.frames())
    assert f.intrinsics == CameraIntrinsics(50, 51, 16, 12, 32, 24)


def test_bad_intrinsics_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "a.bag"
    write_bag(path)
    assert_exit2(capsys, str(path), "--intrinsics", "50,51,16", says=("--intrinsics",))


def test_tum_without_camera_needs_intrinsics(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "tum"
    frames = [Frame(i, 1.0 + i / 30, colour(i), depth_mm(i) / np.float32(1000), INTR)
              for i in range(3)]
    write_recording(path, iter(frames), "tum")
    (path / "camera.json").unlink()
    assert_exit2(capsys, str(path), says=("camera.json", "--intrinsics"))
    code, out, _ = run_info(capsys, str(path), "--intrinsics", "52.5,53,15.5,11.5")
    assert code == 0 and "32x24" in out


# -- choosing topics ---------------------------------------------------------------------------
def test_two_depth_topics_are_ambiguous(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    a, b = "/left/depth/image_raw", "/right/depth/image_raw"
    path = tmp_path / "two"
    write_bag(path, "mcap", depths=((a, "16UC1"), (b, "16UC1")))
    assert_exit2(capsys, str(path), says=(a, b, "--depth-topic"))
    with open_recording(path, depth_topic=b) as rec:
        assert rec.depth_topic == b
        assert len(list(rec.frames())) == 8


def test_registered_depth_is_preferred(tmp_path: Path) -> None:
    path = tmp_path / "reg.bag"
    write_bag(path, depths=(("/camera/depth/image_raw", "16UC1"), (REG, "16UC1"),
                            (REG + "/compressedDepth", "compressedDepth"),
                            ("/camera/depth_registered/image", "32FC1")))
    with open_recording(path) as rec:
        assert rec.depth_topic == REG
        assert rec.rgb_topic == RGB and rec.info_topic == INFO


@pytest.mark.parametrize("enc", ["bgr8", "mono8"])
def test_colour_encodings(tmp_path: Path, enc: str) -> None:
    path = tmp_path / f"{enc}.bag"
    write_bag(path, rgb=(RGB, enc), depths=((REG, "32FC1"),), n=3)
    with open_recording(path) as rec:
        frames = list(rec.frames())
    assert len(frames) == 3
    want = colour(1)
    if enc == "mono8":
        want = np.repeat(want[:, :, :1], 3, axis=2)
    assert np.array_equal(frames[1].rgb, want)
    np.testing.assert_allclose(frames[1].depth, depth_mm(1) / 1000.0, rtol=1e-6)


# -- sizes -------------------------------------------------------------------------------------
def test_half_size_depth_of_the_same_camera_is_scaled(tmp_path: Path) -> None:
    half = INTR.scaled(16, 12)
    path = tmp_path / "half.bag"
    write_bag(path, depths=((REG, "16UC1"),),
              depth_intr={"/camera/depth_registered/camera_info": half}, n=3)
    with open_recording(path) as rec:
        f = list(rec.frames())[1]
        assert any("resized" in w for w in rec.warnings)
    assert f.depth.shape == (24, 32) and f.intrinsics == INTR
    np.testing.assert_allclose(f.depth[::2, ::2], depth_mm(1, 12, 16) / 1000.0, rtol=1e-6)


def test_depth_of_another_camera_and_size_is_refused(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    other = CameraIntrinsics(40.0, 40.0, 9.0, 6.0, 16, 12)
    path = tmp_path / "other.bag"
    write_bag(path, depths=((REG, "16UC1"),),
              depth_intr={"/camera/depth_registered/camera_info": other}, n=3)
    assert_exit2(capsys, str(path), says=("32x24", "16x12", "not registered"))


# -- broken and disordered streams -------------------------------------------------------------
def frames_for(n: int) -> list[Frame]:
    return [Frame(i, 10.0 + i / 30, colour(i), depth_mm(i) / np.float32(1000), INTR)
            for i in range(n)]


def cut(path: Path, fraction: float) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])


@pytest.mark.parametrize(("fmt", "compression"), [("ros1", None), ("ros1", "lz4"),
                                                  ("mcap", None), ("mcap", "zstd")])
def test_truncated_bag_uses_the_readable_prefix(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str],
                                                fmt: str, compression: str | None) -> None:
    path = tmp_path / ("cut.bag" if fmt == "ros1" else "cut")
    n = 600  # about 3 MB in 1 MB chunks, so the cut falls in the middle of the file
    write_recording(path, iter(frames_for(n)), fmt, bag_compression=compression)
    cut(path if fmt == "ros1" else path / "cut.mcap", 0.6)
    with open_recording(path) as rec:
        frames = list(rec.frames())
        assert not rec.complete
        assert any("truncated" in w for w in rec.warnings)
    # The complete messages of a cut uncompressed chunk are read; a cut compressed chunk is lost.
    assert (0.5 if compression is None else 0.3) * n < len(frames) < 0.65 * n
    assert np.array_equal(frames[-1].rgb, colour(len(frames) - 1))
    code, out, _ = run_info(capsys, str(path))
    assert code == 0 and "truncated" in out


def test_interrupted_ros1_bag_without_index(tmp_path: Path) -> None:
    path = tmp_path / "killed.bag"
    n = 400  # about 2 MB: the first 1 MB chunk reaches the file before the interruption
    with pytest.raises(KeyboardInterrupt), BagWriter(path, "ros1") as bag:
        for f in frames_for(n):
            bag.write(INFO, m.CAMERA_INFO, f.stamp, m.make_camera_info(bag.store, f.stamp,
                                                                        FRAME, INTR))
            bag.write(RGB, m.IMAGE, f.stamp, m.make_image(bag.store, f.stamp, FRAME, f.rgb,
                                                          "rgb8"))
            bag.write(REG, m.IMAGE, f.stamp, m.make_image(bag.store, f.stamp, FRAME,
                                                          m.depth_to_mm(f.depth), "16UC1"))
        raise KeyboardInterrupt
    with open_recording(path) as rec:
        frames = list(rec.frames())
        assert not rec.complete
        assert any("interrupted" in w for w in rec.warnings)
    assert 0.3 * n < len(frames) < n
    assert all(np.array_equal(f.rgb, colour(f.index)) for f in frames)
    # What a killed `rosbag record` leaves is named x.bag.active.
    active = path.rename(tmp_path / "killed.bag.active")
    with open_recording(active) as rec:
        assert len(list(rec.frames())) == len(frames) and not rec.complete


def test_ros2_folder_without_metadata(tmp_path: Path) -> None:
    path = tmp_path / "nometa"
    write_recording(path, iter(frames_for(5)), "sqlite3")
    (path / "metadata.yaml").unlink()
    with open_recording(path) as rec:
        assert len(list(rec.frames())) == 5
        assert any("metadata.yaml" in w for w in rec.warnings)


def test_truncated_sqlite_is_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "cutdb"
    write_recording(path, iter(frames_for(100)), "sqlite3")
    cut(path / "cutdb.db3", 0.6)
    assert_exit2(capsys, str(path), says=("cutdb.db3", "damaged"))


def test_out_of_order_and_duplicate_frames(tmp_path: Path) -> None:
    base = [10.0 + i / 30 for i in range(20)]
    order = [0, 1, 3, 2, 4, 5, 5, 6, 9, 7, 8, 10, 11, 12, 12, 13, 14, 15, 16, 17, 18, 19]
    path = tmp_path / "shuffled.bag"
    write_bag(path, stamps=[base[i] for i in order])
    with open_recording(path) as rec:
        frames = list(rec.frames())
        warnings = " ".join(rec.warnings)
    stamps = [f.stamp for f in frames]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert len(frames) == 20
    assert "reordered" in warnings and "dropped" in warnings
    assert [f.index for f in frames] == list(range(20))


def test_camera_info_of_registered_depth_serves_colour(tmp_path: Path) -> None:
    path = tmp_path / "reginfo.bag"
    write_bag(path, infos=("/camera/depth_registered/camera_info",), n=3)
    with open_recording(path) as rec:
        assert rec.info_topic == "/camera/depth_registered/camera_info"
        assert next(rec.frames()).intrinsics == INTR


def test_a_broken_image_among_good_ones_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "onebad.bag"
    with BagWriter(path, "ros1") as bag:
        s = bag.store
        for f in frames_for(12):
            t = f.stamp
            bag.write(INFO, m.CAMERA_INFO, t, m.make_camera_info(s, t, FRAME, INTR))
            bag.write(RGB, m.IMAGE, t, m.make_image(s, t, FRAME, f.rgb, "rgb8"))
            depth = m.make_image(s, t, FRAME, m.depth_to_mm(f.depth), "16UC1")
            if f.index == 6:
                depth.data = depth.data[:100]  # fewer bytes than the image needs
            bag.write(REG, m.IMAGE, t, depth)
    with open_recording(path) as rec:
        frames = list(rec.frames())
        assert any("1 frames could not be decoded" in w for w in rec.warnings)
    assert [round(f.stamp - 10.0, 4) for f in frames] == [round(i / 30, 4) for i in range(12)
                                                          if i != 6]
