"""Writing frames as a recording: ROS1 .bag, ROS2 bag folder (mcap or sqlite3), or TUM folder."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import replace
from pathlib import Path

from omip_py.estimator import Frame
from omip_py.io import messages as m
from omip_py.io.bag_writer import BAG_FORMATS, BagWriter

__all__ = ["FORMATS", "write_recording", "WORLD_FRAME", "CAMERA_FRAME"]

FORMATS = (*BAG_FORMATS, "tum")
WORLD_FRAME = "world"
"""TF parent frame of the camera poses written to bags."""
CAMERA_FRAME = "camera_rgb_optical_frame"
"""Frame id of the colour and (registered) depth images and the TF child frame."""


def _with_suffix(topic: str, suffix: str) -> str:
    return topic if topic.endswith("/" + suffix) else f"{topic}/{suffix}"


def _parent(topic: str) -> str:
    return topic.rsplit("/", 1)[0] if topic.count("/") > 1 else ""


def _without_pose(frames: Iterable[Frame]) -> Iterator[Frame]:
    for frame in frames:
        yield replace(frame, T_world_camera=None) if frame.T_world_camera is not None else frame


def write_recording(path: str | Path, frames: Iterable[Frame], fmt: str, *,
                    compressed: bool = False, rgb_topic: str = "/camera/rgb/image_raw",
                    depth_topic: str = "/camera/depth_registered/image_raw",
                    info_topic: str = "/camera/rgb/camera_info", tf: bool = False,
                    rgb_format: str = "jpeg", bag_compression: str | None = None) -> None:
    """Write frames as a recording, streaming (one frame in memory at a time).

    In bags each frame gives a CameraInfo on ``info_topic`` and one beside the depth topic, the
    colour image (``rgb8``, or a CompressedImage on ``<rgb_topic>/compressed``), the depth image
    (``16UC1`` millimetres with NaN as 0, or ``compressedDepth`` PNG on
    ``<depth_topic>/compressedDepth``), and, only when ``tf`` is asked for and the frame has
    ``T_world_camera``, a ``/tf`` transform ``world`` -> ``camera_rgb_optical_frame`` (TUM:
    ``groundtruth.txt``). Log time = frame stamp.
    TUM folders are described in ``omip_py.io.tum``.

    Args:
        path: the ``.bag`` file (ros1) or folder (mcap, sqlite3, tum) to create.
        frames: the frames, in stamp order.
        fmt: ``ros1``, ``mcap``, ``sqlite3`` or ``tum``.
        compressed: compressed colour and depth images (see above).
        rgb_topic, depth_topic, info_topic: topic names (bags).
        tf: write the frames' camera poses (off by default: a recording carries no camera
            motion unless asked, so that a run on it estimates the camera).
        rgb_format: ``jpeg`` or ``png`` for compressed colour.
        bag_compression: compression of the bag file itself (lossless): ``bz2`` or ``lz4``
            (ros1), ``zstd`` (mcap, sqlite3); None for none.

    Raises:
        ValueError: unknown format.
        FileExistsError: the target exists.
    """
    path = Path(path)
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, not {fmt!r}")
    if fmt == "tum":
        from omip_py.io.tum import write_tum

        write_tum(path, frames if tf else _without_pose(frames), compressed=compressed,
                  rgb_format=rgb_format)
        return
    if path.exists():
        raise FileExistsError(f"{path} exists already, not overwriting")
    if compressed:
        rgb_topic = _with_suffix(rgb_topic, "compressed")
        depth_topic = _with_suffix(depth_topic, "compressedDepth")
    depth_base = depth_topic.removesuffix("/compressedDepth")
    depth_info = f"{_parent(depth_base)}/camera_info"
    with BagWriter(path, fmt, bag_compression) as bag:
        store = bag.store
        for frame in frames:
            t = frame.stamp
            if tf and frame.T_world_camera is not None:
                bag.write("/tf", m.TF, t,
                          m.make_tf(store, t, WORLD_FRAME, CAMERA_FRAME, frame.T_world_camera))
            info = m.make_camera_info(store, t, CAMERA_FRAME, frame.intrinsics)
            bag.write(info_topic, m.CAMERA_INFO, t, info)
            if depth_info != info_topic:
                bag.write(depth_info, m.CAMERA_INFO, t, info)
            if compressed:
                bag.write(rgb_topic, m.COMPRESSED, t,
                          m.make_compressed_rgb(store, t, CAMERA_FRAME, frame.rgb, rgb_format))
                bag.write(depth_topic, m.COMPRESSED, t,
                          m.make_compressed_depth(store, t, CAMERA_FRAME, frame.depth))
            else:
                bag.write(rgb_topic, m.IMAGE, t,
                          m.make_image(store, t, CAMERA_FRAME, frame.rgb, "rgb8"))
                bag.write(depth_topic, m.IMAGE, t,
                          m.make_image(store, t, CAMERA_FRAME, m.depth_to_mm(frame.depth),
                                       "16UC1"))
