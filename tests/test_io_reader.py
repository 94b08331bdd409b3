"""Reader details: TF chains, stamp pairing, encodings on the wire, TUM lists, `omip-py info`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from omip_py.cli import main
from omip_py.errors import InputError
from omip_py.estimator import CameraIntrinsics, Frame
from omip_py.io import messages as m
from omip_py.io import open_recording, write_recording
from omip_py.io.bag_writer import BagWriter
from omip_py.io.stream import StampPairer

INTR = CameraIntrinsics(52.5, 53.0, 15.5, 11.5, 32, 24)
RGB, INFO, REG = "/camera/rgb/image_raw", "/camera/rgb/camera_info", \
    "/camera/depth_registered/image_raw"
OPTICAL = "camera_rgb_optical_frame"


def pose(rotvec: list[float], t: list[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def image_pair(bag: BagWriter, t: float, depth_t: float | None = None, log: float | None = None
               ) -> None:
    s = bag.store
    log = t if log is None else log
    bag.write(INFO, m.CAMERA_INFO, log, m.make_camera_info(s, t, OPTICAL, INTR))
    bag.write(RGB, m.IMAGE, log, m.make_image(s, t, OPTICAL, np.full((24, 32, 3), 7, np.uint8),
                                              "rgb8"))
    bag.write(REG, m.IMAGE, log, m.make_image(s, t if depth_t is None else depth_t, OPTICAL,
                                              np.full((24, 32), 1000, np.uint16), "16UC1"))


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_camera_pose_from_a_tf_chain(tmp_path: Path, fmt: str) -> None:
    """world -> base (static) -> camera_link (moving, 100 Hz, off the image stamps) ->
    optical (static): the frame's pose is the chain, interpolated at the image stamp."""
    T_world_base = pose([0, 0, 0.5], [1.0, 2.0, 0.0])
    T_link_optical = pose([-np.pi / 2, 0, -np.pi / 2], [0.0, 0.0, 0.0])

    def T_base_link(t: float) -> np.ndarray:
        return pose([0, 0.2 * t, 0], [0.1 * t, 0.0, 1.0])

    path = tmp_path / ("tf.bag" if fmt == "ros1" else "tf")
    with BagWriter(path, fmt) as bag:
        s = bag.store
        bag.write("/tf_static", m.TF, 0.0, m.make_tf(s, 0.0, "world", "base", T_world_base))
        bag.write("/tf_static", m.TF, 0.0, m.make_tf(s, 0.0, "camera_link", OPTICAL,
                                                     T_link_optical))
        for k in range(100):
            t_tf = 0.005 + k * 0.01
            bag.write("/tf", m.TF, t_tf, m.make_tf(s, t_tf, "base", "camera_link",
                                                   T_base_link(t_tf)))
            if k % 3 == 0 and 0 < k <= 90:
                image_pair(bag, 0.01 * k + 0.001)
    with open_recording(path) as rec:
        frames = list(rec.frames())
        later = list(rec.frames(start=0.5))  # seeks past the static transforms
    assert len(frames) == 30
    assert len(later) == 14 and later[0].stamp > 0.5
    for f in frames + later:
        want = T_world_base @ T_base_link(f.stamp) @ T_link_optical
        np.testing.assert_allclose(f.T_world_camera, want, atol=2e-5)


def test_depth_is_paired_by_nearest_stamp_within_tolerance(tmp_path: Path) -> None:
    path = tmp_path / "offset.bag"
    with BagWriter(path, "ros1") as bag:
        for k in range(20):
            t = 1.0 + k / 30
            # Depth 3 ms after colour for the first 10 frames, then 10 ms (too far).
            image_pair(bag, t, depth_t=t + (0.003 if k < 10 else 0.010))
    with open_recording(path, pair_tolerance=0.005) as rec:
        frames = list(rec.frames())
        warnings = " ".join(rec.warnings)
    assert [round(f.stamp, 6) for f in frames] == [round(1.0 + k / 30, 6) for k in range(10)]
    assert "10 colour images had no depth image within 5 ms" in warnings


