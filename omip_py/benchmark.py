"""End-to-end evaluation of the pipeline on the synthetic scenes, and the benchmark table.

``evaluate_scene`` renders a scene (or reads a rendered recording), runs the whole pipeline on it
and measures, against the scene's exact ground truth, what the acceptance bar asks: per true joint
the type, the axis direction error, the axis position error, the joint value error and the latency
from motion onset; per scene the spurious tree joints, the moving bodies found, the segmentation
F-measure, frames/s and milliseconds per level.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from omip_py.config import Config
from omip_py.estimator import JointState
from omip_py.evaluation import BodyMatch, axis_error_deg, axis_position_error, match_bodies
from omip_py.models import se3

__all__ = ["JointReport", "SceneReport", "evaluate_scene", "evaluate_run", "format_reports"]

LATENCY_AXIS_DEG = 5.0
"""A joint counts as found (for the latency) once its type is right and its online axis within
this."""
BAR_AXIS_DEG = 2.0
"""The acceptance bar: axis direction error of the refined and of the online estimate."""
BAR_AXIS_POS_MM = 10.0
"""The acceptance bar: revolute axis position error (refined)."""
BAR_LATENCY_FRAMES = 40
"""The acceptance bar: frames from the motion's onset until the joint stays right."""


@dataclass
class JointReport:
    """One true joint measured against the estimate."""

    parent_part: str
    child_part: str
    true_type: str
    est_type: str | None
    found: bool
    in_tree: bool
    axis_err_deg: float | None = None
    axis_err_online_deg: float | None = None
    axis_pos_err_mm: float | None = None
    value_err: float | None = None
    latency_frames: int | None = None
    probability: float | None = None


@dataclass
class SceneReport:
    """One scene's measures."""

    scene: str
    camera: str
    frames: int
    joints: list[JointReport]
    moving_bodies: int
    spurious: int
    f_measure: float | None
    fps: float
    per_level_ms: dict[str, float]
    lost_tracks: int = 0
    warnings: list[str] = field(default_factory=list)
    camera_source: str = "estimated"
    """Where the run's camera motion came from: 'estimated', 'tf' or 'declared static'."""
    seed: int = 0

    @property
    def passed(self) -> bool:
        """The acceptance bar of the scene: every true joint found (right type, in the tree),
        refined and online axis within ``BAR_AXIS_DEG``, revolute axis position within
        ``BAR_AXIS_POS_MM``, latency within ``BAR_LATENCY_FRAMES``; no spurious body or tree
        joint; no moving body in a scene where nothing moves."""
        ok = self.spurious == 0
        for j in self.joints:
            ok &= j.found
            ok &= j.latency_frames is not None and j.latency_frames <= BAR_LATENCY_FRAMES
            if j.true_type in ("prismatic", "revolute"):
                ok &= j.axis_err_deg is not None and j.axis_err_deg <= BAR_AXIS_DEG
                ok &= (j.axis_err_online_deg is not None
                       and j.axis_err_online_deg <= BAR_AXIS_DEG)
            if j.true_type == "revolute":
                ok &= j.axis_pos_err_mm is not None and j.axis_pos_err_mm <= BAR_AXIS_POS_MM
        if not self.joints:
            ok &= self.moving_bodies == 0
        return bool(ok)


def _pair_joint(joints: Iterable[JointState], a: int, b: int) -> JointState | None:
    for j in joints:
        if {j.parent, j.child} == {a, b}:
            return j
    return None


def feature_labels(features, labels: np.ndarray) -> dict[int, int]:
    """The true label under every feature of a frame (feature id -> label), features off the
    image or on no surface left out (occluders kept: their label says so)."""
    from omip_py.synth import OCCLUDER_LABEL

    h, w = labels.shape
    uv = np.round(features.pixels).astype(int)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    out = {
        int(fid): int(labels[v, u])
        for fid, (u, v), ok in zip(features.ids, uv, inside, strict=True) if ok
    }
    return {k: v for k, v in out.items() if v >= 0 or v == OCCLUDER_LABEL}


