"""The depth camera of a bag: its lens, units and pose relative to the colour camera.

A depth image is either registered (in the colour camera's geometry, maybe at another size) or
comes from a camera of its own; then it is registered into the colour camera frame by frame
(``omip_py.io.registration``), which needs the pose of the depth camera in the colour camera. That
pose comes from the RealSense SDK's stream extrinsics, or from TF (``/tf_static``, or the first
``/tf`` messages, which is where ROS1 drivers publish their static transforms) between the depth
image's and the colour image's frame ids.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from omip_py.errors import InputError
from omip_py.estimator import CameraIntrinsics
from omip_py.io import messages as m
from omip_py.io import realsense as rs
from omip_py.io.camera_model import distortion_of_camera_info, with_distortion
from omip_py.io.sources import BagSource
from omip_py.io.stream import TfBuffer

__all__ = ["DepthCamera", "camera_of_info", "extrinsic_from_tf", "extrinsic_from_realsense",
           "depth_units", "TF_SCAN_MESSAGES"]

TF_SCAN_MESSAGES = 200
"""``/tf`` messages read at open time in search of the static depth-to-colour transform."""


@dataclass(frozen=True)
class DepthCamera:
    """A depth camera that is not the colour camera.

    Attributes:
        intrinsics: the depth images' camera (with its distortion).
        T_colour_depth: (4, 4) pose of the depth camera in the colour camera.
        source: where the pose came from, for ``omip-py info``.
    """

    intrinsics: CameraIntrinsics
    T_colour_depth: np.ndarray
    source: str

    def describe(self) -> dict[str, Any]:
        """The camera and the extrinsic as a JSON-able dict."""
        R = self.T_colour_depth[:3, :3]
        angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))
        intr = self.intrinsics
        return {
            "intrinsics": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
                           "width": intr.width, "height": intr.height},
            "translation_m": [round(float(v), 6) for v in self.T_colour_depth[:3, 3]],
            "rotation_deg": round(angle, 4),
            "source": self.source,
        }


def camera_of_info(info: Any, topic: str, size: tuple[int, int] | None = None
                   ) -> CameraIntrinsics:
    """The camera (with its distortion) of a CameraInfo; ``size`` when the info has none.

    Raises:
        InputError: K is zero, or the distortion model is not supported.
    """
    K = m.camera_info_matrix(info)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(f"CameraInfo {topic!r} has no calibration (K is zero)")
    w, h = m.camera_info_size(info)
    if (w == 0 or h == 0) and size is not None:
        w, h = size
    intr = CameraIntrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), w, h)
    lens = distortion_of_camera_info(info, topic)
    return with_distortion(intr, *lens) if lens else intr


def extrinsic_from_realsense(source: BagSource, colour_topic: str, depth_topic: str
                             ) -> tuple[np.ndarray, str] | None:
    """``T_colour_depth`` from the RealSense stream extrinsics, with its source; None when a
    stream's ``tf`` topic is missing."""
    poses = []
    names = []
    for topic in (colour_topic, depth_topic):
        root = rs.stream_root(topic)
        tf_topic = rs.extrinsic_topic(root, source.topics) if root else None
        msgs = source.first(tf_topic) if tf_topic else []
        T = rs.pose_of_transform(msgs[0]) if msgs else None
        if T is None:
            return None
        poses.append(T)
        names.append(tf_topic)
    T_ref_colour, T_ref_depth = poses
    return np.linalg.inv(T_ref_colour) @ T_ref_depth, " and ".join(str(n) for n in names)


def extrinsic_from_tf(source: BagSource, colour_frame: str, depth_frame: str
                      ) -> tuple[np.ndarray, str] | None:
    """``T_colour_depth`` from the transforms between two frame ids, with its source; None when
    TF does not connect them."""
    if not colour_frame or not depth_frame:
        return None
    tf = TfBuffer()
    found = []
    for topic in ("/tf_static", "/tf"):
        meta = source.topics.get(topic)
        if meta is None or meta.msgtype != m.TF:
            continue
        n = 0
        for _, _, msg in source.messages({topic}):
            for stamp, parent, child, T in m.transforms_of(msg):
                # The first transform of each edge, taken as fixed: the camera's own frames do
                # not move against each other.
                if not tf.knows(child):
                    tf.add(stamp, parent, child, T, True)
            n += 1
            if topic == "/tf" and n >= TF_SCAN_MESSAGES:
                break
        found.append(topic)
    if not found:
        return None
    if tf.root_of(colour_frame) != tf.root_of(depth_frame):
        return None
    # A frame that is the root itself has no transform stored: it is the identity there.
    T_root_colour = tf.lookup(colour_frame, 0.0) if tf.knows(colour_frame) else np.eye(4)
    T_root_depth = tf.lookup(depth_frame, 0.0) if tf.knows(depth_frame) else np.eye(4)
    if T_root_colour is None or T_root_depth is None:
        return None
    return (np.linalg.inv(T_root_colour) @ T_root_depth,
            f"TF {' + '.join(found)} ({colour_frame} <- {depth_frame})")


def depth_units(source: BagSource, depth_topic: str) -> float | None:
    """Metres per count of a RealSense depth stream (its 'Depth Units' option), or None."""
    root = rs.stream_root(depth_topic)
    if root is None:
        return None
    topic = rs.depth_units_topic(root)
    if topic not in source.topics:
        return None
    msgs = source.first(topic)
    if not msgs:
        return None
    value = float(msgs[0].data)
    return value if np.isfinite(value) and value > 0 else None
