"""The per-frame loop that wires the three levels: predictions go down, measurements go up.

One frame t, in order: level 3 predicts the body poses at t's stamp from its joints; level 2
predicts the features at t from its bodies, taking the kinematic pose for a body whose winning
hypothesis was the kinematic one; level 1 tracks its features into frame t from those predictions;
level 2 corrects every body with them, the kinematic prediction being one of its motion
hypotheses; level 3 corrects every joint filter with the new body poses. The predictions are made
when the frame arrives, for its own stamp, so a dropped frame lengthens the step instead of
leaving level 1 with predictions for a moment that never came. The loop is synchronous and
deterministic; every level is an ``omip_py.estimator.Level``.

Three ways in:
- ``Tracker``: frames one at a time (a live camera);
- ``iter_estimates(path)``: the per-frame estimates of a recording;
- ``run(path)``: the final ``Result`` of a recording, optionally written to an output folder.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from omip_py.config import Config, config_to_dict
from omip_py.estimator import (
    BodyPrediction,
    BodySet,
    BodyState,
    CameraIntrinsics,
    DepthView,
    FeaturePrediction,
    FeatureSet,
    Frame,
    JointSet,
    JointState,
    Level,
)
from omip_py.models import se3

__all__ = ["FrameEstimate", "Result", "Tracker", "iter_estimates", "run"]

LEVELS = ("features", "rigid_bodies", "joints")


def _extend_runs(runs: list[list[int]], k: int) -> None:
    """Add frame ``k`` (after every frame in ``runs``) to runs of consecutive frames [a, b]."""
    if runs and k == runs[-1][1] + 1:
        runs[-1][1] = k
    else:
        runs.append([k, k])


def _format_runs(runs: list[list[int]]) -> str:
    return ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in runs)


def frame_runs(frames: list[int]) -> str:
    """Frame indices (sorted) as runs: ``"61-120, 130, 140-299"``."""
    runs: list[list[int]] = []
    for k in frames:
        _extend_runs(runs, k)
    return _format_runs(runs)


@dataclass(frozen=True)
class FrameEstimate:
    """Everything estimated at one frame.

    Attributes:
        frame_index, stamp: the frame.
        camera_pose: ``T_c0_ck`` (4, 4), the camera in camera0.
        features: level 1's features (camera frame k).
        bodies: level 2's bodies (camera0).
        joints: level 3's joints and tree (camera0, online estimates).
        level_ms: wall-clock milliseconds spent in each level for this frame.
    """

    frame_index: int
    stamp: float
    camera_pose: np.ndarray
    features: FeatureSet
    bodies: BodySet
    joints: JointSet
    level_ms: dict[str, float]

    def joint(self, parent: int, child: int) -> JointState | None:
        """The joint of a pair, or None when the pair was not evaluated."""
        return _find_joint(self.joints.joints, parent, child)


@dataclass
class Result:
    """The final estimate of a run (what result.json holds).

    Attributes:
        input: the input as given.
        complete: False when the recording ended in a truncated tail or the run was interrupted.
        frames_processed: number of frames the loop processed.
        camera_pose: ``T_c0_ck`` at the last frame.
        bodies: the bodies of the model at the last frame, static first: those tracked, and those
            lost from view with their joint known (``BodyState.in_view`` false).
        joints: every evaluated pair, batch-refined where refinement ran.
        online_joints: the same pairs as the online filters estimate them.
        tree_edges: (parent, child) edges of the kinematic tree.
        warnings: every warning of the run (reader and pipeline).
        config: the configuration used.
        timing: wall_s, fps and per_level_ms.
        first_frames: body id -> frame index of the start of its trajectory.
        last_frame: the index of the last processed frame.
    """

    input: str
    complete: bool
    frames_processed: int
    camera_pose: np.ndarray
    bodies: list[BodyState]
    joints: list[JointState]
    online_joints: list[JointState]
    tree_edges: list[tuple[int, int]]
    warnings: list[str]
    config: Config
    timing: dict[str, Any]
    last_frame: int = -1
    extra: dict[str, Any] = field(default_factory=dict)

    def joint(self, parent: int, child: int) -> JointState | None:
        """The reported joint of a pair, or None."""
        return _find_joint(self.joints, parent, child)

    def tree_joints(self) -> list[JointState]:
        """The joints on the edges of the kinematic tree."""
        return [j for j in self.joints if j.in_tree]

    def to_dict(self) -> dict[str, Any]:
        """The result.json document (schema omip-py/result/1)."""
        from omip_py import __version__
        from omip_py.output.result import body_to_dict, joint_to_dict, result_document

        online = {(j.parent, j.child): j for j in self.online_joints}
        return result_document(
            input_path=self.input,
            complete=self.complete,
            frames_processed=self.frames_processed,
            frame="camera0",
            camera_pose=self.camera_pose,
            warnings=self.warnings,
            version=__version__,
            config=config_to_dict(self.config),
            seed=self.config.rigid_bodies.seed,
            bodies=[body_to_dict(b, self.last_frame) for b in self.bodies],
            joints=[joint_to_dict(j, online.get((j.parent, j.child))) for j in self.joints],
            tree_root=0 if self.bodies else None,
            tree_edges=self.tree_edges,
            timing=self.timing,
            **self.extra,
        )


def _find_joint(joints: Iterable[JointState], parent: int, child: int) -> JointState | None:
    for j in joints:
        if (j.parent, j.child) == (parent, child):
            return j
    return None


class Tracker:
    """The whole estimator, fed one frame at a time.

    Example::

        tracker = Tracker()
        for rgb, depth, stamp in camera:
            est = tracker.update(rgb, depth, intrinsics, stamp)
            print([(j.parent, j.child, j.type) for j in est.joints.joints if j.in_tree])
        result = tracker.finish()
    """

    def __init__(self, config: Config | None = None) -> None:
        from omip_py.levels.features import FeatureTracker
        from omip_py.levels.joints import JointLevel
        from omip_py.levels.rigid_bodies import RigidBodyLevel

        self.config = config or Config()
        pc = self.config.pipeline
        self.features = FeatureTracker(self.config.features)
        self.rigid_bodies = RigidBodyLevel(
            self.config.rigid_bodies, self.config.segmentation, static_camera=pc.static_camera
        )
        self.joints = JointLevel(self.config.joints)
        # The loop drives every level through the one interface (checked by mypy).
        self.levels: tuple[
            Level[Frame, FeaturePrediction, FeatureSet, None],
            Level[FeatureSet, BodyPrediction, BodySet, FeaturePrediction],
            Level[BodySet, None, JointSet, BodyPrediction],
        ] = (self.features, self.rigid_bodies, self.joints)
        self.body_prediction: BodyPrediction | None = None
        """Level 3's prediction used at the last frame (None: none, or switched off)."""
        self.feature_prediction: FeaturePrediction | None = None
        """Level 2's feature prediction used at the last frame (None: none, or switched off)."""
        self._T_w_c0: np.ndarray | None = None
        self.frames_processed = 0
        self.level_ms_total = dict.fromkeys(LEVELS, 0.0)
        self.last: FrameEstimate | None = None
        self.last_frame: Frame | None = None
        self.warnings: list[str] = []
        self.camera_unmeasured: list[list[int]] = []
        """Runs [first, last] of the frames whose camera pose was to be estimated and could not
        be (``BodySet``'s ``camera_measured``): a run a loss, however long the stream."""
        self._camera_unmeasured_frames = 0

    def update(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        intrinsics: CameraIntrinsics,
        stamp: float,
        T_world_camera: np.ndarray | None = None,
    ) -> FrameEstimate:
        """Process one live frame (colour (H, W, 3) RGB uint8, depth (H, W) metres, NaN invalid)."""
        depth = np.asarray(depth, dtype=np.float32)
        frame = Frame(self.frames_processed, float(stamp), np.asarray(rgb), depth, intrinsics,
                      T_world_camera)
        return self.step(frame)

    def _camera_pose(self, frame: Frame) -> np.ndarray | None:
        pc = self.config.pipeline
        if pc.static_camera:
            return np.eye(4)
        if frame.T_world_camera is None or not pc.use_tf:
            return None
        if self._T_w_c0 is None:
            self._T_w_c0 = np.asarray(frame.T_world_camera, dtype=float)
        return se3.inverse(self._T_w_c0) @ np.asarray(frame.T_world_camera, dtype=float)

    def _predictions(
        self, stamp: float
    ) -> tuple[BodyPrediction | None, FeaturePrediction | None, float, float]:
        """The predictions handed down for a frame at ``stamp``, made for that very time.

        Level 3 predicts the body poses at ``stamp``; level 2 predicts the features from them (the
        kinematic hypothesis) or, with ``use_joint_prediction`` off, from its own motion models
        alone. Returns the body and feature predictions (None when off or before the first frame)
        and the seconds each level spent on them.
        """
        pc = self.config.pipeline
        if self.frames_processed == 0:
            return None, None, 0.0, 0.0
        t0 = time.perf_counter()
        features, rigid_bodies, joints = self.levels
        body_pred = joints.predict(stamp, None) if pc.use_joint_prediction else None
        t1 = time.perf_counter()
        feat_pred = rigid_bodies.predict(stamp, body_pred) if pc.use_feature_prediction else None
        features.predict(stamp, feat_pred)
        t2 = time.perf_counter()
        return body_pred, feat_pred, t1 - t0, t2 - t1

    def step(self, frame: Frame) -> FrameEstimate:
        """Process one frame through the three levels and return the estimates at it.

        The predictions are made when the frame arrives, for its stamp: after a dropped frame they
        are for the frame that came, not for the one that did not.
        """
        body_pred, feat_pred, s_joints, s_bodies = self._predictions(frame.stamp)
        self.body_prediction, self.feature_prediction = body_pred, feat_pred
        level1, _, level3 = self.levels
        t0 = time.perf_counter()
        features = level1.correct(frame, feat_pred)
        t1 = time.perf_counter()
        # level 2 also takes the camera pose when it is known (TF, or a static camera)
        bodies = self.rigid_bodies.correct(features, body_pred, self._camera_pose(frame),
                                           DepthView(frame.depth, frame.intrinsics))
        t2 = time.perf_counter()
        joints = level3.correct(bodies, None)
        t3 = time.perf_counter()

        ms = {
            "features": 1e3 * (t1 - t0),
            "rigid_bodies": 1e3 * ((t2 - t1) + s_bodies),
            "joints": 1e3 * ((t3 - t2) + s_joints),
        }
        for k, v in ms.items():
            self.level_ms_total[k] += v
        self.frames_processed += 1
        if not bodies.camera_measured:
            _extend_runs(self.camera_unmeasured, frame.index)
            self._camera_unmeasured_frames += 1
        self.last_frame = frame
        self.last = FrameEstimate(frame.index, frame.stamp, bodies.T_c0_ck, features, bodies,
                                  joints, ms)
        return self.last

    def _camera_warning(self) -> list[str]:
        """The warning for the frames whose camera pose could not be measured, if any."""
        runs = self.camera_unmeasured
        if not runs:
            return []
        return [
            f"the camera's pose could not be measured from the static scene at "
            f"{self._camera_unmeasured_frames} of {self.frames_processed} frames "
            f"({_format_runs(runs)}): too few of its features "
            "were in view, and its last motion was carried on, so the poses, axes and values "
            f"after frame {runs[0][0]} may be off; give the recording's TF, or --static-camera "
            "for a camera that does not move, or keep more of the static scene in view"
        ]

    def finish(
        self,
        *,
        refine: bool | None = None,
        input_path: str = "<live>",
        complete: bool = True,
        wall_s: float | None = None,
        warnings: Iterable[str] = (),
    ) -> Result:
        """The final result: batch refinement of the tree joints (unless off) and the summary."""
        online = list(self.joints.online_joints().joints) if self.last else []
        do_refine = self.config.joints.refine if refine is None else refine
        joints = list(self.joints.refine().joints) if (self.last and do_refine) else online
        n = max(self.frames_processed, 1)
        per_level = {k: round(v / n, 3) for k, v in self.level_ms_total.items()}
        wall = float(wall_s) if wall_s is not None else sum(self.level_ms_total.values()) / 1e3
        last = self.last
        return Result(
            input=input_path,
            complete=complete,
            frames_processed=self.frames_processed,
            camera_pose=last.camera_pose if last else np.eye(4),
            bodies=list(last.bodies.bodies) if last else [],
            joints=joints,
            online_joints=online,
            tree_edges=list(last.joints.tree_edges) if last else [],
            warnings=[*warnings, *self.warnings, *self._camera_warning()],
            config=self.config,
            timing={
                "wall_s": round(wall, 3),
                "fps": round(self.frames_processed / wall, 2) if wall > 0 else None,
                "per_level_ms": per_level,
            },
            last_frame=last.frame_index if last else -1,
        )


