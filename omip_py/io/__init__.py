"""Recording readers and writers: ROS1/ROS2 bags and TUM RGB-D folders.

``open_recording`` reads any supported recording as a stream of ``omip_py.estimator.Frame``;
``write_recording`` writes frames in any supported format.
"""

from __future__ import annotations

from omip_py.io.args import add_input_arguments, open_from_args, parse_intrinsics
from omip_py.io.reader import open_recording
from omip_py.io.recording import Recording
from omip_py.io.writer import FORMATS, write_recording

__all__ = [
    "FORMATS",
    "Recording",
    "add_input_arguments",
    "open_from_args",
    "open_recording",
    "parse_intrinsics",
    "write_recording",
]
