"""overlay.png and joints.png: the last frame with features and axes, and the joints over time."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from omip_py.estimator import JOINT_TYPES, CameraIntrinsics, FeatureSet, JointState
from omip_py.models import se3

__all__ = ["body_colour", "draw_overlay", "write_overlay", "write_joints_plot"]

_PALETTE = [
    (160, 160, 160), (230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48),
    (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212),
]


def body_colour(body_id: int) -> tuple[int, int, int]:
    """RGB colour of a body (grey for the static body, white for free features)."""
    if body_id < 0:
        return (255, 255, 255)
    return _PALETTE[body_id % len(_PALETTE)]


def draw_overlay(
    rgb: np.ndarray,
    intrinsics: CameraIntrinsics,
    T_c0_ck: np.ndarray,
    features: FeatureSet,
    feature_body: Mapping[int, int],
    joints: Sequence[JointState],
    axis_length: float = 0.3,
) -> np.ndarray:
    """The colour frame (H, W, 3) RGB, features coloured by body, in-tree joint axes drawn."""
    import cv2

    img = np.ascontiguousarray(rgb.copy())
    for fid, (u, v) in zip(features.ids, features.pixels, strict=True):
        cv2.circle(img, (int(round(u)), int(round(v))), 3,
                   body_colour(feature_body.get(int(fid), -1)), -1, cv2.LINE_AA)
    T_ck_c0 = se3.inverse(T_c0_ck)
    for j in joints:
        if not j.in_tree or j.axis is None or j.point is None:
            continue
        a = np.asarray(j.axis, float)
        p = np.asarray(j.point, float)
        ends = se3.transform_points(T_ck_c0, np.stack([p - axis_length * a, p + axis_length * a]))
        if np.any(ends[:, 2] <= 0.05):
            continue
        uv = intrinsics.project(ends)
        colour = (255, 255, 0) if j.type == "revolute" else (0, 255, 255)
        (u0, v0), (u1, v1) = uv
        cv2.arrowedLine(img, (int(u0), int(v0)), (int(u1), int(v1)), colour, 2, cv2.LINE_AA,
                        tipLength=0.08)
        cv2.putText(img, f"{j.parent}-{j.child} {j.type}", (int(u1) + 4, int(v1)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
    return img


def _png_atomic(path: Path, rgb: np.ndarray) -> None:
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError(f"could not encode {path}")
    _bytes_atomic(path, buf.tobytes())


def _bytes_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_overlay(path: str | Path, *args, **kwargs) -> None:
    """Write ``draw_overlay(*args, **kwargs)`` as a PNG atomically."""
    _png_atomic(Path(path), draw_overlay(*args, **kwargs))


def write_joints_plot(
    path: str | Path,
    history: Mapping[tuple[int, int], Sequence[tuple[int, dict[str, float], float]]],
) -> None:
    """joints.png: per joint, type probabilities and joint value over the frames.

    Args:
        path: the PNG to write.
        history: (parent, child) -> [(frame, probabilities, value), ...].
    """
    import matplotlib

    matplotlib.use("Agg")
    import io

    import matplotlib.pyplot as plt

    pairs = sorted(history)
    n = max(1, len(pairs))
    fig, axes = plt.subplots(n, 2, figsize=(11, 2.6 * n), squeeze=False)
    for row, pair in enumerate(pairs):
        rows = history[pair]
        frames = [r[0] for r in rows]
        ax_p, ax_v = axes[row]
        for t in JOINT_TYPES:
            ax_p.plot(frames, [r[1].get(t, 0.0) for r in rows], label=t)
        ax_p.set_ylim(-0.02, 1.02)
        ax_p.set_ylabel(f"{pair[0]}-{pair[1]}\nprobability")
        ax_v.plot(frames, [r[2] for r in rows], color="k")
        ax_v.set_ylabel("value (m or rad)")
        if row == 0:
            ax_p.legend(loc="center left", fontsize=8)
            ax_p.set_title("joint type probabilities")
            ax_v.set_title("joint value")
    if not pairs:
        axes[0, 0].text(0.5, 0.5, "no joints evaluated", ha="center", va="center")
    for ax in axes[-1]:
        ax.set_xlabel("frame")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    _bytes_atomic(Path(path), buf.getvalue())
