"""Azure Kinect recordings (``k4arecorder`` ``.mkv``): what reading them needs.

open3d's wheel has ``open3d.io.AzureKinectMKVReader``, but it loads the Azure Kinect Sensor SDK's
``libk4arecord.so`` at run time, and its Python metadata holds no camera calibration. Where the
SDK library is missing, opening an ``.mkv`` is refused with a message that names it.
"""

from __future__ import annotations

from pathlib import Path

from omip_py.errors import InputError

__all__ = ["MKV_SUFFIXES", "is_mkv", "check_mkv_support"]

MKV_SUFFIXES = (".mkv", ".mka", ".webm")
_EBML_MAGIC = b"\x1a\x45\xdf\xa3"


def is_mkv(path: Path) -> bool:
    """True for a Matroska file (by its EBML header, whatever its name)."""
    try:
        with path.open("rb") as f:
            return f.read(4) == _EBML_MAGIC
    except OSError:
        return False


def check_mkv_support(path: Path) -> None:
    """Raise the error that says what reading this Azure Kinect recording needs.

    Raises:
        InputError: always here: names the missing SDK library (or open3d), and how to convert.
    """
    try:
        import open3d as o3d
    except ImportError as err:
        raise InputError(f"{path}: an Azure Kinect .mkv needs open3d, which is not "
                         "importable") from err
    reader_cls = getattr(getattr(o3d, "io", None), "AzureKinectMKVReader", None)
    if reader_cls is None:
        raise InputError(f"{path}: this open3d build ({o3d.__version__}) has no "
                         "AzureKinectMKVReader, which reading an Azure Kinect .mkv needs")
    from ctypes.util import find_library

    if find_library("k4arecord") is None:
        raise InputError(
            f"{path}: an Azure Kinect recording (.mkv); reading it needs the Azure Kinect "
            "Sensor SDK's libk4arecord.so (open3d's AzureKinectMKVReader loads it at run time), "
            "which is not installed. Install the SDK (libk4a1.4 and k4a-tools), or convert the "
            "recording to a TUM RGB-D folder or a ROS bag with depth registered to colour"
        )
    raise InputError(
        f"{path}: an Azure Kinect recording (.mkv); open3d's AzureKinectMKVReader gives no "
        "camera calibration in Python, so omip-py cannot back-project its depth; convert the "
        "recording to a TUM RGB-D folder (with camera.json) or a ROS bag"
    )
