"""Azure Kinect recordings (``k4arecorder`` ``.mkv``), read without the Azure Kinect SDK.

open3d's wheel has ``open3d.io.AzureKinectMKVReader``, but it loads the SDK's ``libk4arecord.so``
at run time and its Python metadata holds no camera calibration; so the Matroska container is
read here. A k4arecorder file holds the tracks ``COLOR`` (MJPG; other colour formats are
refused), ``DEPTH`` (16-bit big-endian millimetres, ``b16g``), ``IR`` and ``IMU``, the device
calibration as the attachment
``calibration.json``, and its modes as tags (``K4A_DEPTH_MODE``, ``K4A_COLOR_MODE``). The
calibration is brought to the recorded modes as the SDK does (a crop and scale of the raw
sensors' normalised intrinsics), and depth is registered into the colour camera with the
depth-to-colour extrinsic.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from omip_py.errors import InputError
from omip_py.estimator import CameraIntrinsics, Frame
from omip_py.io.camera_model import describe_distortion, with_distortion
from omip_py.io.depth_camera import DepthCamera
from omip_py.io.recording import Recording
from omip_py.io.registration import register_depth
from omip_py.io.stream import StampPairer

__all__ = ["MKV_SUFFIXES", "is_mkv", "MkvRecording", "k4a_camera"]

MKV_SUFFIXES = (".mkv", ".mka", ".webm")
_EBML = 0x1A45DFA3
_SEGMENT, _INFO, _TIMECODE_SCALE = 0x18538067, 0x1549A966, 0x2AD7B1
_TRACKS, _TRACK, _TRACK_NUMBER, _CODEC_ID, _CODEC_PRIVATE, _NAME = (
    0x1654AE6B, 0xAE, 0xD7, 0x86, 0x63A2, 0x536E)
_VIDEO, _WIDTH, _HEIGHT = 0xE0, 0xB0, 0xBA
_ATTACHMENTS, _ATTACHED_FILE, _FILE_NAME, _FILE_DATA = 0x1941A469, 0x61A7, 0x466E, 0x465C
_TAGS, _TAG, _SIMPLE_TAG, _TAG_NAME, _TAG_STRING = 0x1254C367, 0x7373, 0x67C8, 0x45A3, 0x4487
_CLUSTER, _CLUSTER_TIME, _SIMPLE_BLOCK, _BLOCK_GROUP, _BLOCK = (
    0x1F43B675, 0xE7, 0xA3, 0xA0, 0xA1)
_MASTERS = {_SEGMENT, _INFO, _TRACKS, _TRACK, _VIDEO, _ATTACHMENTS, _ATTACHED_FILE, _TAGS, _TAG,
            _SIMPLE_TAG, _CLUSTER, _BLOCK_GROUP}

# Depth modes: (calibration image size after binning, crop offset, output size), as the SDK.
_DEPTH_MODES = {
    "NFOV_2X2BINNED": ((512, 512), (96, 90), (320, 288)),
    "NFOV_UNBINNED": ((1024, 1024), (192, 180), (640, 576)),
    "WFOV_2X2BINNED": ((512, 512), (0, 0), (512, 512)),
    "WFOV_UNBINNED": ((1024, 1024), (0, 0), (1024, 1024)),
    "PASSIVE_IR": ((1024, 1024), (0, 0), (1024, 1024)),
}
# Colour resolutions by output height: (calibration image size, crop offset) on the 4:3 sensor.
_COLOUR_MODES = {
    720: ((1280, 960), (0, 120)), 1080: ((1920, 1440), (0, 180)),
    1440: ((2560, 1920), (0, 240)), 1536: ((2048, 1536), (0, 0)),
    2160: ((3840, 2880), (0, 360)), 3072: ((4096, 3072), (0, 0)),
}


def is_mkv(path: Path) -> bool:
    """True for a Matroska file (by its EBML header, whatever its name)."""
    try:
        with path.open("rb") as f:
            return f.read(4) == b"\x1a\x45\xdf\xa3"
    except OSError:
        return False


def _vint(f: BinaryIO, keep_marker: bool) -> tuple[int, int]:
    """An EBML variable-size integer: (value, length); (-1, 0) at the end of the file; value -1
    for the reserved 'unknown size'."""
    first = f.read(1)
    if not first:
        return -1, 0
    b = first[0]
    n, mask = 1, 0x80
    while n <= 8 and not b & mask:
        n += 1
        mask >>= 1
    if n > 8:
        raise ValueError("invalid EBML number")
    rest = f.read(n - 1)
    if len(rest) < n - 1:
        raise EOFError("EBML number cut short")
    value = b if keep_marker else b & (mask - 1)
    for c in rest:
        value = (value << 8) | c
    if not keep_marker and value == (1 << (7 * n)) - 1:
        return -1, n
    return value, n


@dataclass
class _Track:
    number: int
    name: str = ""
    codec: str = ""
    fourcc: str = ""
    width: int = 0
    height: int = 0
    blocks: list[tuple[int, int, int]] = field(default_factory=list)
    """(time in timecode units, file offset of the frame data, size) of every block."""


def _read_mkv(path: Path) -> tuple[dict[int, _Track], dict[str, bytes], dict[str, str], int, bool]:
    """Tracks, attachments, tags, timecode scale (ns) and whether the file was read to its end.

    Raises:
        InputError: not a Matroska file.
    """
    tracks: dict[int, _Track] = {}
    files: dict[str, bytes] = {}
    tags: dict[str, str] = {}
    scale = 1_000_000
    complete = True
    with path.open("rb") as f:
        size = f.seek(0, 2)
        f.seek(0)
        eid, _ = _vint(f, True)
        if eid != _EBML:
            raise InputError(f"{path}: not a Matroska (.mkv) file")
        n, _ = _vint(f, False)
        f.seek(n, 1)
        state: dict[str, Any] = {"track": None, "file": None, "tag": None, "cluster": 0}

        def walk(end: int) -> None:
            nonlocal scale
            while f.tell() < end:
                eid, _ = _vint(f, True)
                if eid < 0:
                    return
                n, _ = _vint(f, False)
                start = f.tell()
                stop = end if n < 0 else min(start + n, size)
                if eid in _MASTERS:
                    if eid == _TRACK:
                        state["track"] = _Track(0)
                    elif eid == _ATTACHED_FILE:
                        state["file"] = {}
                    elif eid == _SIMPLE_TAG:
                        state["tag"] = {}
                    walk(stop)
                    if eid == _TRACK and state["track"].number:
                        tracks[state["track"].number] = state["track"]
                    elif eid == _ATTACHED_FILE and "name" in state["file"]:
                        files[state["file"]["name"]] = state["file"].get("data", b"")
                    elif eid == _SIMPLE_TAG and "name" in state["tag"]:
                        tags[state["tag"]["name"]] = state["tag"].get("value", "")
                    f.seek(stop)
                    continue
                if eid in (_SIMPLE_BLOCK, _BLOCK):
                    track, k = _vint(f, False)
                    (rel,) = struct.unpack(">h", f.read(2))
                    flags = f.read(1)[0]
                    if flags & 0x06:
                        raise InputError(f"{path}: laced Matroska blocks are not supported "
                                         "(k4arecorder does not write them)")
                    if track in tracks:
                        at = start + k + 3
                        tracks[track].blocks.append((state["cluster"] + rel, at, stop - at))
                    f.seek(stop)
                    continue
                data = f.read(stop - start) if n <= (1 << 26) else b""
                if eid == _TIMECODE_SCALE:
                    scale = int.from_bytes(data, "big")
                elif eid == _CLUSTER_TIME:
                    state["cluster"] = int.from_bytes(data, "big")
                elif state["track"] is not None and eid == _TRACK_NUMBER:
                    state["track"].number = int.from_bytes(data, "big")
                elif state["track"] is not None and eid == _NAME:
                    state["track"].name = data.decode(errors="replace")
                elif state["track"] is not None and eid == _CODEC_ID:
                    state["track"].codec = data.decode(errors="replace")
                elif state["track"] is not None and eid == _CODEC_PRIVATE and len(data) >= 20:
                    state["track"].fourcc = data[16:20].decode(errors="replace")
                elif state["track"] is not None and eid == _WIDTH:
                    state["track"].width = int.from_bytes(data, "big")
                elif state["track"] is not None and eid == _HEIGHT:
                    state["track"].height = int.from_bytes(data, "big")
                elif state["file"] is not None and eid == _FILE_NAME:
                    state["file"]["name"] = data.decode(errors="replace")
                elif state["file"] is not None and eid == _FILE_DATA:
                    state["file"]["data"] = data
                elif state["tag"] is not None and eid == _TAG_NAME:
                    state["tag"]["name"] = data.decode(errors="replace")
                elif state["tag"] is not None and eid == _TAG_STRING:
                    state["tag"]["value"] = data.decode(errors="replace")
                f.seek(stop)

        try:
            walk(size)
        except (EOFError, ValueError, struct.error, IndexError):
            complete = False
    return tracks, files, tags, scale, complete


def k4a_camera(calibration: dict[str, Any], purpose: str, width: int, height: int,
               depth_mode: str | None = None) -> tuple[CameraIntrinsics, np.ndarray]:
    """A camera of an Azure Kinect calibration at a recorded mode, and its pose.

    Args:
        calibration: the parsed ``calibration.json``.
        purpose: ``Depth`` or ``PhotoVideo``.
        width, height: the recorded image size.
        depth_mode: the recorded depth mode (``K4A_DEPTH_MODE``) for the depth camera.

    Returns:
        The camera (``rational_polynomial`` distortion), and ``T_camera_depth`` (4, 4): the
        pose of the depth camera in this camera (metres).

    Raises:
        InputError: the camera, its model or its mode is not known.
    """
    cams = [c for c in calibration.get("CalibrationInformation", {}).get("Cameras", [])
            if c.get("Purpose", "").endswith(purpose)]
    if not cams:
        raise InputError(f"calibration.json has no {purpose} camera")
    cam = cams[0]
    model = cam.get("Intrinsics", {}).get("ModelType", "")
    p = cam.get("Intrinsics", {}).get("ModelParameters", [])
    if "BrownConrady" not in model or len(p) < 14:
        raise InputError(f"calibration.json: the {purpose} camera's lens model {model!r} is not "
                         "the Brown-Conrady model of the Azure Kinect")
    cx, cy, fx, fy = p[0], p[1], p[2], p[3]
    if purpose == "Depth":
        if depth_mode not in _DEPTH_MODES:
            raise InputError(f"Azure Kinect depth mode {depth_mode!r} is not supported; known: "
                             f"{', '.join(_DEPTH_MODES)}")
        (bw, bh), (ox, oy), out = _DEPTH_MODES[depth_mode]
        if out != (width, height):
            raise InputError(f"depth mode {depth_mode} gives {out[0]}x{out[1]} images, the "
                             f"recording has {width}x{height}")
    else:
        sw, sh = int(cam.get("SensorWidth", 0)), int(cam.get("SensorHeight", 0))
        if sw * 9 == sh * 16:
            # A 16:9 calibration: first brought to the 4:3 sensor.
            cx, cy, fx, fy = cx, (cy * 2304 + 384) / 3072, fx, fy * 2304 / 3072
        if height not in _COLOUR_MODES:
            raise InputError(f"Azure Kinect colour resolution {width}x{height} is not supported")
        (bw, bh), (ox, oy) = _COLOUR_MODES[height]
    # Normalised parameters (image corner at 0) to the mode's pixels (pixel centres at integers).
    intr = CameraIntrinsics(fx * bw, fy * bh, cx * bw - ox - 0.5, cy * bh - oy - 0.5, width,
                            height)
    k1, k2, k3, k4, k5, k6, _codx, _cody, p2, p1 = p[4:14]
    lens = with_distortion(intr, "rational_polynomial", [k1, k2, p1, p2, k3, k4, k5, k6])
    rt = cam.get("Rt", {})
    T = np.eye(4)
    T[:3, :3] = np.asarray(rt.get("Rotation", np.eye(3).ravel()), dtype=float).reshape(3, 3)
    T[:3, 3] = np.asarray(rt.get("Translation", [0, 0, 0]), dtype=float)
    return lens, T


class MkvRecording(Recording):
    """An Azure Kinect recording (``k4arecorder`` ``.mkv``).

    Args:
        path: the file.
        pair_tolerance: the largest colour/depth stamp difference of a frame (s).

    Raises:
        InputError: not a k4arecorder file, or one whose colour or depth cannot be read here
            (names the track, format or mode).
    """

    format = "azure_kinect"

    def __init__(self, path: Path, pair_tolerance: float = 0.02) -> None:
        super().__init__(path)
        self.pair_tolerance = pair_tolerance
        tracks, files, self.tags, self._scale_ns, complete = _read_mkv(path)
        if not complete:
            self.complete = False
            self._warn(f"{path}: the file is cut short; the readable part is used")
        self._tracks = {t.name: t for t in tracks.values()}
        missing = [n for n in ("COLOR", "DEPTH") if n not in self._tracks]
        if missing:
            raise InputError(f"{path}: a Matroska file without the Azure Kinect track(s) "
                             f"{', '.join(missing)} (tracks: "
                             f"{', '.join(self._tracks) or 'none'}); record colour and depth "
                             "with k4arecorder")
        colour, depth = self._tracks["COLOR"], self._tracks["DEPTH"]
        if colour.fourcc != "MJPG" and colour.codec != "V_MJPEG":
            raise InputError(f"{path}: colour track format {colour.fourcc or colour.codec!r} is "
                             "not supported (MJPG is: k4arecorder's default colour format)")
        if depth.fourcc != "b16g":
            raise InputError(f"{path}: depth track format {depth.fourcc!r} is not the Azure "
                             "Kinect's 16-bit depth (b16g)")
        name = self.tags.get("K4A_CALIBRATION_FILE", "calibration.json")
        if name not in files:
            raise InputError(f"{path}: no calibration attachment {name!r}; the recording's "
                             "cameras are unknown")
        try:
            calibration = json.loads(files[name])
        except ValueError as err:
            raise InputError(f"{path}: the attachment {name!r} is not JSON ({err})") from err
        self.intrinsics, T_colour_depth = k4a_camera(calibration, "PhotoVideo", colour.width,
                                                     colour.height)
        depth_intr, _ = k4a_camera(calibration, "Depth", depth.width, depth.height,
                                   self.tags.get("K4A_DEPTH_MODE"))
        self.depth_camera = DepthCamera(depth_intr, T_colour_depth,
                                        f"{name} (Azure Kinect factory calibration)")
        self.rgb_topic, self.depth_topic, self.info_topic = "COLOR", "DEPTH", name
        if not colour.blocks or not depth.blocks:
            raise InputError(f"{path}: the recording has no "
                             f"{'colour' if not colour.blocks else 'depth'} image")

    def _stamp(self, t: int) -> float:
        return t * self._scale_ns * 1e-9

    def frames(self, start: float | None = None, duration: float | None = None,
               max_frames: int | None = None) -> Iterator[Frame]:
        colour, depth = self._tracks["COLOR"], self._tracks["DEPTH"]
        t0 = self._stamp(min(colour.blocks[0][0], depth.blocks[0][0]))
        begin = t0 + (start or 0.0)
        end = None if duration is None else begin + duration
        events = sorted([(self._stamp(t), 0, at, n) for t, at, n in colour.blocks]
                        + [(self._stamp(t), 1, at, n) for t, at, n in depth.blocks])
        pairer = StampPairer(self.pair_tolerance)
        count = 0
        with self.path.open("rb") as f:
            for i in range(len(events) + 1):
                if i < len(events):
                    stamp, kind, at, n = events[i]
                    if stamp < begin or (end is not None and stamp >= end):
                        continue
                    pairer.push("colour" if kind == 0 else "depth", stamp, (at, n))
                    pairs = pairer.pop()
                else:
                    pairs = pairer.pop(final=True)
                for c_stamp, (c_at, c_n), _, (d_at, d_n) in pairs:
                    yield self._frame(f, count, c_stamp, c_at, c_n, d_at, d_n)
                    count += 1
                    if max_frames is not None and count >= max_frames:
                        return
        for w in pairer.counts.warnings(self.pair_tolerance):
            self._warn(w)

    def _frame(self, f: BinaryIO, index: int, stamp: float, c_at: int, c_n: int, d_at: int,
               d_n: int) -> Frame:
        import cv2

        colour, depth = self._tracks["COLOR"], self._tracks["DEPTH"]
        f.seek(c_at)
        raw = f.read(c_n)
        bgr = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None or bgr.shape[:2] != (colour.height, colour.width):
            raise InputError(f"{self.path}: colour image at {stamp:.3f} s does not decode to "
                             f"{colour.width}x{colour.height}")
        f.seek(d_at)
        data = f.read(d_n)
        need = depth.width * depth.height * 2
        if len(data) < need:
            raise InputError(f"{self.path}: depth image at {stamp:.3f} s is cut short")
        mm = np.frombuffer(data[:need], ">u2").reshape(depth.height, depth.width)
        d = mm.astype(np.float32) * np.float32(1e-3)
        d[mm == 0] = np.nan
        assert self.depth_camera is not None
        reg = register_depth(d, self.depth_camera.intrinsics, self.intrinsics,
                             self.depth_camera.T_colour_depth)
        return Frame(index, stamp, cv2.cvtColor(np.ascontiguousarray(bgr), cv2.COLOR_BGR2RGB),
                     reg, self.intrinsics)

    def describe(self) -> dict[str, Any]:
        tracks = []
        stamps_all = []
        for name, t in self._tracks.items():
            stamps = [self._stamp(b[0]) for b in t.blocks]
            stamps_all.extend(stamps)
            span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
            tracks.append({"name": name, "type": f"{t.codec} {t.fourcc}".strip(),
                           "count": len(t.blocks),
                           "rate_hz": round((len(stamps) - 1) / span, 2) if span > 0 else None,
                           "resolution": [t.width, t.height] if t.width else None,
                           "encoding": t.fourcc or None})
        span = max(stamps_all) - min(stamps_all) if stamps_all else 0.0
        intr = self.intrinsics
        assert intr is not None and self.depth_camera is not None
        return {
            "input": str(self.path), "format": self.format, "complete": self.complete,
            "duration_s": round(span, 3), "topics": tracks,
            "chosen": {"rgb": "COLOR", "depth": "DEPTH", "info": self.info_topic, "tf": []},
            "resolution": [intr.width, intr.height],
            "intrinsics": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
                           "width": intr.width, "height": intr.height},
            "distortion": describe_distortion(intr),
            "depth_registration": self.depth_camera.describe(),
            "streams": [],
            "modes": {k: v for k, v in self.tags.items() if k.endswith("_MODE")},
            "notes": [f"camera: Azure Kinect {self.tags.get('K4A_DEVICE_SERIAL_NUMBER', '')}"
                      .rstrip()],
            "warnings": list(self.warnings),
        }
