"""Live RGB-D cameras: an Intel RealSense through ``pyrealsense2`` (the optional extra
``omip-py[live]``) or, without it, through open3d's ``RealSenseSensor``.

Each camera is a ``Sensor``: ``start``, then ``read`` frames (depth aligned to colour by the
SDK, metres, NaN invalid) until ``stop``. ``open_sensor`` finds one; without a camera or a
library it raises an ``InputError`` that names what is missing.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

import numpy as np

from omip_py.errors import InputError
from omip_py.estimator import CameraIntrinsics, Frame

__all__ = ["Sensor", "RecordingSensor", "open_sensor", "WIDTH", "HEIGHT", "FPS"]

WIDTH, HEIGHT, FPS = 640, 480, 30
"""The streams asked of a live camera."""


class Sensor(Protocol):
    """A live RGB-D camera."""

    name: str

    def start(self) -> None:
        """Start streaming."""

    def read(self) -> Frame | None:
        """The next frame (blocking), None when the stream has ended."""

    def stop(self) -> None:
        """Stop streaming and release the camera."""


class RecordingSensor:
    """A recording played as if it were a camera (for tests and demos).

    Args:
        recording: an open ``omip_py.io.Recording``.
        realtime: wait between frames as long as their stamps say.
    """

    def __init__(self, recording: Any, realtime: bool = False) -> None:
        self.name = f"recording {recording.path}"
        self.recording = recording
        self.realtime = realtime
        self._frames: Any = None
        self._last: float | None = None
        self.started = self.stopped = False

    def start(self) -> None:
        self._frames = iter(self.recording.frames())
        self.started = True

    def read(self) -> Frame | None:
        frame = next(self._frames, None)
        if frame is not None and self.realtime and self._last is not None:
            time.sleep(max(0.0, min(frame.stamp - self._last, 1.0)))
        if frame is not None:
            self._last = frame.stamp
        return frame

    def stop(self) -> None:
        self.stopped = True


class _Pyrealsense2Sensor:
    """A RealSense camera through the SDK's Python wrapper (depth aligned to colour by it)."""

    def __init__(self, rs2: Any, device: str | None) -> None:
        self._rs2 = rs2
        self._device = device
        self.name = f"RealSense {device or '(first found)'} via pyrealsense2"
        self._pipe: Any = None
        self._index = 0

    def start(self) -> None:
        from omip_py.io.camera_model import with_distortion

        rs2 = self._rs2
        cfg = rs2.config()
        if self._device:
            cfg.enable_device(self._device)
        cfg.enable_stream(rs2.stream.depth, WIDTH, HEIGHT, rs2.format.z16, FPS)
        cfg.enable_stream(rs2.stream.color, WIDTH, HEIGHT, rs2.format.rgb8, FPS)
        self._pipe = rs2.pipeline()
        try:
            profile = self._pipe.start(cfg)
        except RuntimeError as err:
            raise InputError(f"RealSense camera {self._device or ''}: {err}".strip()) from err
        self._align = rs2.align(rs2.stream.color)
        self._scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        i = profile.get_stream(rs2.stream.color).as_video_stream_profile().get_intrinsics()
        intr = CameraIntrinsics(i.fx, i.fy, i.ppx, i.ppy, i.width, i.height)
        coeffs = list(i.coeffs)
        self.intrinsics = (with_distortion(intr, "plumb_bob", coeffs[:5])
                           if "brown" in str(i.model).lower() and "inverse" not in
                           str(i.model).lower() else intr)

    def read(self) -> Frame | None:
        frames = self._align.process(self._pipe.wait_for_frames())
        colour, depth = frames.get_color_frame(), frames.get_depth_frame()
        if not colour or not depth:
            return None
        d = np.asanyarray(depth.get_data()).astype(np.float32) * np.float32(self._scale)
        d[d <= 0] = np.nan
        frame = Frame(self._index, frames.get_timestamp() * 1e-3,
                      np.asanyarray(colour.get_data()).copy(), d, self.intrinsics)
        self._index += 1
        return frame

    def stop(self) -> None:
        if self._pipe is not None:
            self._pipe.stop()


