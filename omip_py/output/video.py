"""overlay.mp4: every frame with its features coloured by body, the in-tree joint axes and their
values, and the kinematic tree in a corner.

Written with OpenCV's ``VideoWriter`` (``mp4v``); where OpenCV has no MP4 encoder, with
``imageio-ffmpeg`` when it is installed. The video goes to a temporary file renamed into place
when it is closed, like every other output file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from omip_py.errors import UsageError
from omip_py.output.plots import body_colour, draw_overlay

if TYPE_CHECKING:
    from omip_py.estimator import Frame, JointState
    from omip_py.pipeline import FrameEstimate

__all__ = ["OverlayVideo", "draw_video_frame", "DEFAULT_FPS"]

DEFAULT_FPS = 30.0
"""Frame rate of the video when the recording's stamps do not give one."""
_TYPE_LETTER = {"rigid": "R", "prismatic": "P", "revolute": "V", "disconnected": "D"}


def draw_video_frame(frame: Frame, est: FrameEstimate) -> np.ndarray:
    """The frame's colour image (H, W, 3) RGB with features, axes, joint values and the tree."""
    import cv2

    joints = list(est.joints.joints)
    img = draw_overlay(frame.rgb, frame.intrinsics, est.camera_pose, est.features,
                       est.bodies.feature_body, joints)
    tree = [j for j in joints if j.in_tree]
    lines = [f"frame {est.frame_index}  bodies {len(est.bodies.bodies)}"]
    for j in tree:
        unit = "rad" if j.type == "revolute" else "m"
        value = f" {j.value:+.3f} {unit}" if j.type in ("revolute", "prismatic") else ""
        lines.append(f"{j.parent}-{j.child} {j.type}{value} "
                     f"p={j.probabilities.get(j.type, 0.0):.2f}")
    for i, text in enumerate(lines):
        y = 16 + 16 * i
        cv2.putText(img, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                    cv2.LINE_AA)
    _draw_tree(img, [b.id for b in est.bodies.bodies], tree)
    return img


def _draw_tree(img: np.ndarray, bodies: list[int], tree: list[JointState]) -> None:
    """The kinematic tree in the bottom-right corner: bodies as discs in their colours, levels
    from the root down, edges labelled with the joint type's letter."""
    import cv2

    H, W = img.shape[:2]
    box_w, box_h = min(200, W // 3), min(120, H // 3)
    x0, y0 = W - box_w - 4, H - box_h - 4
    panel = img[y0:y0 + box_h, x0:x0 + box_w]
    panel[:] = (0.35 * panel).astype(img.dtype)
    children: dict[int, list[tuple[int, str]]] = {}
    for j in tree:
        children.setdefault(j.parent, []).append((j.child, j.type))
    levels: list[list[int]] = [[0]] if 0 in bodies or tree else []
    seen = {0}
    while levels and levels[-1]:
        nxt = [c for p in levels[-1] for c, _ in children.get(p, []) if c not in seen]
        seen.update(nxt)
        if not nxt:
            break
        levels.append(nxt)
    loose = [b for b in bodies if b not in seen]
    pos: dict[int, tuple[int, int]] = {}
    rows = levels + ([loose] if loose else [])
    for r, row in enumerate(rows):
        y = y0 + int((r + 0.5) * box_h / max(len(rows), 1))
        for c, body in enumerate(row):
            pos[body] = (x0 + int((c + 0.5) * box_w / len(row)), y)
    for j in tree:
        if j.parent in pos and j.child in pos:
            (xa, ya), (xb, yb) = pos[j.parent], pos[j.child]
            cv2.line(img, (xa, ya), (xb, yb), (255, 255, 255), 1, cv2.LINE_AA)
            cv2.putText(img, _TYPE_LETTER.get(j.type, "?"), ((xa + xb) // 2 + 4, (ya + yb) // 2),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    for body, (x, y) in pos.items():
        cv2.circle(img, (x, y), 8, body_colour(body), -1, cv2.LINE_AA)
        cv2.putText(img, str(body), (x - 4, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1,
                    cv2.LINE_AA)


class OverlayVideo:
    """overlay.mp4 being written frame by frame.

    The frame rate follows the first two frames' stamps (``DEFAULT_FPS`` when they do not give
    one); the first frame is held until the second arrives.

    Args:
        path: the video to write (``.mp4``).

    Raises:
        UsageError: no MP4 encoder (neither OpenCV's nor imageio-ffmpeg), when the first frames
            are written.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.frames_written = 0
        self.size: tuple[int, int] | None = None
        self.fps: float | None = None
        self._held: tuple[float, np.ndarray] | None = None
        self._writer: Any = None
        self._tmp: str | None = None

    def add(self, frame: Frame, est: FrameEstimate) -> None:
        """Draw and append one frame."""
        img = draw_video_frame(frame, est)
        if self._writer is None:
            if self._held is None:
                self._held = (frame.stamp, img)
                return
            dt = frame.stamp - self._held[0]
            self._open(1.0 / dt if 1 / 240 < dt < 2.0 else DEFAULT_FPS, self._held[1])
            self._write(self._held[1])
            self._held = None
        self._write(img)

    def close(self) -> None:
        """Finish the file and move it into place (a single held frame is written too)."""
        if self._writer is None and self._held is not None:
            self._open(DEFAULT_FPS, self._held[1])
            self._write(self._held[1])
            self._held = None
        if self._writer is None:
            return
        self._writer.close()
        self._writer = None
        assert self._tmp is not None
        os.replace(self._tmp, self.path)

    def _write(self, img: np.ndarray) -> None:
        if self.size is not None and (img.shape[1], img.shape[0]) != self.size:
            img = img[: self.size[1], : self.size[0]]
        self._writer.write(np.ascontiguousarray(img))
        self.frames_written += 1

    def _open(self, fps: float, first: np.ndarray) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=".mp4",
                                         dir=self.path.parent)
        os.close(fd)
        h, w = first.shape[:2]
        # Encoders want even sizes.
        self.size = (w - w % 2, h - h % 2)
        self.fps = float(fps)
        try:
            self._writer = _CvWriter(self._tmp, self.fps, self.size)
        except RuntimeError as cv_err:
            try:
                self._writer = _FfmpegWriter(self._tmp, self.fps, self.size)
            except ImportError as err:
                Path(self._tmp).unlink(missing_ok=True)
                raise UsageError(
                    f"--video: OpenCV cannot write MP4 here ({cv_err}) and imageio-ffmpeg is not "
                    "installed; pip install imageio-ffmpeg, or run without --video"
                ) from err


class _CvWriter:
    """OpenCV's MP4 writer (takes RGB, writes BGR)."""

    def __init__(self, path: str, fps: float, size: tuple[int, int]) -> None:
        import cv2

        self._cv2 = cv2
        self._w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        if not self._w.isOpened():
            raise RuntimeError("cv2.VideoWriter with fourcc mp4v did not open")

    def write(self, rgb: np.ndarray) -> None:
        self._w.write(self._cv2.cvtColor(rgb, self._cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        self._w.release()


class _FfmpegWriter:
    """imageio-ffmpeg's writer (the optional fallback)."""

    def __init__(self, path: str, fps: float, size: tuple[int, int]) -> None:
        import imageio_ffmpeg

        self._gen = imageio_ffmpeg.write_frames(path, size, fps=fps, macro_block_size=1)
        self._gen.send(None)

    def write(self, rgb: np.ndarray) -> None:
        self._gen.send(rgb)

    def close(self) -> None:
        self._gen.close()