def _matches_over_history(result, estimates: list,
                          frame_labels: Mapping[int, Mapping[int, int]],
                          matched: Mapping[int, BodyMatch]) -> dict[int, BodyMatch]:
    """The bodies of the result without a labelled feature at the last frame, matched by every
    feature they held over the labelled frames they were tracked (a part lost from view and kept
    in the model: a door whose face ends at a grazing angle, with no depth on it)."""
    from omip_py.synth import OCCLUDER_LABEL

    wanted = {b.id for b in result.bodies if not b.static and b.id not in matched}
    if not wanted:
        return {}
    # one entry per feature and frame
    held: dict[int, int] = {}
    label: dict[int, int] = {}
    for est in estimates:
        labels = frame_labels.get(est.frame_index)
        if labels is None:
            continue
        for f, b in est.bodies.feature_body.items():
            if b in wanted and f in labels:
                held[len(held)] = b
                label[len(label)] = labels[f]
    found = match_bodies(held, label, ignore_labels=[OCCLUDER_LABEL])
    return {b: m for b, m in found.items() if b in wanted}


def _best_bodies(matches: Mapping[int, BodyMatch], taken: Mapping[int, int]) -> dict[int, int]:
    """Per moving part not in ``taken``, the body that covers it best (most features)."""
    out: dict[int, int] = {}
    best: dict[int, float] = {}
    for body, m in matches.items():
        # the static scene is the static body's: a moving body on it is spurious, and does not
        # take the static part's joints from body 0
        if body == 0 or m.part <= 0 or m.fraction < 0.5 or m.part in taken:
            continue
        if m.n_labelled * m.fraction > best.get(m.part, 0):
            best[m.part] = m.n_labelled * m.fraction
            out[m.part] = body
    return out


def evaluate_run(truth, estimates: list, result, last_labels: np.ndarray, fps: float,
                 frame_labels: Mapping[int, Mapping[int, int]] | None = None) -> SceneReport:
    """Measure one finished run against the scene's ground truth.

    A body is matched to the part most of its features lie on at the last frame; a body without
    a labelled feature then (lost from view, or measured on its depth alone) to the part most of
    the features it held lay on, counted over every frame of ``frame_labels``.

    Args:
        truth: the scene's ``omip_py.synth.SceneTruth``.
        estimates: per-frame ``FrameEstimate`` list (for the latency).
        result: the run's ``Result``.
        last_labels: the ground-truth label image (H, W) of the last processed frame.
        fps: frames per second of the run.
        frame_labels: frame index -> the true label under each feature at that frame
            (``feature_labels``), for the frames whose labels are known; None: the last only.
    """
    from omip_py.levels.segmentation.metrics import segmentation_scores
    from omip_py.synth import OCCLUDER_LABEL

    last = estimates[-1]
    feature_label = feature_labels(last.features, last_labels)
    matches = match_bodies(last.bodies.feature_body, feature_label,
                           ignore_labels=[OCCLUDER_LABEL])
    history = (_matches_over_history(result, estimates, frame_labels, matches)
               if frame_labels else {})
    moving_parts = {j.child for j in truth.joints}
    # The body that covers a part best (most features), per part: by the last frame's features,
    # and by their history (counted over frames, in other units) only for a part that no body
    # holds at the last frame.
    part_body: dict[int, int] = {0: 0}
    part_body.update(_best_bodies(matches, part_body))
    part_body.update(_best_bodies(history, part_body))
    matches.update(history)
    # Spurious: a tree joint whose child is not mostly on a moving part, and every body beyond
    # the one that covers a part best (a part split into two bodies; a body on the static scene).
    spurious_bodies = set()
    for j in result.joints:
        if not j.in_tree:
            continue
        m = matches.get(j.child)
        if m is None or m.part not in moving_parts or m.fraction < 0.5:
            spurious_bodies.add(j.child)
    alive = {b.id for b in result.bodies if not b.static}
    for body, m in matches.items():
        if body in alive and m.part >= 0 and m.fraction >= 0.5 and part_body.get(m.part) != body:
            spurious_bodies.add(body)
    spurious = len(spurious_bodies)

    online = {(j.parent, j.child): j for j in result.online_joints}
    reports = []
    for jt in truth.joints:
        pname, cname = truth.part_names[jt.parent], truth.part_names[jt.child]
        pb, cb = part_body.get(jt.parent), part_body.get(jt.child)
        est = _pair_joint(result.joints, pb, cb) if pb is not None and cb is not None else None
        rep = JointReport(pname, cname, jt.type, est.type if est else None, False, False)
        reports.append(rep)
        if est is None:
            continue
        rep.in_tree = est.in_tree
        rep.probability = float(est.probabilities.get(est.type, 0.0))
        rep.found = est.type == jt.type and (est.in_tree or jt.type == "disconnected")
        k = result.last_frame
        if jt.type in ("prismatic", "revolute") and est.axis is not None and jt.axis is not None:
            # the true axis at the last frame: carried by the parent's motion
            T_parent = truth.T_c0_part[jt.parent, k]
            axis_true = T_parent[:3, :3] @ jt.axis
            point_true = se3.transform_points(T_parent, jt.point[None])[0]
            rep.axis_err_deg = axis_error_deg(est.axis, axis_true)
            on = online.get((est.parent, est.child))
            if on is not None and on.axis is not None:
                rep.axis_err_online_deg = axis_error_deg(on.axis, axis_true)
            if jt.type == "revolute" and est.point is not None:
                child = result.bodies[[b.id for b in result.bodies].index(cb)] \
                    if cb in [b.id for b in result.bodies] else None
                centroid = child.centroid if child is not None else point_true
                rep.axis_pos_err_mm = 1e3 * axis_position_error(
                    point_true, axis_true, centroid, est.point, est.axis)
            rep.value_err = abs(abs(float(est.value)) - abs(float(jt.values[k])))
        rep.latency_frames = _latency(estimates, pb, cb, jt, truth)
    return SceneReport(
        scene=truth.scene, camera=truth.options.camera, frames=result.frames_processed,
        joints=reports, moving_bodies=len([b for b in result.bodies if not b.static]),
        spurious=spurious,
        f_measure=_f_measure(last.bodies.feature_body, feature_label, segmentation_scores,
                             last_labels),
        fps=fps, per_level_ms=dict(result.timing.get("per_level_ms", {})),
        lost_tracks=int(sum(len(e.features.lost_ids) for e in estimates)),
        warnings=list(result.warnings),
    )