def test_pairer_recovers_shuffled_streams() -> None:
    rng = np.random.default_rng(7)
    stamps = np.arange(200) / 30.0
    jitter = rng.uniform(-0.004, 0.004, 200)
    events = [(s + rng.uniform(0, 0.1), "colour", s) for s in stamps]
    events += [(s + rng.uniform(0, 0.1), "depth", s + j) for s, j in zip(stamps, jitter,
                                                                         strict=True)]
    pairer = StampPairer(tolerance=0.01)
    pairs = []
    for _, stream, stamp in sorted(events):
        pairer.push(stream, stamp, stamp)
        pairs += pairer.pop()
    pairs += pairer.pop(final=True)
    assert len(pairs) == 200
    for c_stamp, _, d_stamp, _ in pairs:
        assert abs(c_stamp - d_stamp) < 0.005
    assert [p[0] for p in pairs] == sorted(p[0] for p in pairs)


def test_camera_info_in_ros1_and_ros2_spelling() -> None:
    ros1 = m.make_camera_info(m.typestore_for(True), 1.0, OPTICAL, INTR)
    ros2 = m.make_camera_info(m.typestore_for(False), 1.0, OPTICAL, INTR)
    assert hasattr(ros1, "K") and not hasattr(ros1, "k")
    assert hasattr(ros2, "k") and not hasattr(ros2, "K")
    np.testing.assert_array_equal(m.camera_info_matrix(ros1), INTR.K)
    np.testing.assert_array_equal(m.camera_info_matrix(ros2), INTR.K)


def test_wire_details_of_raw_images() -> None:
    store = m.typestore_for(False)
    mm = np.array([[0, 1000], [2500, 65535]], np.uint16)
    big = m.make_image(store, 0.0, "f", mm.byteswap(), "16UC1")
    big.is_bigendian = 1
    np.testing.assert_allclose(m.decode_depth(m.IMAGE, big, "/d"),
                               [[np.nan, 1.0], [2.5, 65.535]], rtol=1e-6)
    metres = np.array([[0.0, np.nan], [np.inf, 1.25]], np.float32)
    np.testing.assert_array_equal(
        m.decode_depth(m.IMAGE, m.make_image(store, 0.0, "f", metres, "32FC1"), "/d"),
        np.array([[np.nan, np.nan], [np.nan, 1.25]], np.float32))
    # Rows padded to 8 bytes: the padding is not pixels.
    rgb = np.arange(2 * 2 * 3, dtype=np.uint8).reshape(2, 2, 3)
    padded = np.zeros((2, 8), np.uint8)
    padded[:, :6] = rgb.reshape(2, 6)
    msg = m.make_image(store, 0.0, "f", padded, "rgb8")
    msg.width = 2
    np.testing.assert_array_equal(m.decode_colour(m.IMAGE, msg, "/c"), rgb)


def test_unsupported_compressed_depth_is_refused() -> None:
    store = m.typestore_for(False)
    msg = store.types[m.COMPRESSED](header=m.make_image(store, 0.0, "f", np.zeros((1, 1),
                                                                                    np.uint8),
                                                        "mono8").header,
                                    format="16UC1; compressedDepth rvl",
                                    data=np.arange(40, dtype=np.uint8))
    with pytest.raises(InputError, match="rvl"):
        m.decode_depth(m.COMPRESSED, msg, "/camera/depth/image_raw/compressedDepth")


def test_two_colour_cameras_are_ambiguous(tmp_path: Path) -> None:
    path = tmp_path / "twocams.bag"
    with BagWriter(path, "ros1") as bag:
        s = bag.store
        for k in range(3):
            t = 1.0 + k / 30
            for cam in ("/cam_a", "/cam_b"):
                bag.write(f"{cam}/color/image_raw", m.IMAGE, t, m.make_image(
                    s, t, OPTICAL, np.zeros((24, 32, 3), np.uint8), "rgb8"))
            bag.write(REG, m.IMAGE, t, m.make_image(s, t, OPTICAL,
                                                     np.ones((24, 32), np.uint16), "16UC1"))
    with pytest.raises(InputError, match="--rgb-topic") as err:
        open_recording(path)
    assert "/cam_a/color/image_raw" in str(err.value) and "/cam_b/color/image_raw" in str(
        err.value)


