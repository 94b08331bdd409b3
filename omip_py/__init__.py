"""omip-py: online estimation of articulated motion from RGB-D recordings, without ROS."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("omip-py")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.1.0"
