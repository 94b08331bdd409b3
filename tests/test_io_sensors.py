"""Recordings as sensors make them: the RealSense SDK's bag layout (a real D435 file and small
generated ones), depth from a camera of its own registered into the colour camera, an Azure
Kinect .mkv, and ``info`` on recordings ``run`` cannot choose topics in."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from omip_py.cli import main
from omip_py.estimator import CameraIntrinsics
from omip_py.io import open_recording
from omip_py.io.registration import register_depth
from omip_py.io.sensor_writer import write_two_camera_recording
from omip_py.synth import SynthOptions
from omip_py.synth.sensor import render_two_cameras

DATA = Path(__file__).resolve().parents[1] / "data" / "sensor_samples"
D435 = DATA / "realsense_d435" / "single_depth_color_640x480.bag"
KINECT = DATA / "azure_kinect" / "recording.mkv"
DEPTH = "/device_0/sensor_0/Depth_0"
COLOUR = "/device_0/sensor_1/Color_0"


def pose(rotvec_deg: list[float], t: list[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    T[:3, 3] = t
    return T


T_COLOUR_DEPTH = pose([0.5, -1.0, 0.8], [-0.025, 0.002, 0.004])


# -- the real D435 recording ---------------------------------------------------------------------
def test_info_names_the_realsense_streams(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(D435), "--json"]) == 0
    desc = json.loads(capsys.readouterr().out)
    assert desc["format"] == "realsense"
    streams = {s["stream"]: s for s in desc["streams"]}
    assert streams["Depth_0"]["used_as"] == "depth" and streams["Depth_0"]["fps"] == 6
    assert streams["Color_0"]["used_as"] == "colour"
    assert desc["chosen"]["info"] == f"{COLOUR}/info/camera_info"
    reg = desc["depth_registration"]
    # The extrinsic between the two cameras is the D435's 14 mm baseline to its colour camera.
    assert np.linalg.norm(reg["translation_m"]) == pytest.approx(0.0143, abs=5e-4)
    assert reg["intrinsics"]["fx"] == pytest.approx(390.43, abs=0.01)
    assert main(["info", str(D435)]) == 0
    text = capsys.readouterr().out
    for want in ("Depth_0", "Color_0", "registration", "depth units: 0.001", "distortion: none"):
        assert want in text, text


def _hand_registered_points(path: Path) -> np.ndarray:
    """The depth image of the recording projected into the colour camera by hand, straight from
    the bag's messages: (N, 3) colour pixel u, v and depth z."""
    from rosbags.highlevel import AnyReader

    msgs: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic.endswith(("camera_info", "tf/0", "image/data", "Units/value")):
                msgs.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))

    def transform(msg) -> np.ndarray:
        q, p = msg.rotation, msg.translation
        return pose(list(np.degrees(Rotation.from_quat([q.x, q.y, q.z, q.w]).as_rotvec())),
                    [p.x, p.y, p.z])

    # Each stream's tf/0 is its pose in the reference (depth) stream.
    T = np.linalg.inv(transform(msgs[f"{COLOUR}/tf/0"][0])) @ transform(msgs[f"{DEPTH}/tf/0"][0])
    Kd = msgs[f"{DEPTH}/info/camera_info"][0].K.reshape(3, 3)
    Kc = msgs[f"{COLOUR}/info/camera_info"][0].K.reshape(3, 3)
    units = msgs["/device_0/sensor_0/option/Depth Units/value"][0].data

    def stamp(msg) -> float:
        return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    t_colour = stamp(msgs[f"{COLOUR}/image/data"][0])
    depth_msg = min(msgs[f"{DEPTH}/image/data"], key=lambda m: abs(stamp(m) - t_colour))
    d = np.frombuffer(bytes(depth_msg.data), np.uint16).reshape(depth_msg.height,
                                                                depth_msg.width) * units
    v, u = np.nonzero(d > 0)
    z = d[v, u]
    p = np.stack([(u - Kd[0, 2]) / Kd[0, 0] * z, (v - Kd[1, 2]) / Kd[1, 1] * z, z], 1)
    p = p @ T[:3, :3].T + T[:3, 3]
    return np.stack([Kc[0, 0] * p[:, 0] / p[:, 2] + Kc[0, 2],
                     Kc[1, 1] * p[:, 1] / p[:, 2] + Kc[1, 2], p[:, 2]], axis=1), d