def tum_frames(n: int) -> list[Frame]:
    return [Frame(i, 50.0 + i / 30, np.full((24, 32, 3), i, np.uint8),
                  np.full((24, 32), 1.0 + i * 0.01, np.float32), INTR,
                  pose([0, 0.01 * i, 0], [0.02 * i, 0, 0])) for i in range(n)]


def test_tum_lists_out_of_order_duplicated_and_cut(tmp_path: Path) -> None:
    path = tmp_path / "tum"
    write_recording(path, iter(tum_frames(10)), "tum")
    (path / "associations.txt").unlink()
    lines = (path / "rgb.txt").read_text().splitlines()
    head, body = lines[:2], lines[2:]
    body[3], body[4] = body[4], body[3]
    body.insert(6, body[6])
    (path / "rgb.txt").write_text("\n".join(head + body) + "\n")
    (path / "rgb" / body[-1].split()[1].split("/")[1]).unlink()  # the last image is lost
    with open_recording(path) as rec:
        frames = list(rec.frames())
        warnings = " ".join(rec.warnings)
        assert not rec.complete
    assert [f.rgb[0, 0, 0] for f in frames] == list(range(9))
    assert "reordered" in warnings and "dropped" in warnings and "unreadable" in warnings


def test_tum_ground_truth_is_interpolated(tmp_path: Path) -> None:
    path = tmp_path / "tum"
    frames = tum_frames(6)
    write_recording(path, iter(frames), "tum", tf=True)
    # Keep every other pose: the frames between are interpolated.
    lines = (path / "groundtruth.txt").read_text().splitlines()
    (path / "groundtruth.txt").write_text("\n".join([lines[0], *lines[1::2]]) + "\n")
    with open_recording(path) as rec:
        read = list(rec.frames())
    for a, b in zip(frames[:-1], read[:-1], strict=True):
        np.testing.assert_allclose(b.T_world_camera, a.T_world_camera, atol=1e-6)


def test_info_prints_topics_and_choice(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    path = tmp_path / "rec"
    write_recording(path, iter(tum_frames(30)), "mcap", compressed=True, tf=True)
    assert main(["info", str(path), "--json"]) == 0
    desc = json.loads(capsys.readouterr().out)
    assert desc["chosen"] == {"rgb": RGB + "/compressed", "depth": REG + "/compressedDepth",
                              "info": INFO, "tf": ["/tf"]}
    assert desc["resolution"] == [32, 24]
    rows = {t["name"]: t for t in desc["topics"]}
    assert rows[RGB + "/compressed"]["count"] == 30
    assert rows[RGB + "/compressed"]["rate_hz"] == pytest.approx(30.0, rel=0.01)
    assert rows[REG + "/compressedDepth"]["encoding"] == "compressedDepth"
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "run would read" in text and "32x24" in text and "30.00 Hz" in text


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.15), st.floats(0.0, 0.2))
def test_pairer_properties(seed: int, max_delay: float, dup_rate: float) -> None:
    """Messages delayed by up to ``max_delay`` seconds (so arriving out of stamp order) and
    some repeated: every colour image is paired once with its own depth image, in order."""
    rng = np.random.default_rng(seed)
    n = 60
    events = []
    for k in range(n):
        stamp = k / 30.0
        for stream, s in (("colour", stamp), ("depth", stamp + 0.002)):
            copies = 2 if rng.random() < dup_rate else 1
            events += [(stamp + rng.uniform(0, max_delay), stream, s) for _ in range(copies)]
    pairer = StampPairer(tolerance=0.01, reorder=int(np.ceil(max_delay * 30)) + 1)
    pairs = []
    for _, stream, stamp in sorted(events):
        pairer.push(stream, stamp, stamp)
        pairs += pairer.pop()
    pairs += pairer.pop(final=True)
    assert [p[0] for p in pairs] == sorted(set(p[0] for p in pairs))
    assert all(abs(d - c - 0.002) < 1e-9 for c, _, d, _ in pairs)
    assert len(pairs) == n
    assert sum(pairer.counts.late.values()) == 0
