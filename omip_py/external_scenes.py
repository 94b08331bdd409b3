"""Scene folders with exact ground truth in the ``gt.json`` / ``labels.npz`` layout, and the
scoring of a run's output folder against them.

A scene folder holds one recording (``NAME.bag``, ``.mcap`` or ``.db3``), ``gt.json`` and
``labels.npz``:

- ``gt.json`` (geometry in ``camera0``, metres and radians): ``parts`` (a list of part names whose
  index is the label id, or a mapping name -> label id; 0 is the static scene), ``ignore_label``
  (an occluder to leave out, e.g. a hand), ``joints`` (per joint ``parent`` and ``child`` part
  names, ``type``, ``onset`` (first frame of motion), ``values`` (joint value per frame), ``axis``
  and ``point`` at the last frame: for a revolute joint a point on the hinge at the child's
  middle, for a prismatic one the child's centre), ``stamps``;
- ``labels.npz``: ``frames`` (the labelled frame indices), ``labels`` (part-id images for them,
  (L, H, W)), ``parts`` (names).

The score, from the run's ``features.csv``, ``result.json`` and ``timeline.jsonl``: each feature
votes for the part under its pixel on the labelled frame nearest the last processed frame; a body
maps to its majority part. A joint is found when an estimated joint links a body of the true
parent and a body of the true child with the right type. Axis error: the sign-free angle between
the axes; axis position error (revolute): the distance from the true hinge point to the estimated
axis line; value error: against the change of ``values`` over the recording; latency: frames from
``onset`` until the type stays right and the online axis stays within 5 degrees; segmentation:
mean F-measure over the parts with Hungarian matching of bodies to parts over every labelled
feature, a free feature (no body) counting as a miss of its part.

``write_scene_folder`` writes a synthetic recording's ground truth in this layout, so that the
scorer is tested, and can be run, on scenes whose truth is known exactly.
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from omip_py.errors import InputError
from omip_py.evaluation import axis_error_deg, nearest_point_on_line

__all__ = [
    "ExternalJoint",
    "ExternalScene",
    "ExternalJointScore",
    "ExternalReport",
    "find_scene_folders",
    "load_scene",
    "score_run",
    "write_scene_folder",
    "format_external",
    "LATENCY_AXIS_DEG",
]

LATENCY_AXIS_DEG = 5.0
"""The joint counts as right, for the latency, once its online axis is within this."""
_RECORDING_SUFFIXES = (".bag", ".mcap", ".db3")


@dataclass(frozen=True)
class ExternalJoint:
    """One true joint of a scene folder.

    Attributes:
        parent, child: part label ids.
        type: 'prismatic', 'revolute' (or another type, scored by type only).
        axis: unit axis (3,) in camera0 at the last frame, or None.
        point: (3,) the hinge point at the child's middle (revolute) or the child's centre.
        values: (F,) joint value per frame.
        onset: first frame of motion.
    """

    parent: int
    child: int
    type: str
    axis: np.ndarray | None
    point: np.ndarray | None
    values: np.ndarray
    onset: int


@dataclass(frozen=True)
class ExternalScene:
    """A scene folder's ground truth.

    Attributes:
        name: the folder's name.
        recording: the recording in it.
        part_names: name per label id.
        ignore_label: label of an occluder left out of every score (None if none).
        joints: the true joints.
        label_frames: (L,) labelled frame indices.
        labels: (L, H, W) part-id images.
    """

    name: str
    recording: Path
    part_names: tuple[str, ...]
    ignore_label: int | None
    joints: tuple[ExternalJoint, ...]
    label_frames: np.ndarray
    labels: np.ndarray


@dataclass
class ExternalJointScore:
    """One true joint scored against a run."""

    parent: str
    child: str
    true_type: str
    est_type: str | None = None
    found: bool = False
    in_tree: bool = False
    axis_err_deg: float | None = None
    axis_err_online_deg: float | None = None
    axis_pos_err_mm: float | None = None
    value_err: float | None = None
    latency_frames: int | None = None


@dataclass
class ExternalReport:
    """A scene folder's score.

    Attributes:
        scene: the folder's name.
        frames: frames processed.
        joints: per true joint its score.
        f_measure: mean segmentation F-measure over the parts (free features are misses).
        f_per_part: part name -> its F-measure.
        moving_bodies: bodies other than the static one at the end.
        fps: frames per second of the run (its own whole-run figure).
    """

    scene: str
    frames: int
    joints: list[ExternalJointScore]
    f_measure: float | None
    f_per_part: dict[str, float] = field(default_factory=dict)
    moving_bodies: int = 0
    fps: float | None = None

    @property
    def passed(self) -> bool:
        """The bar: every joint found with axis within 2 degrees, a revolute axis within 1 cm,
        latency at most 40 frames, and segmentation F at least 0.85."""
        ok = self.f_measure is not None and self.f_measure >= 0.85
        for j in self.joints:
            ok &= j.found and j.latency_frames is not None and j.latency_frames <= 40
            if j.true_type in ("prismatic", "revolute"):
                ok &= j.axis_err_deg is not None and j.axis_err_deg <= 2.0
            if j.true_type == "revolute":
                ok &= j.axis_pos_err_mm is not None and j.axis_pos_err_mm <= 10.0
        return bool(ok)


def find_scene_folders(root: str | Path) -> list[Path]:
    """The scene folders under ``root`` (``root`` itself if it is one), sorted by name.

    Raises:
        InputError: ``root`` is not a folder, or holds no scene folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root} is not a folder of scenes (gt.json, labels.npz, a recording)")
    if (root / "gt.json").is_file():
        return [root]
    found = sorted(p for p in root.iterdir() if p.is_dir() and (p / "gt.json").is_file())
    if not found:
        raise InputError(f"no scene folder (with gt.json and labels.npz) under {root}")
    return found