class _Open3dSensor:
    """A RealSense camera through open3d's ``t.io.RealSenseSensor`` (depth aligned to colour)."""

    def __init__(self, o3d: Any, device: str | None) -> None:
        self._o3d = o3d
        self._device = device
        self.name = f"RealSense {device or '(first found)'} via open3d"
        self._sensor: Any = None
        self._index = 0

    def start(self) -> None:
        o3d = self._o3d
        config = {"color_format": "RS2_FORMAT_RGB8", "depth_format": "RS2_FORMAT_Z16",
                  "color_resolution": f"{WIDTH},{HEIGHT}", "depth_resolution": f"{WIDTH},{HEIGHT}",
                  "fps": str(FPS)}
        if self._device:
            config["serial"] = self._device
        self._sensor = o3d.t.io.RealSenseSensor()
        if not self._sensor.init_sensor(o3d.t.io.RealSenseSensorConfig(config), 0, ""):
            raise InputError(f"RealSense camera {self._device or ''}: open3d could not open it")
        self._sensor.start_capture(False)
        meta = self._sensor.get_metadata()
        K = np.asarray(meta.intrinsics.intrinsic_matrix)
        self.intrinsics = CameraIntrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], meta.width,
                                           meta.height)
        self._scale = float(meta.depth_scale)

    def read(self) -> Frame | None:
        rgbd = self._sensor.capture_frame(True, True)
        rgb = np.asarray(rgbd.color.to_legacy()).copy()
        depth = np.asarray(rgbd.depth.to_legacy()).astype(np.float32) / np.float32(self._scale)
        if rgb.size == 0:
            return None
        depth[depth <= 0] = np.nan
        frame = Frame(self._index, self._sensor.get_timestamp() * 1e-6, rgb, depth,
                      self.intrinsics)
        self._index += 1
        return frame

    def stop(self) -> None:
        if self._sensor is not None:
            self._sensor.stop_capture()


def open_sensor(device: str | None = None) -> Sensor:
    """The live camera to use: pyrealsense2 when installed, else open3d's RealSense support.

    Args:
        device: a RealSense serial number; None for the first camera found.

    Raises:
        InputError: no camera connected (or not the one asked for), or no library to reach one;
            the message names what is missing.
    """
    try:
        import pyrealsense2 as rs2
    except ImportError:
        rs2 = None
    if rs2 is not None:
        serials = [d.get_info(rs2.camera_info.serial_number) for d in rs2.context().devices]
        if serials and (device is None or device in serials):
            return _Pyrealsense2Sensor(rs2, device)
        raise InputError(_no_camera(device, serials, "pyrealsense2"))
    try:
        import open3d as o3d
    except ImportError:
        o3d = None
    if o3d is None or not hasattr(getattr(o3d, "t", None), "io") or not hasattr(
            o3d.t.io, "RealSenseSensor"):
        raise InputError("omip-py live needs pyrealsense2 (pip install 'omip-py[live]') or an "
                         "open3d build with RealSense support; neither is installed")
    devices = o3d.t.io.RealSenseSensor.enumerate_devices()
    serials = [str(getattr(d, "serial", "")) for d in devices]
    if serials and (device is None or device in serials):
        return _Open3dSensor(o3d, device)
    raise InputError(_no_camera(device, serials, "open3d's RealSenseSensor (pyrealsense2 is not "
                                                  "installed: pip install 'omip-py[live]')"))


def _no_camera(device: str | None, serials: list[str], via: str) -> str:
    if device and serials:
        return (f"no RealSense camera with serial {device!r}; connected: {', '.join(serials)} "
                f"(looked with {via})")
    return (f"no RealSense camera is connected (looked with {via}); connect one, or run on a "
            "recording with omip-py run INPUT")
