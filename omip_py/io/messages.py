"""ROS message types for recordings: typestores, building messages, decoding images and poses.

Colour is RGB uint8 (H, W, 3); depth is float32 metres (H, W) with NaN where invalid. On the wire
depth is ``16UC1`` millimetres (0 invalid), ``32FC1`` metres, or ``compressedDepth`` (a 12-byte
header, then a 16-bit PNG of millimetres, as ROS ``compressed_depth_image_transport`` writes it).
"""

from __future__ import annotations

import struct
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np

from omip_py.errors import InputError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

    from omip_py.estimator import CameraIntrinsics

__all__ = [
    "IMAGE",
    "COMPRESSED",
    "CAMERA_INFO",
    "TF",
    "COLOUR_ENCODINGS",
    "DEPTH_ENCODINGS",
    "typestore_for",
    "stamp_of",
    "make_image",
    "make_compressed_rgb",
    "make_compressed_depth",
    "make_camera_info",
    "make_tf",
    "image_encoding",
    "decode_colour",
    "decode_depth",
    "camera_info_matrix",
    "camera_info_size",
    "transforms_of",
    "quat_to_matrix",
    "depth_to_mm",
]

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF = "tf2_msgs/msg/TFMessage"

COLOUR_ENCODINGS = ("rgb8", "bgr8", "mono8", "rgba8", "bgra8", "bayer_rggb8", "bayer_bggr8",
                    "bayer_gbrg8", "bayer_grbg8")

# OpenCV names a Bayer pattern by its second row's first two pixels (as cv_bridge maps them).
_BAYER = {"bayer_rggb8": "COLOR_BayerBG2RGB", "bayer_bggr8": "COLOR_BayerRG2RGB",
          "bayer_gbrg8": "COLOR_BayerGR2RGB", "bayer_grbg8": "COLOR_BayerGB2RGB"}
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")

# ROS1 definition of TFMessage (the noetic store of rosbags does not ship tf2_msgs).
_TF_MSG_ROS1 = "geometry_msgs/TransformStamped[] transforms\n"

# compressed_depth_image_transport ConfigHeader: int32 format (0 = INV_DEPTH), float depthParam[2].
_DEPTH_HEADER = struct.Struct("<iff")
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8"


