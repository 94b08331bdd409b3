"""The data exchanged between the levels, and the small protocol every level implements.

Each level is a recursive estimator (``Level``): ``correct`` takes the measurement from the level
below and the level above's prediction of this level's state for the same moment, and returns the
level's state; ``predict`` returns this level's prediction of the level below's state at a given
stamp. Predictions go down, measurements go up.

Every array documents its shape. Frames follow ``omip_py.models.se3``: level 1 works in the current
camera frame k; level 2 and above work in ``camera0``, the first camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, TypeVar

import numpy as np

__all__ = [
    "CameraIntrinsics",
    "Frame",
    "FeatureSet",
    "FeaturePrediction",
    "BodyState",
    "BodySet",
    "BodyPrediction",
    "JointState",
    "JointSet",
    "Level",
    "JOINT_TYPES",
]

JOINT_TYPES = ("rigid", "prismatic", "revolute", "disconnected")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an undistorted image, OpenCV convention (pixel centres at integers)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of camera-frame points (N, 3); NaN where z <= 0."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        z = points[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * points[:, 0] / z + self.cx
            v = self.fy * points[:, 1] / z + self.cy
        uv = np.stack([u, v], axis=1)
        uv[z <= 0] = np.nan
        return uv

    def backproject(self, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) of pixels (N, 2) at depths (N,)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        z = np.asarray(z, dtype=float).reshape(-1)
        x = (uv[:, 0] - self.cx) / self.fx * z
        y = (uv[:, 1] - self.cy) / self.fy * z
        return np.stack([x, y, z], axis=1)

    def scaled(self, width: int, height: int) -> CameraIntrinsics:
        """The same camera at another resolution (pixel-centre convention kept)."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            width,
            height,
        )


@dataclass(frozen=True)
class Frame:
    """One RGB-D frame as every reader yields it.

    Attributes:
        index: position in the stream, 0-based, after reordering and dropping duplicates.
        stamp: time in seconds.
        rgb: colour image (H, W, 3) uint8, RGB order.
        depth: depth (H, W) float32 in metres, NaN where invalid.
        intrinsics: the camera of ``rgb`` and ``depth`` (registered to each other).
        T_world_camera: the camera's pose (4, 4) in the recording's fixed frame when the recording
            carries it (TF), else None.
    """

    index: int
    stamp: float
    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_camera: np.ndarray | None = None


@dataclass(frozen=True)
class FeaturePrediction:
    """Level 2's prediction of features for the next frame, in that frame's camera coordinates.

    Attributes:
        ids: feature ids (N,) int64.
        points: predicted 3D positions (N, 3) in the camera frame of the predicted frame.
        covariances: their covariances (N, 3, 3).
        moving_ids: ids (M,) of features that level 2 sees moving against the static body
            (freed from it and not yet in a moving body): where level 1 pays attention.
    """

    ids: np.ndarray
    points: np.ndarray
    covariances: np.ndarray
    moving_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @staticmethod
    def empty() -> FeaturePrediction:
        return FeaturePrediction(
            np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3, 3))
        )


@dataclass(frozen=True)
class DepthView:
    """One frame's depth image with its camera: the scene's geometry, textured or not.

    Attributes:
        depth: (H, W) float32 depth in metres, NaN where invalid (the frame's own array).
        intrinsics: its camera.
    """

    depth: np.ndarray
    intrinsics: CameraIntrinsics


@dataclass(frozen=True)
class FeatureSet:
    """Level 1's output for one frame: the features alive in it.

    Attributes:
        frame_index, stamp: the frame.
        ids: feature ids (N,) int64, unique and never reused.
        pixels: pixel positions (N, 2) float (u right, v down).
        points: 3D positions (N, 3) in the current camera frame, metres.
        covariances: 3D covariances (N, 3, 3).
        ages: frames since detection (N,) int; 0 for features detected in this frame.
        off_prediction: (N,) bool, True where the feature was found away from its prediction.
        new_ids: ids detected in this frame (M,).
        lost_ids: ids alive in the previous frame and lost in this one (L,).
    """

    frame_index: int
    stamp: float
    ids: np.ndarray
    pixels: np.ndarray
    points: np.ndarray
    covariances: np.ndarray
    ages: np.ndarray
    off_prediction: np.ndarray
    new_ids: np.ndarray
    lost_ids: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])


@dataclass(frozen=True)
class BodyState:
    """One rigid body at one frame, in ``camera0``.

    Attributes:
        id: body id; 0 is the static environment.
        pose: ``T_c0_b`` (4, 4): body coordinates (its frame at the start of its trajectory, which
            coincides with camera0 then) to camera0. Identity for the static body.
        twist: body-frame velocity ``[omega; v]`` (6,) in rad/s and m/s.
        pose_cov: (6, 6) covariance of the pose, right perturbation (body frame).
        twist_cov: (6, 6) covariance of the twist.
        feature_ids: ids of the features supporting the body (K,).
        centroid: centroid (3,) of the supporting features in camera0 at this frame.
        first_frame: frame index of the start of the body's trajectory.
        static: True for the static environment.
        observed: False while too few of the body's features are in view to measure it (a face
            turned away, a part behind a hand): its pose is then coasted, along its joint when the
            joint level predicts it, and the joint level does not take it as a measurement.
        along_joint: True when too few of its features were in view to fix its pose, or they lay
            on a line, and level 2 measured it along its joint only (its joint value): off the
            joint its pose is the joint level's prediction.
        segment: how many times level 2 placed new features on the body by its pose along its
            joint (features joining it out of view, a retired body back in view); poses of one
            segment share that registration's offset.
        in_view: False for a part lost from view after its joint was known (a door turned
            edge-on, a drawer behind a hand for long): level 2 no longer tracks it, and it stays
            in the model at the pose it was last seen, its joint as it was last measured, until
            it comes back where that pose or its joint puts it.
        last_seen: the last frame the body was measured (the frame itself while it is tracked;
            -1 when not given).
    """

    id: int
    pose: np.ndarray
    twist: np.ndarray
    pose_cov: np.ndarray
    twist_cov: np.ndarray
    feature_ids: np.ndarray
    centroid: np.ndarray
    first_frame: int
    static: bool = False
    observed: bool = True
    along_joint: bool = False
    segment: int = 0
    in_view: bool = True
    last_seen: int = -1


