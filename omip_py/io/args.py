"""Command-line options shared by the commands that read a recording."""

from __future__ import annotations

import argparse

from omip_py.errors import UsageError
from omip_py.estimator import CameraIntrinsics
from omip_py.io.recording import Recording

__all__ = ["add_input_arguments", "parse_intrinsics", "open_from_args"]


def add_input_arguments(parser: argparse.ArgumentParser, *, optional: bool = False) -> None:
    """Add INPUT, --rgb-topic, --depth-topic, --info-topic and --intrinsics to ``parser``.

    Args:
        parser: the sub-command's parser.
        optional: INPUT may be left out (``args.input`` is then None).
    """
    parser.add_argument(
        "input", metavar="INPUT", nargs="?" if optional else None,
        help="a ROS1 .bag, a ROS2 bag folder, .mcap or .db3, or a TUM RGB-D folder",
    )
    parser.add_argument("--rgb-topic", metavar="TOPIC", help="colour image topic")
    parser.add_argument("--depth-topic", metavar="TOPIC", help="depth image topic")
    parser.add_argument("--info-topic", metavar="TOPIC",
                        help="CameraInfo topic of the colour camera")
    parser.add_argument(
        "--intrinsics", metavar="FX,FY,CX,CY",
        help="camera intrinsics in pixels, for recordings without CameraInfo (overrides it)",
    )


def parse_intrinsics(text: str | None) -> CameraIntrinsics | None:
    """``fx,fy,cx,cy`` as intrinsics whose size is taken from the images (width = height = 0).

    Raises:
        UsageError: not four positive-focal numbers.
    """
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.replace(" ", ",").split(",") if v]
    except ValueError as err:
        raise UsageError(f"--intrinsics {text!r}: expected four numbers fx,fy,cx,cy") from err
    if len(vals) != 4 or vals[0] <= 0 or vals[1] <= 0:
        raise UsageError(f"--intrinsics {text!r}: expected fx,fy,cx,cy with fx, fy > 0")
    return CameraIntrinsics(vals[0], vals[1], vals[2], vals[3], 0, 0)


def open_from_args(args: argparse.Namespace) -> Recording:
    """Open ``args.input`` with the topic and intrinsics options of ``add_input_arguments``.

    Raises:
        InputError: see ``open_recording``.
        UsageError: bad --intrinsics, or no INPUT.
    """
    from omip_py.io.reader import open_recording

    if not getattr(args, "input", None):
        raise UsageError("no INPUT recording given")
    return open_recording(
        args.input, rgb_topic=args.rgb_topic, depth_topic=args.depth_topic,
        info_topic=args.info_topic, intrinsics=parse_intrinsics(args.intrinsics),
    )