@cache
def typestore_for(ros1: bool) -> Typestore:
    """The typestore used to write (and, lacking definitions in a bag, read) messages.

    Args:
        ros1: True for ROS1 (noetic, with tf2_msgs/TFMessage registered), False for ROS2 (humble).

    Returns:
        A rosbags typestore.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if not ros1:
        return get_typestore(Stores.ROS2_HUMBLE)
    store = get_typestore(Stores.ROS1_NOETIC)
    if TF not in store.fielddefs:
        store.register(get_types_from_msg(_TF_MSG_ROS1, TF))
    return store


def _header(store: Typestore, stamp: float, frame_id: str) -> Any:
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    ns = int(round(stamp * 1e9))
    time = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    if any(name == "seq" for name, _ in store.fielddefs["std_msgs/msg/Header"][1]):
        return Header(seq=0, stamp=time, frame_id=frame_id)
    return Header(stamp=time, frame_id=frame_id)


def stamp_of(msg: Any) -> float:
    """The header stamp of a message, in seconds."""
    stamp = msg.header.stamp
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def make_image(store: Typestore, stamp: float, frame_id: str, array: np.ndarray,
               encoding: str) -> Any:
    """A ``sensor_msgs/Image`` holding ``array`` (H, W) or (H, W, C) as ``encoding``."""
    array = np.ascontiguousarray(array)
    h, w = array.shape[:2]
    data = array.view(np.uint8).reshape(-1)
    return store.types[IMAGE](
        header=_header(store, stamp, frame_id),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=data.size // h,
        data=data,
    )


def depth_to_mm(depth: np.ndarray) -> np.ndarray:
    """Depth (H, W) in metres, NaN invalid, as uint16 millimetres with 0 invalid (clipped)."""
    mm = np.nan_to_num(np.asarray(depth, dtype=np.float64) * 1000.0, nan=0.0, posinf=0.0)
    return np.clip(np.round(mm), 0, 65535).astype(np.uint16)


def make_compressed_rgb(store: Typestore, stamp: float, frame_id: str, rgb: np.ndarray,
                        image_format: str = "jpeg") -> Any:
    """A ``sensor_msgs/CompressedImage`` of colour ``rgb`` (H, W, 3) as jpeg or png."""
    import cv2

    ext = {"jpeg": ".jpg", "jpg": ".jpg", "png": ".png"}.get(image_format)
    if ext is None:
        raise ValueError(f"image_format must be 'jpeg' or 'png', not {image_format!r}")
    ok, buf = cv2.imencode(ext, cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("could not encode the colour image")
    name = "jpeg" if ext == ".jpg" else "png"
    return store.types[COMPRESSED](
        header=_header(store, stamp, frame_id),
        format=f"rgb8; {name} compressed bgr8",
        data=buf.reshape(-1),
    )


def make_compressed_depth(store: Typestore, stamp: float, frame_id: str,
                          depth: np.ndarray) -> Any:
    """A ``compressedDepth`` CompressedImage of depth (H, W) metres: 16-bit PNG of millimetres."""
    import cv2

    ok, buf = cv2.imencode(".png", depth_to_mm(depth))
    if not ok:
        raise ValueError("could not encode the depth image")
    data = np.frombuffer(_DEPTH_HEADER.pack(0, 0.0, 0.0) + buf.tobytes(), dtype=np.uint8)
    return store.types[COMPRESSED](
        header=_header(store, stamp, frame_id),
        format="16UC1; compressedDepth png",
        data=data,
    )


def make_camera_info(store: Typestore, stamp: float, frame_id: str,
                     intrinsics: CameraIntrinsics) -> Any:
    """A ``sensor_msgs/CameraInfo`` of the camera: a pinhole (``plumb_bob``, D all zero), or
    with the lens distortion of a ``DistortedIntrinsics`` (its model and coefficients)."""
    names = [n for n, _ in store.fielddefs[CAMERA_INFO][1]]
    model = getattr(intrinsics, "model", "plumb_bob")
    coeffs = np.asarray(getattr(intrinsics, "coeffs", ()) or np.zeros(5), dtype=float)
    ros1 = "K" in names
    K = intrinsics.K.reshape(-1)
    P = np.zeros(12)
    P[[0, 2, 5, 6, 10]] = [intrinsics.fx, intrinsics.cx, intrinsics.fy, intrinsics.cy, 1.0]
    roi = store.types["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    fields = {
        "header": _header(store, stamp, frame_id),
        "height": intrinsics.height,
        "width": intrinsics.width,
        "distortion_model": model,
        ("D" if ros1 else "d"): coeffs,
        ("K" if ros1 else "k"): K,
        ("R" if ros1 else "r"): np.eye(3).reshape(-1),
        ("P" if ros1 else "p"): P,
        "binning_x": 0,
        "binning_y": 0,
        "roi": roi,
    }
    return store.types[CAMERA_INFO](**fields)


def make_tf(store: Typestore, stamp: float, parent: str, child: str, T: np.ndarray) -> Any:
    """A ``tf2_msgs/TFMessage`` with one transform: the pose ``T`` (4, 4) of child in parent."""
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, dtype=float)
    qx, qy, qz, qw = Rotation.from_matrix(T[:3, :3]).as_quat()
    t = store.types
    transform = t["geometry_msgs/msg/Transform"](
        translation=t["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
        rotation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
    )
    stamped = t["geometry_msgs/msg/TransformStamped"](
        header=_header(store, stamp, parent), child_frame_id=child, transform=transform
    )
    return t[TF](transforms=[stamped])


def transforms_of(msg: Any) -> list[tuple[float, str, str, np.ndarray]]:
    """The transforms of a TFMessage as (stamp, parent, child, T_parent_child (4, 4))."""
    out = []
    for tr in msg.transforms:
        q = tr.transform.rotation
        p = tr.transform.translation
        R = quat_to_matrix(q.x, q.y, q.z, q.w)
        if R is None:
            continue
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = [p.x, p.y, p.z]
        out.append((stamp_of(tr), tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/"),
                    T))
    return out


def quat_to_matrix(x: float, y: float, z: float, w: float) -> np.ndarray | None:
    """The rotation matrix (3, 3) of a quaternion (normalised here); None when degenerate."""
    n = x * x + y * y + z * z + w * w
    if not np.isfinite(n) or n < 1e-12:
        return None
    s = 2.0 / n
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ])


def image_encoding(msgtype: str, msg: Any) -> str:
    """The encoding of an image message: the ``encoding`` of an Image, else ``jpeg``, ``png``
    or ``compressedDepth`` for a CompressedImage (``unknown:<format>`` when not recognised)."""
    if msgtype == IMAGE:
        return str(msg.encoding)
    fmt = str(msg.format).lower()
    if "compresseddepth" in fmt:
        return "compressedDepth"
    head = bytes(msg.data[:8])
    if "png" in fmt or head.startswith(_PNG_MAGIC):
        return "png"
    if "jpeg" in fmt or "jpg" in fmt or head.startswith(_JPEG_MAGIC):
        return "jpeg"
    return f"unknown:{msg.format}"


def _pixels(msg: Any, dtype: np.dtype, channels: int) -> np.ndarray:
    """The pixel array of a raw Image, honouring row padding and byte order (a copy)."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = w * channels * dtype.itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if h == 0 or w == 0 or step < row_bytes or data.size < step * h:
        raise ValueError(f"image data of {data.size} bytes does not fit {w}x{h} (step {step})")
    rows = data[: step * h].reshape(h, step)[:, :row_bytes]
    order = ">" if msg.is_bigendian else "<"
    arr = np.ascontiguousarray(rows).view(dtype.newbyteorder(order))
    shape = (h, w, channels) if channels > 1 else (h, w)
    return arr.reshape(shape).astype(dtype.newbyteorder("="), copy=True)


