"""Writing recordings whose depth comes from a camera of its own, as sensors record them.

Two layouts:

- ``realsense``: the RealSense SDK's ROS1 bag (see ``omip_py.io.realsense``): ``/file_version``,
  per stream ``info`` (StreamInfo), ``info/camera_info`` and ``tf/0``, the depth units option, and
  ``image/data`` (depth ``mono16`` in depth units, colour ``rgb8``); the depth sensor is the
  reference stream.
- ``ros``: a ROS driver's unregistered topics (ROS1 bag, or a ROS2 bag with ``fmt``):
  ``/camera/rgb/image_raw`` and ``/camera/rgb/camera_info`` in ``camera_rgb_optical_frame``,
  ``/camera/depth/image_raw`` (``16UC1``) and ``/camera/depth/camera_info`` in
  ``camera_depth_optical_frame``, and the pose between the two frames on ``/tf_static``.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from omip_py.estimator import Frame
from omip_py.io import messages as m
from omip_py.io.bag_writer import BagWriter

__all__ = ["LAYOUTS", "write_two_camera_recording", "STREAM_INFO_MSG"]

LAYOUTS = ("realsense", "ros")
STREAM_INFO = "realsense_msgs/msg/StreamInfo"
STREAM_INFO_MSG = "uint32 fps\nstring encoding\nbool is_recommended\n"
"""The SDK's definition of ``realsense_msgs/StreamInfo``."""
_COLOUR_FRAME = "camera_rgb_optical_frame"
_DEPTH_FRAME = "camera_depth_optical_frame"


def _transform(store: Any, T: np.ndarray) -> Any:
    from scipy.spatial.transform import Rotation

    qx, qy, qz, qw = Rotation.from_matrix(np.asarray(T)[:3, :3]).as_quat()
    t = store.types
    return t["geometry_msgs/msg/Transform"](
        translation=t["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
        rotation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
    )


def _units(depth: np.ndarray, units: float) -> np.ndarray:
    counts = np.nan_to_num(np.asarray(depth, dtype=np.float64) / units, nan=0.0, posinf=0.0)
    return np.clip(np.round(counts), 0, 65535).astype(np.uint16)


def write_two_camera_recording(path: str | Path, colour_frames: Iterable[Frame],
                               depth_frames: Iterable[Frame], T_colour_depth: np.ndarray, *,
                               layout: str = "realsense", fmt: str = "ros1",
                               depth_units: float = 1e-3, fps: float = 30.0) -> None:
    """Write colour frames and the frames of a separate depth camera as one recording.

    Args:
        path: the bag to create (must not exist).
        colour_frames: frames whose ``rgb`` and ``intrinsics`` are the colour camera's.
        depth_frames: frames whose ``depth`` and ``intrinsics`` are the depth camera's, one per
            colour frame (stamps may differ).
        T_colour_depth: (4, 4) pose of the depth camera in the colour camera.
        layout: one of ``LAYOUTS``.
        fmt: ``ros1`` (the only one for ``realsense``), ``mcap`` or ``sqlite3`` (``ros``).
        depth_units: metres per count of the depth images (``realsense``; ``ros`` writes mm).
        fps: the streams' frame rate (``realsense`` StreamInfo).

    Raises:
        ValueError: unknown layout, or a format the layout does not have.
        FileExistsError: the target exists.
    """
    path = Path(path)
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, not {layout!r}")
    if layout == "realsense" and fmt != "ros1":
        raise ValueError("the RealSense SDK writes ROS1 bags only")
    if path.exists():
        raise FileExistsError(f"{path} exists already, not overwriting")
    T_colour_depth = np.asarray(T_colour_depth, dtype=float)
    with BagWriter(path, fmt) as bag:
        if layout == "realsense":
            _write_realsense(bag, colour_frames, depth_frames, T_colour_depth, depth_units, fps)
        else:
            _write_ros(bag, colour_frames, depth_frames, T_colour_depth)


def _write_realsense(bag: BagWriter, colour_frames: Iterable[Frame],
                     depth_frames: Iterable[Frame], T_colour_depth: np.ndarray,
                     depth_units: float, fps: float) -> None:
    from rosbags.typesys import get_types_from_msg

    store = bag.store
    if STREAM_INFO not in store.fielddefs:
        store.register(get_types_from_msg(STREAM_INFO_MSG, STREAM_INFO))
    t = store.types
    depth_root, colour_root = "/device_0/sensor_0/Depth_0", "/device_0/sensor_1/Color_0"
    bag.write("/file_version", "std_msgs/msg/UInt32", 0.0, t["std_msgs/msg/UInt32"](data=3))
    bag.write("/device_0/sensor_0/option/Depth Units/value", "std_msgs/msg/Float32", 0.0,
              t["std_msgs/msg/Float32"](data=depth_units))
    # Each stream's tf/0 is its pose in the reference (depth) stream.
    poses = {depth_root: np.eye(4), colour_root: np.linalg.inv(T_colour_depth)}
    written = False
    for colour, depth in zip(colour_frames, depth_frames, strict=True):
        if not written:
            for root, frame, enc in ((depth_root, depth, "mono16"), (colour_root, colour, "rgb8")):
                bag.write(f"{root}/info", STREAM_INFO, 0.0,
                          t[STREAM_INFO](fps=int(round(fps)), encoding=enc, is_recommended=False))
                info = m.make_camera_info(store, 0.0, "", frame.intrinsics)
                bag.write(f"{root}/info/camera_info", m.CAMERA_INFO, 0.0, info)
                bag.write(f"{root}/tf/0", "geometry_msgs/msg/Transform", 0.0,
                          _transform(store, poses[root]))
            written = True
        # The SDK stamps images with the device clock and frame id "0".
        bag.write(f"{depth_root}/image/data", m.IMAGE, depth.stamp,
                  m.make_image(store, depth.stamp, "0", _units(depth.depth, depth_units),
                               "mono16"))
        bag.write(f"{colour_root}/image/data", m.IMAGE, colour.stamp,
                  m.make_image(store, colour.stamp, "0", colour.rgb, "rgb8"))


def _write_ros(bag: BagWriter, colour_frames: Iterable[Frame], depth_frames: Iterable[Frame],
               T_colour_depth: np.ndarray) -> None:
    store = bag.store
    first = True
    for colour, depth in zip(colour_frames, depth_frames, strict=True):
        if first:
            bag.write("/tf_static", m.TF, colour.stamp,
                      m.make_tf(store, colour.stamp, _COLOUR_FRAME, _DEPTH_FRAME,
                                T_colour_depth))
            first = False
        bag.write("/camera/rgb/camera_info", m.CAMERA_INFO, colour.stamp,
                  m.make_camera_info(store, colour.stamp, _COLOUR_FRAME, colour.intrinsics))
        bag.write("/camera/rgb/image_raw", m.IMAGE, colour.stamp,
                  m.make_image(store, colour.stamp, _COLOUR_FRAME, colour.rgb, "rgb8"))
        bag.write("/camera/depth/camera_info", m.CAMERA_INFO, depth.stamp,
                  m.make_camera_info(store, depth.stamp, _DEPTH_FRAME, depth.intrinsics))
        bag.write("/camera/depth/image_raw", m.IMAGE, depth.stamp,
                  m.make_image(store, depth.stamp, _DEPTH_FRAME, m.depth_to_mm(depth.depth),
                               "16UC1"))