def test_run_on_the_d435_uses_the_registered_depth(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["run", str(D435), "--out", str(out), "--quiet"]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["frames_processed"] == 1 and result["complete"]
    rows = list(csv.DictReader((out / "features.csv").open()))
    assert len(rows) >= 100
    hand, raw_depth = _hand_registered_points(D435)
    err, raw_err = [], []
    for row in rows:
        u, v, z = float(row["u"]), float(row["v"]), float(row["z"])
        near = hand[np.hypot(hand[:, 0] - u, hand[:, 1] - v) < 2.0, 2]
        assert near.size, (u, v)
        front = np.sort(near)[: max(1, near.size // 2)]  # the visible surface, not what it hides
        err.append(abs(z - np.median(front)) / z)
        raw = raw_depth[int(round(v)), int(round(u))]
        if raw > 0:
            raw_err.append(abs(z - raw))
    err = np.asarray(err)
    assert np.median(err) < 0.003 and np.mean(err < 0.01) > 0.95, np.percentile(err, [50, 95])
    # The unaligned depth image at the same pixel is far off: the depth did go through
    # registration.
    assert np.median(raw_err) > 0.03


def test_info_on_the_azure_kinect_recording(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(KINECT), "--json"]) == 0
    desc = json.loads(capsys.readouterr().out)
    assert desc["format"] == "azure_kinect"
    assert {t["name"]: t["resolution"] for t in desc["topics"] if t["resolution"]} == {
        "COLOR": [1280, 720], "DEPTH": [640, 576], "IR": [640, 576]}
    assert desc["chosen"]["rgb"] == "COLOR" and desc["chosen"]["depth"] == "DEPTH"
    assert desc["modes"]["K4A_DEPTH_MODE"] == "NFOV_UNBINNED"
    assert desc["distortion"].startswith("rational_polynomial")
    # The colour camera sits 32 mm beside the depth camera, tilted by about 5 degrees.
    reg = desc["depth_registration"]
    assert np.linalg.norm(reg["translation_m"]) == pytest.approx(0.0323, abs=5e-4)
    assert reg["rotation_deg"] == pytest.approx(4.94, abs=0.05)


def _k4a_hand_registered_points(calibration: dict) -> np.ndarray:
    """The recording's depth image projected into its colour image with OpenCV's own lens
    functions, straight from calibration.json and the Matroska blocks: (N, 3) u, v, z."""
    import cv2

    from omip_py.io.mkv import _read_mkv

    tracks, _, _, _, _ = _read_mkv(KINECT)
    depth = next(t for t in tracks.values() if t.name == "DEPTH")
    _, at, n = depth.blocks[0]
    with KINECT.open("rb") as f:
        f.seek(at)
        mm = np.frombuffer(f.read(n)[: 640 * 576 * 2], ">u2").reshape(576, 640)
    cams = {c["Purpose"]: c for c in calibration["CalibrationInformation"]["Cameras"]}

    def camera(c: dict, scale: tuple[float, float], offset: tuple[float, float]):
        p = c["Intrinsics"]["ModelParameters"]
        K = np.array([[p[2] * scale[0], 0, p[0] * scale[0] - offset[0] - 0.5],
                      [0, p[3] * scale[1], p[1] * scale[1] - offset[1] - 0.5], [0, 0, 1]])
        D = np.array([p[4], p[5], p[13], p[12], p[6], p[7], p[8], p[9]])
        return K, D

    # NFOV unbinned: the 1024x1024 calibration cropped by (192, 180); 720p: the 4:3 colour
    # calibration scaled to 1280x960 and cropped by 120 rows.
    Kd, Dd = camera(cams["CALIBRATION_CameraPurposeDepth"], (1024, 1024), (192, 180))
    colour = cams["CALIBRATION_CameraPurposePhotoVideo"]
    Kc, Dc = camera(colour, (1280, 960), (0, 120))
    v, u = np.nonzero(mm > 0)
    z = mm[v, u] / 1000.0
    rays = cv2.undistortPoints(np.stack([u, v], 1).astype(np.float64).reshape(-1, 1, 2), Kd, Dd,
                               criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20,
                                         1e-10)).reshape(-1, 2)
    p = np.column_stack([rays * z[:, None], z])
    R = np.array(colour["Rt"]["Rotation"]).reshape(3, 3)
    t = np.array(colour["Rt"]["Translation"])
    uv, _ = cv2.projectPoints(p, cv2.Rodrigues(R)[0], t, Kc, Dc)
    return np.column_stack([uv.reshape(-1, 2), p @ R[2] + t[2]])


def test_run_on_the_azure_kinect_recording_uses_its_registered_depth(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["run", str(KINECT), "--out", str(out), "--quiet"]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["frames_processed"] == 1 and result["complete"]
    rows = list(csv.DictReader((out / "features.csv").open()))
    assert len(rows) >= 50
    calibration = json.loads((KINECT.parent / "calibration.json").read_text())
    hand = _k4a_hand_registered_points(calibration)
    err = []
    for row in rows:
        u, v, z = float(row["u"]), float(row["v"]), float(row["z"])
        near = hand[np.hypot(hand[:, 0] - u, hand[:, 1] - v) < 2.0, 2]
        if near.size:
            front = np.sort(near)[: max(1, near.size // 2)]
            err.append(abs(z - np.median(front)) / z)
    assert len(err) > 0.9 * len(rows)
    err = np.asarray(err)
    assert np.median(err) < 0.005 and np.mean(err < 0.02) > 0.9, np.percentile(err, [50, 90])


def test_a_matroska_file_without_kinect_tracks_exits_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = KINECT.read_bytes()
    # Rename the tracks: a Matroska video that is no Azure Kinect recording.
    path = tmp_path / "video.mkv"
    path.write_bytes(data.replace(b"COLOR", b"VIDEO").replace(b"DEPTH", b"AUDIO"))
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "COLOR" in err and "DEPTH" in err and "k4arecorder" in err


# -- generated recordings with a separate depth camera --------------------------------------------
@pytest.fixture(scope="module")
def two_cameras() -> list:
    options = SynthOptions(frames=2, seed=3, noise="none", width=320, height=240, fx=262.5,
                           fy=262.5)
    # The depth camera sees less than the colour camera from top to bottom.
    return list(render_two_cameras("drawer", options, (256, 144), 190.0, T_COLOUR_DEPTH))


@pytest.mark.parametrize("layout", ["realsense", "ros"])
def test_registered_depth_matches_the_rendered_registered_depth(
        tmp_path: Path, two_cameras: list, layout: str) -> None:
    path = tmp_path / f"{layout}.bag"
    write_two_camera_recording(path, [c for c, _, _ in two_cameras],
                               [d for _, d, _ in two_cameras], T_COLOUR_DEPTH, layout=layout)
    with open_recording(path) as rec:
        assert rec.depth_camera is not None
        np.testing.assert_allclose(rec.depth_camera.T_colour_depth, T_COLOUR_DEPTH, atol=1e-6)
        frames = list(rec.frames())
        # /tf_static holds only the depth camera's pose in the colour camera: no camera motion
        # is missing from it.
        assert not any("TF is present" in w for w in rec.warnings), rec.warnings
    assert len(frames) == 2
    want, got = two_cameras[1][0].depth, frames[1].depth
    # Colour pixels the depth camera sees: their rendered point projects inside its image.
    v, u = np.nonzero(np.isfinite(want))
    colour = two_cameras[1][0].intrinsics
    p = colour.backproject(np.stack([u, v], 1), want[v, u])
    T_depth_colour = np.linalg.inv(T_COLOUR_DEPTH)
    depth_camera = two_cameras[1][1].intrinsics
    q = depth_camera.project(p @ T_depth_colour[:3, :3].T + T_depth_colour[:3, 3])
    w, h = depth_camera.width, depth_camera.height
    seen = (q[:, 0] > 1) & (q[:, 0] < w - 2) & (q[:, 1] > 1) & (q[:, 1] < h - 2)
    unseen = (q[:, 0] < -2) | (q[:, 0] > w + 1) | (q[:, 1] < -2) | (q[:, 1] > h + 1)
    assert unseen.sum() > 1000
    both = np.isfinite(got[v, u])
    assert np.mean(both[seen]) > 0.95  # holes: occlusion shadows only
    assert not both[unseen].any()  # nothing invented outside the depth camera's view
    err = np.abs(got[v, u] - want[v, u])[both]
    # Millimetre quantisation of the written depth and the footprint of a depth pixel on a
    # slanted surface, nothing more.
    assert np.median(err) < 0.002 and np.percentile(err, 99) < 0.01, np.percentile(err, [50, 99])


def test_registration_keeps_the_nearest_surface() -> None:
    """A near plate in front of a far wall, seen from a camera 5 cm to the side: where both land
    on one colour pixel the plate wins, and the wall the plate hides from the depth camera is
    a hole, not wall depth from behind the plate."""
    cam = CameraIntrinsics(200.0, 200.0, 99.5, 79.5, 200, 160)
    depth = np.full((160, 200), 2.0, np.float32)
    depth[60:100, 80:120] = 1.0
    T = pose([0, 0, 0], [0.05, 0.0, 0.0])
    reg = register_depth(depth, cam, cam, T)
    # The plate shifts by f * b / z = 10 px (to columns 90-129), the wall by 5 px: on the
    # plate's right the wall that slid under it is hidden, on its left columns 85-89 show wall
    # that the plate hides from the depth camera.
    assert np.all(reg[70:90, 90:130] == pytest.approx(1.0))
    assert np.all(reg[70:90, 130:140] == pytest.approx(2.0))
    assert np.all(reg[70:90, 60:85] == pytest.approx(2.0))
    assert np.isnan(reg[70:90, 85:90]).all()
    np.testing.assert_array_equal(register_depth(depth, cam, cam, np.eye(4)), depth)


def test_unregistered_depth_without_extrinsic_exits_2(
        tmp_path: Path, two_cameras: list, capsys: pytest.CaptureFixture[str]) -> None:
    from omip_py.io import messages as m
    from omip_py.io.bag_writer import BagWriter

    path = tmp_path / "notf.bag"
    with BagWriter(path, "ros1") as bag:
        s = bag.store
        for colour, depth, _ in two_cameras:
            t = colour.stamp
            bag.write("/camera/rgb/camera_info", m.CAMERA_INFO, t,
                      m.make_camera_info(s, t, "rgb", colour.intrinsics))
            bag.write("/camera/rgb/image_raw", m.IMAGE, t,
                      m.make_image(s, t, "rgb", colour.rgb, "rgb8"))
            bag.write("/camera/depth/camera_info", m.CAMERA_INFO, t,
                      m.make_camera_info(s, t, "depth", depth.intrinsics))
            bag.write("/camera/depth/image_raw", m.IMAGE, t,
                      m.make_image(s, t, "depth", m.depth_to_mm(depth.depth), "16UC1"))
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    for want in ("not registered", "no TF", "'depth'", "'rgb'", "--depth-topic"):
        assert want in err, err


def test_info_lists_the_topics_when_run_cannot_choose(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from omip_py.io import messages as m
    from omip_py.io.bag_writer import BagWriter

    path = tmp_path / "two_depths.bag"
    intr = CameraIntrinsics(50.0, 50.0, 15.5, 11.5, 32, 24)
    with BagWriter(path, "ros1") as bag:
        s = bag.store
        for k in range(3):
            t = 1.0 + k / 30
            bag.write("/cam/rgb/image_raw", m.IMAGE, t,
                      m.make_image(s, t, "c", np.zeros((24, 32, 3), np.uint8), "rgb8"))
            bag.write("/cam/rgb/camera_info", m.CAMERA_INFO, t, m.make_camera_info(s, t, "c",
                                                                                   intr))
            for ns in ("/left_depth", "/right_depth"):
                bag.write(f"{ns}/depth/image_raw", m.IMAGE, t,
                          m.make_image(s, t, "d", np.full((24, 32), 900, np.uint16), "16UC1"))
    assert main(["info", str(path)]) == 2
    out = capsys.readouterr()
    for topic in ("/cam/rgb/image_raw", "/left_depth/depth/image_raw",
                  "/right_depth/depth/image_raw", "/cam/rgb/camera_info"):
        assert topic in out.out
    assert "run cannot choose" in out.out and "--depth-topic" in out.err
    assert main(["info", str(path), "--json"]) == 2
    listing = json.loads(capsys.readouterr().out)
    assert {t["name"] for t in listing["topics"]} >= {"/left_depth/depth/image_raw",
                                                      "/right_depth/depth/image_raw"}
