"""omip-py: online estimation of articulated motion from RGB-D recordings, without ROS.

The API for planners: ``run(path, config) -> Result``, ``iter_estimates(path, config)`` (the
per-frame estimates), ``Tracker`` (frames one at a time, for live cameras) and
``run_batch(paths, out_dir, config)`` (many recordings on a Dask cluster).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("omip-py")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.1.0"

__all__ = ["run", "iter_estimates", "Tracker", "Result", "FrameEstimate", "CameraIntrinsics",
           "Config", "run_batch", "__version__"]

_LAZY = {
    "run": "omip_py.pipeline",
    "iter_estimates": "omip_py.pipeline",
    "Tracker": "omip_py.pipeline",
    "Result": "omip_py.pipeline",
    "FrameEstimate": "omip_py.pipeline",
    "CameraIntrinsics": "omip_py.estimator",
    "Config": "omip_py.config",
    "run_batch": "omip_py.batch",
}


def __getattr__(name: str) -> Any:
    # the levels pull in OpenCV, open3d and gtsam: import them only when the API is used
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'omip_py' has no attribute {name!r}")