def decode_colour(msgtype: str, msg: Any, topic: str) -> np.ndarray:
    """Colour (H, W, 3) uint8 RGB of an Image or CompressedImage message.

    Raises:
        InputError: unknown encoding or undecodable data (names the topic).
    """
    import cv2

    enc = image_encoding(msgtype, msg)
    try:
        if msgtype == COMPRESSED:
            if enc not in ("jpeg", "png"):
                raise InputError(
                    f"colour topic {topic!r} has compressed format {msg.format!r}, which is not "
                    "jpeg or png; choose another topic with --rgb-topic"
                )
            img = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
            if img is None:
                raise ValueError("the compressed data does not decode")
            return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        if enc == "rgb8":
            return _pixels(msg, np.dtype(np.uint8), 3)
        if enc == "bgr8":
            return _pixels(msg, np.dtype(np.uint8), 3)[:, :, ::-1].copy()
        if enc == "rgba8":
            return _pixels(msg, np.dtype(np.uint8), 4)[:, :, :3].copy()
        if enc == "bgra8":
            return _pixels(msg, np.dtype(np.uint8), 4)[:, :, 2::-1].copy()
        if enc == "mono8":
            return np.repeat(_pixels(msg, np.dtype(np.uint8), 1)[:, :, None], 3, axis=2)
        if enc in _BAYER:
            return cv2.cvtColor(_pixels(msg, np.dtype(np.uint8), 1), getattr(cv2, _BAYER[enc]))
    except ValueError as err:
        raise InputError(f"colour image on topic {topic!r} is corrupt: {err}") from err
    raise InputError(
        f"colour topic {topic!r} has encoding {enc!r}; supported are "
        f"{', '.join(COLOUR_ENCODINGS)}, jpeg and png. Choose another topic with --rgb-topic"
    )


def decode_depth(msgtype: str, msg: Any, topic: str) -> np.ndarray:
    """Depth (H, W) float32 metres, NaN invalid, of an Image or compressedDepth message.

    Raises:
        InputError: unknown encoding or undecodable data (names the topic).
    """
    import cv2

    enc = image_encoding(msgtype, msg)
    try:
        if msgtype == COMPRESSED:
            if enc != "compressedDepth":
                raise InputError(
                    f"depth topic {topic!r} has compressed format {msg.format!r}; only "
                    "'compressedDepth' is a depth format. Choose another topic with --depth-topic"
                )
            raw = bytes(msg.data)
            at = raw.find(_PNG_MAGIC)
            if at < 0:
                raise InputError(
                    f"depth topic {topic!r}: compressedDepth format {msg.format!r} is not png "
                    "(e.g. rvl is not supported); choose another topic with --depth-topic"
                )
            img = cv2.imdecode(np.frombuffer(raw[at:], dtype=np.uint8), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise ValueError("the compressed data does not decode")
            if img.dtype == np.uint16:
                return _mm_to_m(img)
            # 32FC1 source: the PNG holds quantised inverse depth, depth = a / (v - b).
            if at >= _DEPTH_HEADER.size:
                _, qa, qb = _DEPTH_HEADER.unpack(raw[at - _DEPTH_HEADER.size: at])
                v = img.astype(np.float32)
                with np.errstate(divide="ignore", invalid="ignore"):
                    d = np.where(v > 0, qa / (v - qb), np.nan).astype(np.float32)
                d[~np.isfinite(d) | (d <= 0)] = np.nan
                return d
            raise ValueError("compressedDepth image without its quantisation header")
        if enc in ("16UC1", "mono16"):
            return _mm_to_m(_pixels(msg, np.dtype(np.uint16), 1))
        if enc == "32FC1":
            d = _pixels(msg, np.dtype(np.float32), 1)
            d[~np.isfinite(d) | (d <= 0)] = np.nan
            return d
    except ValueError as err:
        raise InputError(f"depth image on topic {topic!r} is corrupt: {err}") from err
    raise InputError(
        f"depth topic {topic!r} has encoding {enc!r}; supported are 16UC1 (millimetres), "
        "32FC1 (metres) and compressedDepth. Choose another topic with --depth-topic"
    )


def _mm_to_m(mm: np.ndarray) -> np.ndarray:
    d = mm.astype(np.float32) * np.float32(1e-3)
    d[mm == 0] = np.nan
    return d


def camera_info_matrix(msg: Any) -> np.ndarray:
    """The 3x3 camera matrix of a CameraInfo (ROS1 ``K`` or ROS2 ``k``)."""
    K = getattr(msg, "K", None)
    if K is None:
        K = msg.k
    return np.asarray(K, dtype=float).reshape(3, 3)


def camera_info_size(msg: Any) -> tuple[int, int]:
    """(width, height) of a CameraInfo."""
    return int(msg.width), int(msg.height)