#: Share of the image a part must cover on the last frame to be scored by the segmentation even
#: when no feature lies on it.
VISIBLE_PART_SHARE = 0.005


def _f_measure(feature_body, feature_label, scores, labels: np.ndarray | None = None
               ) -> float | None:
    """Mean F-measure over the parts, counted over every feature on a part: a free feature
    (assigned to no body) is a miss of its part, and a part in view (``VISIBLE_PART_SHARE`` of
    the label image) without a single feature scores 0."""
    ids = [f for f in feature_label if feature_label[f] >= 0]
    if not ids:
        return None
    true = np.array([feature_label[f] for f in ids])
    pred = np.array([feature_body.get(f, -1) for f in ids])
    s = scores(true, pred)
    n_parts = len(s["true_segments"])
    if labels is not None:
        visible = {int(p) for p in np.unique(labels) if p >= 0
                   and (labels == p).mean() >= VISIBLE_PART_SHARE}
        n_parts += len(visible - set(s["true_segments"]))
    return float(sum(s["f_measure"]) / n_parts)


def _latency(estimates, pb, cb, jt, truth) -> int | None:
    """Frames from the true onset until the joint stays right (type, axis within 5 degrees)."""
    if pb is None or cb is None:
        return None
    first_ok = None
    for est in estimates:
        k = est.frame_index
        j = _pair_joint(est.joints.joints, pb, cb)
        ok = j is not None and j.type == jt.type
        if ok and jt.axis is not None:
            axis_true = truth.T_c0_part[jt.parent, k][:3, :3] @ jt.axis
            ok = j.axis is not None and axis_error_deg(j.axis, axis_true) <= LATENCY_AXIS_DEG
        if ok and first_ok is None:
            first_ok = k
        elif not ok:
            first_ok = None
    return None if first_ok is None else max(0, first_ok - jt.onset)


def camera_source(config: Config, tf: bool) -> str:
    """How a run gets its camera motion: 'declared static', 'tf' or 'estimated'."""
    if config.pipeline.static_camera:
        return "declared static"
    return "tf" if tf and config.pipeline.use_tf else "estimated"


