"""Ground truth of a synthetic scene, and where it is stored beside a recording.

Layout beside a recording ``PATH`` (a ``.bag`` file, an ``.mcap`` or ``.db3`` file, a ROS2 bag
folder or a TUM folder; a trailing slash is ignored)::

    PATH.truth/
        truth.json          SceneTruth.to_json(): parts, joints, per-frame poses, stamps
        labels/000000.png   per-frame label images (16-bit PNG) for the frames in
        labels/000010.png   truth.json's "label_frames" (every 10th frame and the last)
        ...

A label PNG stores the int16 label image bit for bit as uint16: part index >= 0, ``NO_LABEL``
(-1) where no surface was hit, ``OCCLUDER_LABEL`` (-2) on the hand. ``read_labels`` undoes it.

Frames: everything geometric is in ``camera0``, the optical frame of the first camera frame.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omip_py.errors import InputError
from omip_py.estimator import CameraIntrinsics
from omip_py.synth.kinematics import SceneMotion, scene_motion
from omip_py.synth.options import SynthOptions
from omip_py.synth.scenes import ROOM_BOXES, SceneSpec, get_scene

__all__ = [
    "JointTruth",
    "SceneTruth",
    "scene_truth",
    "truth_from_motion",
    "load_truth",
    "truth_dir",
    "write_truth",
    "write_labels",
    "read_labels",
    "NO_LABEL",
    "OCCLUDER_LABEL",
    "SCHEMA",
]

SCHEMA = "omip-py/synth-truth/1"
NO_LABEL = -1
OCCLUDER_LABEL = -2


@dataclass(frozen=True)
class JointTruth:
    """One true joint of a scene, in camera0.

    Attributes:
        parent, child: part indices.
        type: 'prismatic', 'revolute' or 'disconnected'.
        axis: unit axis (3,) in camera0 at frame 0, oriented so that values are >= 0 (None for
            'disconnected').
        point: a point (3,) on the axis in camera0 at frame 0: for a revolute joint the point of
            the axis nearest the child's centre, for a prismatic one the child's centre (None for
            'disconnected').
        values: (F,) joint value per frame relative to frame 0 (m or rad); for 'disconnected' the
            distance the child's centre has moved (m).
        onset: first frame at which the child has moved relative to its parent.
    """

    parent: int
    child: int
    type: str
    axis: np.ndarray | None
    point: np.ndarray | None
    values: np.ndarray
    onset: int


@dataclass(frozen=True)
class SceneTruth:
    """Exact ground truth of a synthetic sequence.

    Attributes:
        scene: scene name.
        options: the SynthOptions used.
        part_names: name per part; part 0 is the static environment.
        static: (P,) bool, True for the static part.
        joints: one JointTruth per non-static part (parents before children).
        T_c0_part: (P, F, 4, 4) motion of each part's frame at frame k relative to frame 0, in
            camera0 coordinates: identity at frame 0, and a point x of the part at frame 0 (in
            camera0) is at ``T_c0_part[i, k] @ x`` at frame k (the convention of
            ``omip_py.estimator.BodyState.pose``).
        T_c0_ck: (F, 4, 4) camera pose per frame in camera0.
        stamps: (F,) seconds.
        centers: (P, 3) centre of each part's main box in camera0 at frame 0 (for the static
            part, of the carcass the moving parts hang on).
        hand_present: (F,) bool, True where the occluding hand is in view-able scene.
        T_c0_hand: (F, 4, 4) pose of the hand's frame in camera0.
        label_frames: frames with a stored label image (empty until rendered).
    """

    scene: str
    options: SynthOptions
    part_names: tuple[str, ...]
    static: np.ndarray
    joints: tuple[JointTruth, ...]
    T_c0_part: np.ndarray
    T_c0_ck: np.ndarray
    stamps: np.ndarray
    centers: np.ndarray
    hand_present: np.ndarray
    T_c0_hand: np.ndarray
    label_frames: tuple[int, ...] = ()

    @property
    def n_frames(self) -> int:
        return int(self.stamps.shape[0])

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.options.intrinsics

    def part_index(self, name: str) -> int:
        """Index of a part by name (KeyError if none)."""
        try:
            return self.part_names.index(name)
        except ValueError:
            raise KeyError(name) from None

    def joint_of(self, child: int | str) -> JointTruth:
        """The joint whose child is a part (index or name)."""
        if isinstance(child, str):
            child = self.part_index(child)
        for j in self.joints:
            if j.child == child:
                return j
        raise KeyError(child)

    def to_json(self) -> str:
        """The truth as a JSON document (schema ``omip-py/synth-truth/1``)."""
        doc = {
            "schema": SCHEMA,
            "scene": self.scene,
            "options": self.options.to_dict(),
            "frame": "camera0",
            "intrinsics": {"fx": self.intrinsics.fx, "fy": self.intrinsics.fy,
                           "cx": self.intrinsics.cx, "cy": self.intrinsics.cy,
                           "width": self.intrinsics.width, "height": self.intrinsics.height},
            "labels": {"none": NO_LABEL, "occluder": OCCLUDER_LABEL},
            "parts": [
                {"index": i, "name": n, "static": bool(s), "center": self.centers[i].tolist()}
                for i, (n, s) in enumerate(zip(self.part_names, self.static, strict=True))
            ],
            "joints": [
                {
                    "parent": j.parent,
                    "child": j.child,
                    "type": j.type,
                    "axis": None if j.axis is None else j.axis.tolist(),
                    "point": None if j.point is None else j.point.tolist(),
                    "onset": j.onset,
                    "values": j.values.tolist(),
                }
                for j in self.joints
            ],
            "stamps": self.stamps.tolist(),
            "camera_poses": self.T_c0_ck.tolist(),
            "part_poses": self.T_c0_part.tolist(),
            "hand_present": self.hand_present.astype(int).tolist(),
            "hand_poses": self.T_c0_hand.tolist(),
            "label_frames": list(self.label_frames),
        }
        return json.dumps(doc)

    @staticmethod
    def from_json(text: str) -> SceneTruth:
        """Parse ``to_json``'s document.

        Raises:
            InputError: not a truth document of this schema.
        """
        try:
            doc = json.loads(text)
            if doc.get("schema") != SCHEMA:
                raise InputError(f"not an omip-py synthetic ground truth (schema {SCHEMA})")
            joints = tuple(
                JointTruth(
                    j["parent"], j["child"], j["type"],
                    None if j["axis"] is None else np.asarray(j["axis"], dtype=float),
                    None if j["point"] is None else np.asarray(j["point"], dtype=float),
                    np.asarray(j["values"], dtype=float), int(j["onset"]),
                )
                for j in doc["joints"]
            )
            return SceneTruth(
                scene=doc["scene"],
                options=SynthOptions.from_dict(doc["options"]),
                part_names=tuple(p["name"] for p in doc["parts"]),
                static=np.array([p["static"] for p in doc["parts"]], dtype=bool),
                joints=joints,
                T_c0_part=np.asarray(doc["part_poses"], dtype=float).reshape(
                    len(doc["parts"]), -1, 4, 4),
                T_c0_ck=np.asarray(doc["camera_poses"], dtype=float).reshape(-1, 4, 4),
                stamps=np.asarray(doc["stamps"], dtype=float),
                centers=np.asarray([p["center"] for p in doc["parts"]], dtype=float),
                hand_present=np.asarray(doc["hand_present"], dtype=bool),
                T_c0_hand=np.asarray(doc["hand_poses"], dtype=float).reshape(-1, 4, 4),
                label_frames=tuple(int(k) for k in doc["label_frames"]),
            )
        except InputError:
            raise
        except (ValueError, KeyError, TypeError) as err:
            raise InputError(f"malformed synthetic ground truth: {err}") from err


def _onset(values: np.ndarray, tol: float = 1e-9) -> int:
    moved = np.nonzero(np.abs(values - values[0]) > tol)[0]
    return int(moved[0]) if moved.size else len(values)


def truth_from_motion(scene: SceneSpec, options: SynthOptions, motion: SceneMotion) -> SceneTruth:
    """The ground truth of a scene from its computed motion."""
    T_c0_w = np.linalg.inv(motion.T_w_c0)
    R_c0_w, t_c0_w = T_c0_w[:3, :3], T_c0_w[:3, 3]
    # A part's centre is that of its main box; for the static part, of the object's carcass.
    centers_w = np.array(
        [(p.boxes[min(len(ROOM_BOXES), len(p.boxes) - 1)] if i == 0 else p.boxes[0]).center
         for i, p in enumerate(scene.parts)]
    )
    centers = centers_w @ R_c0_w.T + t_c0_w
    joints = []
    for i, part in enumerate(scene.parts):
        if part.joint is None:
            continue
        j = part.joint
        values = motion.values[i]
        axis = point = None
        if j.type != "disconnected":
            axis = R_c0_w @ np.asarray(j.axis, dtype=float)
            axis /= np.linalg.norm(axis)
            if j.type == "revolute":
                p = R_c0_w @ np.asarray(j.point, dtype=float) + t_c0_w
                point = p + axis * float(axis @ (centers[i] - p))
            else:
                point = centers[i].copy()
            onset = _onset(values)
        else:
            moved = np.abs(motion.T_w_part[i] - motion.T_w_part[i, :1]).max(axis=(1, 2))
            onset = _onset(moved)
        joints.append(JointTruth(part.parent, i, j.type, axis, point, values, onset))
    return SceneTruth(
        scene=scene.name,
        options=options,
        part_names=scene.part_names,
        static=np.array([p.joint is None for p in scene.parts], dtype=bool),
        joints=tuple(joints),
        T_c0_part=motion.T_c0_part,
        T_c0_ck=motion.T_c0_ck,
        stamps=motion.timeline.stamps,
        centers=centers,
        hand_present=motion.hand_present,
        T_c0_hand=T_c0_w[None] @ motion.T_w_hand,
    )


def scene_truth(name: str, options: SynthOptions | None = None) -> SceneTruth:
    """The analytic ground truth of a scene (no rendering; fast).

    Args:
        name: one of ``list_scenes()``.
        options: the rendering options (frames, seed, camera, ...); defaults if None.

    Returns:
        The SceneTruth (``label_frames`` empty: labels only exist for a rendering).

    Raises:
        UsageError: unknown scene.
    """
    options = options or SynthOptions()
    scene = get_scene(name, options.seed)
    return truth_from_motion(scene, options, scene_motion(scene, options))


def truth_dir(recording: str | os.PathLike) -> Path:
    """The ground-truth folder beside a recording: ``<recording>.truth``."""
    p = str(recording).rstrip("/\\")
    return Path(p + ".truth")


def _resolve_truth_dir(path: str | os.PathLike) -> Path:
    p = Path(path)
    if p.name == "truth.json":
        return p.parent
    if p.name.endswith(".truth"):
        return p
    return truth_dir(p)


def load_truth(recording: str | os.PathLike) -> SceneTruth:
    """The ground truth written beside a synthetic recording.

    Args:
        recording: the recording's path, or its ``.truth`` folder, or the ``truth.json`` itself.

    Returns:
        The SceneTruth, with ``label_frames`` listing the stored label images.

    Raises:
        InputError: no ground truth there, or it is malformed.
    """
    d = _resolve_truth_dir(recording)
    f = d / "truth.json"
    try:
        text = f.read_text()
    except OSError as err:
        raise InputError(
            f"no synthetic ground truth at {f} (it is written by 'omip-py synth' beside the "
            f"recording as <recording>.truth/truth.json)"
        ) from err
    return SceneTruth.from_json(text)


def write_labels(directory: str | os.PathLike, frame: int, labels: np.ndarray) -> Path:
    """Store one label image (H, W) int16 as ``directory/labels/{frame:06d}.png``."""
    import cv2

    out = Path(directory) / "labels"
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{frame:06d}.png"
    tmp = out / f".{frame:06d}.tmp.png"
    if not cv2.imwrite(str(tmp), np.ascontiguousarray(labels.astype(np.int16).view(np.uint16))):
        raise InputError(f"cannot write the label image {path}")
    os.replace(tmp, path)
    return path


def read_labels(recording: str | os.PathLike, frame: int) -> np.ndarray:
    """The stored label image (H, W) int16 of a frame.

    Args:
        recording: the recording's path or its ``.truth`` folder.
        frame: the frame index (one of the truth's ``label_frames``).

    Raises:
        InputError: no label image stored for that frame.
    """
    import cv2

    path = _resolve_truth_dir(recording) / "labels" / f"{frame:06d}.png"
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint16:
        raise InputError(f"no label image for frame {frame} at {path}")
    return img.view(np.int16)


def write_truth(recording: str | os.PathLike, truth: SceneTruth) -> Path:
    """Write ``truth.json`` into the truth folder beside a recording (atomically).

    Returns:
        The truth folder.
    """
    d = truth_dir(recording)
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / ".truth.json.tmp"
    tmp.write_text(truth.to_json())
    os.replace(tmp, d / "truth.json")
    return d