@dataclass(frozen=True)
class BodySet:
    """Level 2's output for one frame.

    Attributes:
        frame_index, stamp: the frame.
        T_c0_ck: the camera's pose (4, 4) in camera0 at this frame.
        bodies: the valid bodies, the static one first.
        feature_body: dict feature id -> body id for the features assigned to a body
            (free features are absent).
        camera_measured: False when the camera's pose was to be estimated and the static
            scene's features in view did not determine it: ``T_c0_ck`` is then the last
            frames' motion carried on, and drifts.
    """

    frame_index: int
    stamp: float
    T_c0_ck: np.ndarray
    bodies: tuple[BodyState, ...]
    feature_body: dict[int, int] = field(default_factory=dict)
    camera_measured: bool = True

    def body(self, body_id: int) -> BodyState | None:
        for b in self.bodies:
            if b.id == body_id:
                return b
        return None


@dataclass(frozen=True)
class BodyPrediction:
    """Level 3's kinematic prediction of body poses at the next frame, in camera0.

    Attributes:
        stamp: the time the prediction is for.
        poses: body id -> predicted ``T_c0_b`` (4, 4).
        covariances: body id -> (6, 6) covariance of the predicted pose (body frame).
        generators: body id -> the unit twist ``[omega; v]`` (6,) in camera0 along which its
            joint moves it, ``T(q) = exp(g q) T``, for the prismatic and revolute children of
            the static body: the features that come into view on a hidden body can be tested
            against its one degree of freedom.
    """

    stamp: float
    poses: dict[int, np.ndarray] = field(default_factory=dict)
    covariances: dict[int, np.ndarray] = field(default_factory=dict)
    generators: dict[int, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class JointState:
    """The joint level's estimate for one body pair (parent, child) at one frame.

    Geometry is in camera0 at the current frame (an axis carried by a moving parent is where the
    parent has brought it). ``axis`` and ``point`` are None for rigid and disconnected.

    Attributes:
        parent, child: body ids.
        type: the most probable of ``JOINT_TYPES``.
        probabilities: type -> posterior probability, summing to 1.
        axis: unit axis (3,) or None; oriented so that ``value`` is >= 0 where it is nonzero.
        point: a point (3,) on the axis (revolute: nearest the child's centroid; prismatic: the
            child's centroid) or None.
        value: joint displacement (m) or angle (rad) relative to the first frame.
        rate: its time derivative (m/s or rad/s).
        range: (min, max) of the value so far.
        axis_std_deg: 1-sigma axis direction uncertainty, degrees (None when undefined).
        point_std_m: 1-sigma axis position uncertainty, metres (None when undefined).
        in_tree: True when the pair is an edge of the kinematic tree.
    """

    parent: int
    child: int
    type: str
    probabilities: dict[str, float]
    axis: np.ndarray | None = None
    point: np.ndarray | None = None
    value: float = 0.0
    rate: float = 0.0
    range: tuple[float, float] = (0.0, 0.0)
    axis_std_deg: float | None = None
    point_std_m: float | None = None
    in_tree: bool = False


@dataclass(frozen=True)
class JointSet:
    """Level 3's output for one frame: every evaluated pair and the tree.

    Attributes:
        frame_index, stamp: the frame.
        joints: one JointState per evaluated pair.
        tree_edges: (parent, child) pairs of the kinematic tree (a forest when some bodies only
            have disconnected links), rooted at body 0.
    """

    frame_index: int
    stamp: float
    joints: tuple[JointState, ...]
    tree_edges: tuple[tuple[int, int], ...]


M = TypeVar("M", contravariant=True)
A = TypeVar("A", contravariant=True)
S = TypeVar("S", covariant=True)
B = TypeVar("B", covariant=True)


class Level(Protocol[M, A, S, B]):
    """A level of the recursive estimator, as the per-frame loop drives it.

    Type parameters: ``M`` the measurement from the level below (level 1: the ``Frame``), ``A``
    the prediction of this level's state handed down by the level above (level 3: none), ``S``
    the level's state after a correction, ``B`` the prediction it hands down to the level below
    (level 1: none).

    ``correct(measurement, prediction)`` folds the measurement into the state, with the level
    above's prediction of that state for the measurement's time (None when there is none), and
    returns the state. ``predict(stamp, prediction)`` returns this level's prediction of the
    level below's state at ``stamp``, given the level above's prediction of this level's state at
    the same time. The loop asks for predictions when the frame they are for arrives, so that
    they are made for its real time (a dropped frame widens the step, it does not shift it).

    The three levels: ``FeatureTracker`` is ``Level[Frame, FeaturePrediction, FeatureSet,
    None]``, ``RigidBodyLevel`` is ``Level[FeatureSet, BodyPrediction, BodySet,
    FeaturePrediction]`` and ``JointLevel`` is ``Level[BodySet, None, JointSet, BodyPrediction]``.
    """

    def correct(self, measurement: M, prediction: A | None, /) -> S: ...

    def predict(self, stamp: float, prediction: A | None = None, /) -> B: ...