def evaluate_scene(
    scene: str,
    options=None,
    config: Config | None = None,
    *,
    recording: str | Path | None = None,
    tf: bool = False,
) -> SceneReport:
    """Run the pipeline on a synthetic scene and measure it against its ground truth.

    Args:
        scene: a name of ``omip_py.synth.list_scenes()`` (or a scene family, see
            ``omip_py.synth.scenes.get_scene``).
        options: ``SynthOptions`` of the rendering (ignored with ``recording``).
        config: the pipeline configuration.
        recording: read this rendered recording (with its ``.truth``) instead of rendering in
            memory; frames/s then include decoding.
        tf: hand the true camera poses to the pipeline (in memory: the frames carry them; a
            recording carries them only if it was written with them). Without, the camera is
            estimated, as on a recording from a real camera.

    Returns:
        The SceneReport; its frames/s include ``finish()`` (the batch refinement).
    """
    from omip_py.pipeline import Tracker
    from omip_py.synth import SynthOptions, load_truth, read_labels, render_scene, scene_truth

    config = config or Config()
    if recording is not None and not tf:
        config = with_pipeline(config, use_tf=False)
    tracker = Tracker(config)
    estimates = []
    t0 = time.perf_counter()
    if recording is not None:
        from omip_py.io import open_recording

        truth = load_truth(recording)
        with open_recording(recording) as rec:
            for frame in rec.frames():
                estimates.append(tracker.step(frame))
        labels = read_labels(recording, estimates[-1].frame_index)
    else:
        options = options or SynthOptions()
        truth = scene_truth(scene, options)
        labels = None
        frame_labels = {}
        for frame, ft in render_scene(scene, options, tf=tf):
            estimates.append(tracker.step(frame))
            labels = ft.labels
            frame_labels[ft.index] = feature_labels(estimates[-1].features, labels)
    result = tracker.finish(wall_s=time.perf_counter() - t0, input_path=str(recording or scene))
    wall = time.perf_counter() - t0
    if recording is not None:
        by_frame = {e.frame_index: e for e in estimates}
        frame_labels = {k: feature_labels(by_frame[k].features, read_labels(recording, k))
                        for k in truth.label_frames if k in by_frame}
    report = evaluate_run(truth, estimates, result, labels, len(estimates) / wall, frame_labels)
    report.camera_source = camera_source(config, tf)
    report.seed = truth.options.seed
    return report


def format_reports(reports: list[SceneReport]) -> str:
    """One table per scene, as ``omip-py bench`` prints them."""
    out = []
    for r in reports:
        out.append(f"\n== {r.scene} seed {r.seed} (camera {r.camera}, {r.camera_source}, "
                   f"{r.frames} frames)  {'PASS' if r.passed else 'FAIL'}")
        out.append(f"   moving bodies {r.moving_bodies}, spurious tree joints {r.spurious}, "
                   f"segmentation F {_num(r.f_measure, 3)}, {r.fps:.1f} frames/s, per level ms "
                   + ", ".join(f"{k} {v:.1f}" for k, v in r.per_level_ms.items()))
        out.append("   joint                 true        est         prob   axis deg "
                   "(online)   pos mm   value err   latency")
        for j in r.joints:
            out.append(
                f"   {j.parent_part + '-' + j.child_part:20s}  {j.true_type:10s}  "
                f"{str(j.est_type):10s}  {_num(j.probability, 2):5s}  "
                f"{_num(j.axis_err_deg, 2):>6s} ({_num(j.axis_err_online_deg, 2):>5s})  "
                f"{_num(j.axis_pos_err_mm, 1):>7s}  {_num(j.value_err, 3):>9s}  "
                f"{_num(j.latency_frames, 0):>7s}"
            )
    return "\n".join(out)


def _num(v, digits: int) -> str:
    if v is None:
        return "-"
    return f"{v:.{digits}f}" if digits else str(int(v))


def with_pipeline(config: Config, **changes) -> Config:
    """A copy of ``config`` with pipeline settings changed (ablations)."""
    return dataclasses.replace(config, pipeline=dataclasses.replace(config.pipeline, **changes))