def iter_estimates(
    path: str | Path | None = None,
    config: Config | None = None,
    *,
    recording: Any = None,
    start: float | None = None,
    duration: float | None = None,
    max_frames: int | None = None,
    **reader_options: Any,
) -> Iterator[FrameEstimate]:
    """The per-frame estimates of a recording, frame by frame.

    Args:
        path: a recording (see ``omip_py.io.open_recording``), None for the bundled sample;
            ignored when ``recording`` is given.
        config: the configuration (defaults when None).
        recording: an already opened recording.
        start, duration, max_frames: the part of the recording to process.
        reader_options: passed to ``open_recording`` (topics, intrinsics).

    Raises:
        InputError: the recording is unreadable or unsuitable.
    """
    tracker = Tracker(config)
    if recording is not None:
        for frame in recording.frames(start=start, duration=duration, max_frames=max_frames):
            yield tracker.step(frame)
        return
    from omip_py.io import open_recording

    with open_recording(sample_path() if path is None else path, **reader_options) as rec:
        for frame in rec.frames(start=start, duration=duration, max_frames=max_frames):
            yield tracker.step(frame)


def run(
    path: str | Path | None = None,
    config: Config | None = None,
    *,
    out_dir: str | Path | None = None,
    plots: bool = True,
    video: bool = False,
    refine: bool | None = None,
    start: float | None = None,
    duration: float | None = None,
    max_frames: int | None = None,
    on_frame: Callable[[FrameEstimate], None] | None = None,
    **reader_options: Any,
) -> Result:
    """Estimate bodies, joints and the kinematic tree of a recording.

    Args:
        path: a ROS1 bag, a ROS2 bag folder/.mcap/.db3 or a TUM folder; None for the bundled sample.
        config: the configuration (defaults when None).
        out_dir: when given, result.json, timeline.jsonl, features.csv, model.urdf and the plots
            are written there (atomically; partial and marked incomplete on interruption).
        plots: write overlay.png and joints.png.
        video: write overlay.mp4 (every frame with its features, axes and tree; needs
            ``out_dir``).
        refine: batch-refine the tree joints (default: ``config.joints.refine``).
        start, duration, max_frames: the part of the recording to process.
        on_frame: called with every frame's estimate (progress display).
        reader_options: topics and intrinsics for ``open_recording``.

    Returns:
        The final Result. A KeyboardInterrupt is re-raised after partial outputs are written.

    Raises:
        InputError: the recording is unreadable or unsuitable.
    """
    from omip_py.io import open_recording
    from omip_py.output.writer import OutputWriter

    if path is None:
        path = sample_path()
    config = config or Config()
    t_start = time.perf_counter()
    tracker = Tracker(config)
    writer: OutputWriter | None = None
    interrupted = False
    with open_recording(path, **reader_options) as rec:
        # The output folder is made once the input has opened: an unreadable input leaves nothing.
        writer = OutputWriter(out_dir, plots=plots, video=video) if out_dir is not None else None
        try:
            for frame in rec.frames(start=start, duration=duration, max_frames=max_frames):
                est = tracker.step(frame)
                if writer:
                    writer.add_frame(est, frame)
                if on_frame:
                    on_frame(est)
        except KeyboardInterrupt:
            interrupted = True
        complete = bool(rec.complete) and not interrupted
        warnings = list(rec.warnings)
    if interrupted:
        warnings.append("interrupted: the results cover the frames processed before the stop")
    result = tracker.finish(
        refine=refine, input_path=str(path), complete=complete,
        wall_s=time.perf_counter() - t_start, warnings=warnings,
    )
    if writer:
        writer.finish(result, tracker)
    if interrupted:
        raise KeyboardInterrupt
    return result


def sample_path() -> Path:
    """The sample recording bundled in data/ (a source checkout or an editable install)."""
    from omip_py.errors import InputError

    root = Path(__file__).resolve().parents[1] / "data" / "sample"
    candidates = sorted(root.glob("*.bag")) + sorted(p for p in root.iterdir() if p.is_dir()) \
        if root.is_dir() else []
    for c in candidates:
        if not c.name.endswith(".truth"):
            return c
    raise InputError(
        f"the bundled sample recording is not in {root}; run from a source checkout of omip-py "
        "or give a recording: omip-py run INPUT"
    )
