"""The output folder of a run: every file of docs/contract.md, each written atomically."""

from __future__ import annotations

import json
import os
import tempfile
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omip_py.output.result import joint_to_dict, to_jsonable, write_json_atomic

if TYPE_CHECKING:
    from omip_py.estimator import Frame
    from omip_py.output.video import OverlayVideo
    from omip_py.pipeline import FrameEstimate, Result, Tracker

__all__ = ["OutputWriter"]


class OutputWriter:
    """Streams timeline.jsonl while a run goes on and writes the other files at its end.

    The timeline goes to a temporary file that is renamed into place by ``finish`` (also after an
    interruption), so no file in the folder is ever half-written.
    """

    def __init__(self, out_dir: str | Path, plots: bool = True, video: bool = False) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.plots = plots
        self.video: OverlayVideo | None = None
        if video:
            from omip_py.output.video import OverlayVideo

            self.video = OverlayVideo(self.out_dir / "overlay.mp4")
        fd, self._timeline_tmp = tempfile.mkstemp(
            prefix=".timeline.jsonl.", suffix=".tmp", dir=self.out_dir
        )
        self._timeline = os.fdopen(fd, "w", encoding="utf-8")
        self.history: dict[tuple[int, int], list[tuple[int, dict[str, float], float]]] = (
            defaultdict(list)
        )

    def add_frame(self, est: FrameEstimate, frame: Frame | None = None) -> None:
        """Append one frame to the timeline, to the joint history of the plots and, with a
        video and the frame given, to overlay.mp4."""
        if self.video is not None and frame is not None:
            self.video.add(frame, est)
        line: dict[str, Any] = {
            "frame": est.frame_index,
            "stamp": est.stamp,
            "camera_pose": est.camera_pose,
            "camera_measured": est.bodies.camera_measured,
            "bodies": [{"id": b.id, "pose": b.pose, "in_view": b.in_view}
                       for b in est.bodies.bodies],
            "joints": [joint_to_dict(j) for j in est.joints.joints],
        }
        self._timeline.write(json.dumps(to_jsonable(line), separators=(",", ":")) + "\n")
        for j in est.joints.joints:
            self.history[(j.parent, j.child)].append(
                (est.frame_index, dict(j.probabilities), float(j.value))
            )

    def finish(self, result: Result, tracker: Tracker) -> None:
        """Write result.json, timeline.jsonl, features.csv, model.urdf and the plots."""
        from omip_py.output.features_csv import write_features_csv
        from omip_py.output.urdf import write_urdf

        self._timeline.close()
        os.replace(self._timeline_tmp, self.out_dir / "timeline.jsonl")
        if self.video is not None:
            self.video.close()
        last = tracker.last
        if last is not None:
            write_features_csv(self.out_dir / "features.csv", last.features, last.camera_pose,
                               last.bodies.feature_body)
        poses = {b.id: b.pose for b in result.bodies}
        write_urdf(self.out_dir / "model.urdf", [b.id for b in result.bodies], result.joints,
                   poses)
        if self.plots and last is not None and tracker.last_frame is not None:
            from omip_py.output.plots import write_joints_plot, write_overlay

            frame = tracker.last_frame
            write_overlay(self.out_dir / "overlay.png", frame.rgb, frame.intrinsics,
                          last.camera_pose, last.features, last.bodies.feature_body,
                          result.joints)
            write_joints_plot(self.out_dir / "joints.png", self.history)
        # result.json last: its presence means every other file is in place
        write_json_atomic(self.out_dir / "result.json", result.to_dict())
