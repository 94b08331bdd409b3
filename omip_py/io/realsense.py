"""The RealSense SDK's own ROS1 bag layout (``rs-record``, ``realsense-viewer``).

The SDK records each stream under ``/device_<d>/sensor_<s>/<Stream>_<i>/``: its images on
``image/data`` (depth ``mono16`` in the sensor's depth units, colour ``rgb8`` ...), its
``realsense_msgs/StreamInfo`` (fps, encoding) on ``info``, its intrinsics and distortion on
``info/camera_info``, and its extrinsic on ``tf/<reference>``: a ``geometry_msgs/Transform``
from the stream to the reference stream of the device (the pose ``T_reference_stream``). The
depth units (metres per count) are the option ``/device_<d>/sensor_<s>/option/Depth Units/value``.
Depth and colour are not aligned: each stream has its own camera.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

__all__ = [
    "RealSenseStream",
    "stream_root",
    "is_realsense",
    "streams_of",
    "extrinsic_topic",
    "depth_units_topic",
    "pose_of_transform",
]

_IMAGE = re.compile(r"^(/device_\d+/sensor_\d+/([A-Za-z]+)_(\d+))/image/data$")
_INFO = re.compile(r"^(/device_\d+/sensor_\d+/[A-Za-z]+_\d+)/info/camera_info$")
_TF = re.compile(r"^(/device_\d+/sensor_\d+/[A-Za-z]+_\d+)/tf/\d+$")


@dataclass(frozen=True)
class RealSenseStream:
    """One recorded stream.

    Attributes:
        root: its topic prefix, e.g. ``/device_0/sensor_1/Color_0``.
        kind: ``Depth``, ``Color``, ``Infrared``, ...
        index: the stream index (``Infrared_1``, ``Infrared_2``).
    """

    root: str
    kind: str
    index: int

    @property
    def name(self) -> str:
        return f"{self.kind}_{self.index}"

    @property
    def image_topic(self) -> str:
        return f"{self.root}/image/data"

    @property
    def info_topic(self) -> str:
        return f"{self.root}/info/camera_info"

    @property
    def stream_info_topic(self) -> str:
        return f"{self.root}/info"


def stream_root(topic: str) -> str | None:
    """The stream prefix of a RealSense image, CameraInfo or extrinsic topic, else None."""
    for pattern in (_IMAGE, _INFO, _TF):
        match = pattern.match(topic)
        if match:
            return match.group(1)
    return None


def is_realsense(topics: dict[str, object] | set[str] | list[str]) -> bool:
    """True for a bag in the SDK's layout (its ``/file_version`` and stream image topics)."""
    names = set(topics)
    return "/file_version" in names and any(_IMAGE.match(t) for t in names)


def streams_of(topics: dict[str, object] | set[str] | list[str]) -> list[RealSenseStream]:
    """The image streams of a RealSense bag, in topic order."""
    out = []
    for t in sorted(topics):
        match = _IMAGE.match(t)
        if match:
            out.append(RealSenseStream(match.group(1), match.group(2), int(match.group(3))))
    return out


def extrinsic_topic(root: str, topics: dict[str, object] | set[str] | list[str]) -> str | None:
    """The ``tf/<reference>`` topic of a stream, None when it was not recorded."""
    for t in sorted(topics):
        if t.startswith(root + "/tf/") and _TF.match(t):
            return t
    return None


def depth_units_topic(root: str) -> str:
    """The option topic holding the depth units of the sensor a stream belongs to."""
    sensor = root.rsplit("/", 1)[0]
    return f"{sensor}/option/Depth Units/value"


def pose_of_transform(msg: object) -> np.ndarray | None:
    """The pose (4, 4) of a ``geometry_msgs/Transform``; None when its rotation is degenerate."""
    from omip_py.io.messages import quat_to_matrix

    q = msg.rotation  # type: ignore[attr-defined]
    p = msg.translation  # type: ignore[attr-defined]
    R = quat_to_matrix(q.x, q.y, q.z, q.w)
    if R is None:
        return None
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [p.x, p.y, p.z]
    return T
