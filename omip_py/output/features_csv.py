"""features.csv: the features alive at the last processed frame."""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from omip_py.estimator import FeatureSet
from omip_py.models import se3
from omip_py.output.result import write_text_atomic

__all__ = ["features_csv", "write_features_csv"]


def features_csv(
    features: FeatureSet, T_c0_ck: np.ndarray, feature_body: Mapping[int, int]
) -> str:
    """CSV text ``id,u,v,x,y,z,body``: pixels of the last frame, 3D in camera0, body id (-1 free).

    Args:
        features: the last frame's features (3D in that camera frame).
        T_c0_ck: the camera pose (4, 4) at that frame, to carry points into camera0.
        feature_body: feature id -> body id.
    """
    points_c0 = se3.transform_points(T_c0_ck, features.points) if len(features) else features.points
    out = io.StringIO()
    out.write("id,u,v,x,y,z,body\n")
    for fid, (u, v), (x, y, z) in zip(features.ids, features.pixels, points_c0, strict=True):
        body = feature_body.get(int(fid), -1)
        out.write(f"{int(fid)},{u:.2f},{v:.2f},{x:.5f},{y:.5f},{z:.5f},{body}\n")
    return out.getvalue()


def write_features_csv(path: str | Path, *args, **kwargs) -> None:
    """Write ``features_csv(*args, **kwargs)`` to ``path`` atomically."""
    write_text_atomic(path, features_csv(*args, **kwargs))