def _part_names(parts) -> tuple[str, ...]:
    if isinstance(parts, dict):
        names = [""] * (max(parts.values()) + 1)
        for name, label in parts.items():
            names[int(label)] = name
        return tuple(names)
    return tuple(str(p) for p in parts)


def load_scene(folder: str | Path) -> ExternalScene:
    """Read a scene folder's ground truth.

    Raises:
        InputError: gt.json, labels.npz or the recording is missing or malformed.
    """
    folder = Path(folder)
    recordings = sorted(p for p in folder.iterdir() if p.suffix in _RECORDING_SUFFIXES)
    if not recordings:
        raise InputError(f"no recording ({', '.join(_RECORDING_SUFFIXES)}) in {folder}")
    try:
        gt = json.loads((folder / "gt.json").read_text())
        names = _part_names(gt["parts"])
        index = {n: i for i, n in enumerate(names)}
        joints = tuple(
            ExternalJoint(
                parent=index[j["parent"]], child=index[j["child"]], type=j["type"],
                axis=None if j.get("axis") is None else _unit(j["axis"]),
                point=None if j.get("point") is None else np.asarray(j["point"], dtype=float),
                values=np.asarray(j["values"], dtype=float), onset=int(j["onset"]),
            )
            for j in gt["joints"]
        )
        with np.load(folder / "labels.npz") as z:
            label_frames = np.asarray(z["frames"], dtype=np.int64)
            labels = np.asarray(z["labels"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise InputError(f"malformed scene folder {folder}: {err}") from err
    ignore = gt.get("ignore_label")
    return ExternalScene(folder.name, recordings[0], names,
                         None if ignore is None else int(ignore), joints, label_frames, labels)


def _unit(v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


def _read_features(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) and body ids (N,) of a features.csv."""
    uv, body = [], []
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            uv.append((float(row["u"]), float(row["v"])))
            body.append(int(row["body"]))
    return np.asarray(uv, dtype=float).reshape(-1, 2), np.asarray(body, dtype=np.int64)


def _pair(joints: list[dict], parent_bodies: set[int], child_bodies: set[int]) -> list[dict]:
    return [j for j in joints
            if (j["parent"] in parent_bodies and j["child"] in child_bodies)
            or (j["parent"] in child_bodies and j["child"] in parent_bodies)]


def _point_line_distance(point: np.ndarray, line_point, line_axis) -> float:
    q = nearest_point_on_line(point, np.asarray(line_point, float), np.asarray(line_axis, float))
    return float(np.linalg.norm(point - q))


def score_run(scene: ExternalScene, out_dir: str | Path) -> ExternalReport:
    """Score a run's output folder (``omip-py run --out``) against a scene folder's truth.

    Raises:
        InputError: the output folder lacks result.json, features.csv or timeline.jsonl.
    """
    from omip_py.levels.segmentation.metrics import segmentation_scores

    out_dir = Path(out_dir)
    try:
        result = json.loads((out_dir / "result.json").read_text())
        uv, body = _read_features(out_dir / "features.csv")
        timeline = [json.loads(line) for line in
                    (out_dir / "timeline.jsonl").read_text().splitlines() if line.strip()]
    except (OSError, ValueError, KeyError) as err:
        raise InputError(f"{out_dir} is not a complete omip-py output folder: {err}") from err
    last = int(timeline[-1]["frame"]) if timeline else int(result["frames_processed"]) - 1
    li = int(np.argmin(np.abs(scene.label_frames - last)))
    image = scene.labels[li]
    h, w = image.shape
    px = np.round(uv).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    part = np.full(len(body), -1, dtype=np.int64)
    part[inside] = image[px[inside, 1], px[inside, 0]]
    keep = inside & (part >= 0) & (part < len(scene.part_names))
    if scene.ignore_label is not None:
        keep &= part != scene.ignore_label
    part, body = part[keep], body[keep]

    votes: dict[int, Counter] = {}
    for b, p in zip(body, part, strict=True):
        if b >= 0:
            votes.setdefault(int(b), Counter())[int(p)] += 1
    body_part = {b: c.most_common(1)[0][0] for b, c in votes.items()}
    bodies_of: dict[int, set[int]] = {}
    for b, p in body_part.items():
        bodies_of.setdefault(p, set()).add(b)

    f_measure, f_per_part = None, {}
    if len(part):
        s = segmentation_scores(part, body)
        f_measure = s["mean_f_measure"]
        f_per_part = {scene.part_names[t]: f for t, f in
                      zip(s["true_segments"], s["f_measure"], strict=True)}

    scores = []
    for jt in scene.joints:
        rep = ExternalJointScore(scene.part_names[jt.parent], scene.part_names[jt.child],
                                 jt.type)
        scores.append(rep)
        pb, cb = bodies_of.get(jt.parent, set()), bodies_of.get(jt.child, set())
        candidates = _pair(result.get("joints", []), pb, cb)
        if not candidates:
            continue
        right = [j for j in candidates if j["type"] == jt.type]
        est = max(right or candidates, key=lambda j: (bool(j.get("in_tree")),
                                                     j["probabilities"].get(j["type"], 0.0)))
        rep.est_type, rep.in_tree = est["type"], bool(est.get("in_tree"))
        rep.found = est["type"] == jt.type
        if rep.found and jt.axis is not None and est.get("axis") is not None:
            rep.axis_err_deg = axis_error_deg(est["axis"], jt.axis)
            online = est.get("online") or {}
            if online.get("axis") is not None:
                rep.axis_err_online_deg = axis_error_deg(online["axis"], jt.axis)
            if jt.type == "revolute" and est.get("point") is not None and jt.point is not None:
                rep.axis_pos_err_mm = 1e3 * _point_line_distance(jt.point, est["point"],
                                                                 est["axis"])
        if rep.found and est.get("value") is not None:
            change = float(jt.values[min(last, len(jt.values) - 1)] - jt.values[0])
            rep.value_err = abs(abs(float(est["value"])) - abs(change))
        if rep.found:
            rep.latency_frames = _latency(timeline, pb, cb, jt)
    timing = result.get("timing") or {}
    return ExternalReport(
        scene=scene.name, frames=int(result.get("frames_processed", len(timeline))),
        joints=scores, f_measure=f_measure, f_per_part=f_per_part,
        moving_bodies=len([b for b in result.get("bodies", []) if not b.get("static")]),
        fps=timing.get("fps"),
    )


def _latency(timeline: list[dict], pb: set[int], cb: set[int], jt: ExternalJoint) -> int | None:
    """Frames from the onset until the type stays right and the online axis within 5 deg."""
    first_ok = None
    for line in timeline:
        k = int(line["frame"])
        ok = False
        for j in _pair(line.get("joints", []), pb, cb):
            if j["type"] != jt.type:
                continue
            if jt.axis is None:
                ok = True
                break
            axis = (j.get("online") or {}).get("axis") or j.get("axis")
            if axis is not None and axis_error_deg(axis, jt.axis) <= LATENCY_AXIS_DEG:
                ok = True
                break
        if ok and first_ok is None:
            first_ok = k
        elif not ok:
            first_ok = None
    return None if first_ok is None else max(0, first_ok - jt.onset)


def write_scene_folder(recording: str | Path, folder: str | Path) -> Path:
    """Write a synthetic recording's ground truth as a scene folder (gt.json, labels.npz) and
    link the recording into it.

    Only joints whose parent is the static part are written (their axis at the last frame is
    their axis at frame 0). Label images keep the part index; the occluding hand becomes the
    ignore label 255 and pixels without a surface 254.

    Args:
        recording: a recording written by ``omip-py synth`` (its ``.truth`` folder beside it).
        folder: the scene folder to create.

    Returns:
        The folder.
    """
    from omip_py.synth import NO_LABEL, OCCLUDER_LABEL, load_truth, read_labels

    recording = Path(recording)
    truth = load_truth(recording)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    link = folder / recording.name
    if not link.exists():
        link.symlink_to(recording.resolve())
    joints = []
    for j in truth.joints:
        if j.parent != 0:
            continue
        joints.append({
            "parent": truth.part_names[j.parent], "child": truth.part_names[j.child],
            "type": j.type, "onset": int(j.onset), "values": j.values.tolist(),
            "axis": None if j.axis is None else j.axis.tolist(),
            "point": None if j.point is None else j.point.tolist(),
        })
    gt = {"scene": truth.scene, "n_frames": truth.n_frames, "parts": list(truth.part_names),
          "ignore_label": 255, "joints": joints, "stamps": truth.stamps.tolist(),
          "camera": truth.T_c0_ck.tolist()}
    (folder / "gt.json").write_text(json.dumps(gt))
    frames = np.asarray(truth.label_frames, dtype=np.int64)
    images = []
    for k in frames:
        lab = read_labels(recording, int(k)).astype(np.int64)
        out = lab.copy()
        out[lab == OCCLUDER_LABEL] = 255
        out[lab == NO_LABEL] = 254
        images.append(out.astype(np.uint8))
    np.savez_compressed(folder / "labels.npz", frames=frames, labels=np.stack(images),
                        parts=np.array(truth.part_names))
    return folder


def _num(v, digits: int) -> str:
    if v is None:
        return "-"
    return f"{v:.{digits}f}" if digits else str(int(v))


def format_external(reports: list[ExternalReport]) -> str:
    """One table of the scene folders, a row per true joint."""
    out = ["== external scenes (camera estimated)",
           "   scene            joint              true        est         axis deg (online)"
           "  pos mm  value err  latency  seg F (parts)              fps    bar"]
    for r in reports:
        parts = ", ".join(f"{k} {v:.2f}" for k, v in r.f_per_part.items())
        for j in r.joints or [ExternalJointScore("-", "-", "-")]:
            out.append(
                f"   {r.scene:16s} {j.parent + '-' + j.child:18s} {j.true_type:10s}  "
                f"{str(j.est_type):10s}  {_num(j.axis_err_deg, 2):>6s} "
                f"({_num(j.axis_err_online_deg, 2):>5s})  {_num(j.axis_pos_err_mm, 1):>6s}  "
                f"{_num(j.value_err, 3):>9s}  {_num(j.latency_frames, 0):>7s}  "
                f"{_num(r.f_measure, 3):>5s} ({parts:18s})  {_num(r.fps, 1):>5s}  "
                f"{'PASS' if r.passed else 'FAIL'}")
    out.append(f"   {sum(r.passed for r in reports)} of {len(reports)} scenes meet the bar "
               f"(joint found, axis <= 2 deg, hinge <= 1 cm, latency <= 40 frames, F >= 0.85)")
    return "\n".join(out)
