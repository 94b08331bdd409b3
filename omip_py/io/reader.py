"""Opening a recording of any supported format for reading."""

from __future__ import annotations

from pathlib import Path

from omip_py.errors import InputError
from omip_py.estimator import CameraIntrinsics
from omip_py.io.recording import BagRecording, Recording

__all__ = ["open_recording"]


def open_recording(path: str | Path, *, rgb_topic: str | None = None,
                   depth_topic: str | None = None, info_topic: str | None = None,
                   intrinsics: CameraIntrinsics | None = None,
                   pair_tolerance: float = 0.02) -> Recording:
    """Open a ROS1 ``.bag`` (also the RealSense SDK's), a ROS2 bag folder / ``.mcap`` / ``.db3``,
    a TUM RGB-D folder, or an Azure Kinect ``.mkv``.

    Topics are chosen automatically unless given (see ``omip_py.io.topics``).

    Args:
        path: the recording.
        rgb_topic, depth_topic, info_topic: topic overrides (bags).
        intrinsics: the camera, overriding CameraInfo; width/height 0 means "the image size".
        pair_tolerance: the largest colour/depth stamp difference of a frame (s).

    Returns:
        The open recording (a context manager); nothing stays open when this raises.

    Raises:
        InputError: missing, unreadable or unsuitable input; the message says how to fix it.
    """
    from omip_py.io.sources import open_bag_source
    from omip_py.io.tum import TumRecording, is_tum_folder

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file or folder")
    if p.is_dir() and is_tum_folder(p):
        return TumRecording(p, intrinsics=intrinsics, pair_tolerance=pair_tolerance)
    if p.is_dir() and not (p / "metadata.yaml").is_file() and not any(
            f.suffix in (".mcap", ".db3") for f in p.iterdir()):
        raise InputError(
            f"{p}: a folder that is neither a ROS2 bag (no metadata.yaml) nor a TUM RGB-D folder "
            "(no rgb.txt and depth.txt)"
        )
    from omip_py.io.mkv import MKV_SUFFIXES, MkvRecording, is_mkv

    if p.is_file() and (p.suffix.lower() in MKV_SUFFIXES or is_mkv(p)):
        if rgb_topic or depth_topic or info_topic or intrinsics:
            raise InputError(f"{p}: an Azure Kinect recording takes its tracks and cameras "
                             "from the file; --rgb-topic, --depth-topic, --info-topic and "
                             "--intrinsics do not apply")
        return MkvRecording(p, pair_tolerance=pair_tolerance)
    if p.is_file() and p.suffix not in (".bag", ".mcap", ".db3") and not _has_bag_magic(p):
        raise InputError(f"{p}: not a recording; expected a ROS1 .bag, a ROS2 bag folder, "
                         "an .mcap or .db3 file, or a TUM RGB-D folder")
    source = open_bag_source(p)
    try:
        return BagRecording(p, source, rgb_topic=rgb_topic, depth_topic=depth_topic,
                            info_topic=info_topic, intrinsics=intrinsics,
                            pair_tolerance=pair_tolerance)
    except BaseException:
        source.close()
        raise


def _has_bag_magic(path: Path) -> bool:
    """True for a ROS1 bag or MCAP file under another name (``x.bag.active`` of a killed
    ``rosbag record``)."""
    try:
        with path.open("rb") as f:
            head = f.read(13)
    except OSError:
        return False
    return head == b"#ROSBAG V2.0\n" or head.startswith(b"\x89MCAP0\r\n")
