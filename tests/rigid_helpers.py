"""Test helpers for level 2: small synthetic articulated scenes, a stand-in for level 1, and the
accuracy and segmentation measures the rigid-body tests assert on."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from omip_py.estimator import BodyPrediction, BodySet, CameraIntrinsics, FeatureSet
from omip_py.models import se3

INTRINSICS = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
FPS = 30.0


# ---------------------------------------------------------------------------------------------
# scenes
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Part:
    """A rigid part: surface sampler (part frame = camera0 at frame 0) and its motion."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    motion: object  # callable frame -> T_c0_part (4, 4)
    share: float


def _ramp(k: int, onset: int, per_frame: float, stop: int | None = None) -> float:
    end = stop if stop is not None else 10**9
    return per_frame * (min(k, end) - onset) if k > onset else 0.0


def prismatic(axis, per_frame: float, onset: int, stop: int | None = None):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return lambda k: se3.make_pose(t=a * _ramp(k, onset, per_frame, stop))


def revolute(axis, point, deg_per_frame: float, onset: int, stop: int | None = None):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    p = np.asarray(point, float)
    twist = np.concatenate([a, -np.cross(a, p)])
    return lambda k: se3.exp(twist * np.radians(_ramp(k, onset, deg_per_frame, stop)))


def static_motion(k: int) -> np.ndarray:
    return np.eye(4)


def scene_parts(name: str, onset: int = 8) -> list[Part]:
    """Parts of a named scene; part 0 is the static environment."""
    wall = Part((-0.9, -0.6, 2.0), (0.9, 0.6, 2.1), static_motion, 0.6)
    drawer = Part((-0.25, 0.05, 1.40), (0.15, 0.25, 1.50), prismatic([0, 0, -1], 0.006, onset), 0.4)
    door = Part(
        (0.05, -0.45, 1.40), (0.45, -0.05, 1.45),
        revolute([0, 1, 0], [0.05, 0.0, 1.45], 1.2, onset), 0.4,
    )
    lid = Part(
        (-0.7, 0.25, 1.3), (-0.35, 0.30, 1.6),
        revolute([1, 0, 0], [0.0, 0.25, 1.6], 1.0, onset + 6), 0.4,
    )
    if name == "drawer":
        return [wall, drawer]
    if name == "door":
        return [wall, door]
    if name == "three":
        return [
            Part(wall.lo, wall.hi, static_motion, 0.4),
            Part(drawer.lo, drawer.hi, drawer.motion, 0.2),
            Part(door.lo, door.hi, door.motion, 0.2),
            Part(lid.lo, lid.hi, lid.motion, 0.2),
        ]
    raise ValueError(name)


def camera_motion(kind: str):
    if kind == "static":
        return static_motion
    # a slow sideways pan with a yaw, as a hand-held or robot-head camera
    return lambda k: se3.exp(np.array([0.0, np.radians(0.25), 0.0, 0.004, 0.001, 0.0]) * k)


@dataclass
class Scene:
    """Feature tracks of a synthetic scene, generated frame by frame.

    Attributes:
        parts: the parts, 0 static.
        frames: number of frames.
        camera: frame -> T_c0_ck.
        ids, labels, local: per slot the current feature id, part index and part-frame point.
    """

    parts: list[Part]
    frames: int
    camera: object
    n_points: int = 300
    noise_scale: float = 1.0
    lost_per_frame: float = 0.0
    seed: int = 0
    overrides: dict[int, dict[int, np.ndarray]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        shares = np.array([p.share for p in self.parts])
        counts = np.floor(shares / shares.sum() * self.n_points).astype(int)
        counts[0] += self.n_points - counts.sum()
        self.labels = np.repeat(np.arange(len(self.parts)), counts)
        self.local = np.concatenate([self._sample(i, n) for i, n in enumerate(counts)])
        self.ids = np.arange(self.n_points, dtype=np.int64)
        self.next_id = self.n_points
        self.alive = np.ones(self.n_points, bool)
        self.label_of = dict(zip(self.ids.tolist(), self.labels.tolist(), strict=True))

    def _sample(self, part: int, n: int) -> np.ndarray:
        p = self.parts[part]
        return self.rng.uniform(p.lo, p.hi, size=(n, 3))

    def part_pose(self, part: int, k: int) -> np.ndarray:
        T = self.parts[part].motion(k)
        extra = self.overrides.get(part, {}).get(k)
        return T if extra is None else extra @ T

    def true_points_c0(self, k: int) -> np.ndarray:
        out = np.empty_like(self.local)
        for i in range(len(self.parts)):
            m = self.labels == i
            out[m] = se3.transform_points(self.part_pose(i, k), self.local[m])
        return out

    def replace(self, slots: np.ndarray) -> None:
        """Lose the features in ``slots`` and detect new ones on the same parts."""
        for s in slots:
            self.local[s] = self._sample(int(self.labels[s]), 1)[0]
            self.ids[s] = self.next_id
            self.label_of[self.next_id] = int(self.labels[s])
            self.next_id += 1

    def truth_body_pose(self, part: int, first_frame: int, k: int) -> np.ndarray:
        """True T_c0_b at k of a body born on ``part`` with its frame at ``first_frame``."""
        return self.part_pose(part, k) @ se3.inverse(self.part_pose(part, first_frame))


def make_scene(name: str, frames: int = 60, camera: str = "static", **kwargs) -> Scene:
    return Scene(scene_parts(name), frames, camera_motion(camera), **kwargs)


def depth_covariance(points_ck: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Structured-light noise: axial 1.5e-3 z^2, lateral 0.3 px."""
    z = points_ck[:, 2]
    s_z = 1.5e-3 * z**2 * scale
    s_xy = 0.3 * z / INTRINSICS.fx * scale
    cov = np.zeros((len(z), 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = s_xy**2
    cov[:, 2, 2] = s_z**2
    return cov


@dataclass
class Tracker:
    """A stand-in for level 1 over a Scene: noisy 3D features, off-prediction flags, and
    optionally the loss of features whose prediction misses them by more than ``capture_m``."""

    scene: Scene
    capture_m: float | None = None
    prev_true: dict[int, np.ndarray] = field(default_factory=dict)
    prev_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def frame(self, k: int, prediction) -> FeatureSet:
        sc = self.scene
        if k > 0 and sc.lost_per_frame > 0:
            n_lost = sc.rng.binomial(len(sc.ids), sc.lost_per_frame)
            sc.replace(sc.rng.choice(len(sc.ids), n_lost, replace=False))
        true_c0 = sc.true_points_c0(k)
        T_ck_c0 = se3.inverse(sc.camera(k))
        true_ck = se3.transform_points(T_ck_c0, true_c0)
        pred = {}
        if prediction is not None and len(prediction.ids):
            pred = {int(i): (p, c) for i, p, c in
                    zip(prediction.ids, prediction.points, prediction.covariances, strict=True)}
        if self.capture_m is not None and k > 0:
            for s, fid in enumerate(sc.ids.tolist()):
                if fid not in self.prev_true:
                    continue
                guesses = [self.prev_true[fid]] + ([pred[fid][0]] if fid in pred else [])
                if min(np.linalg.norm(true_ck[s] - g) for g in guesses) > self.capture_m:
                    sc.replace([s])
            true_c0 = sc.true_points_c0(k)
            true_ck = se3.transform_points(T_ck_c0, true_c0)
        cov = depth_covariance(true_ck, sc.noise_scale)
        noise = np.einsum("nij,nj->ni", np.sqrt(cov), sc.rng.standard_normal(true_ck.shape))
        meas = true_ck + noise
        uv = INTRINSICS.project(meas)
        off = np.zeros(len(sc.ids), bool)
        for s, fid in enumerate(sc.ids.tolist()):
            if fid in pred:
                p, c = pred[fid]
                puv = INTRINSICS.project(p[None])[0]
                sigma_px = np.sqrt(np.linalg.eigvalsh(c[:2, :2]).max()) * INTRINSICS.fx / p[2]
                off[s] = np.linalg.norm(uv[s] - puv) > max(3.0, 3.0 * sigma_px)
        ids = sc.ids.copy()
        new = ids[~np.isin(ids, self.prev_ids)] if k > 0 else ids.copy()
        lost = self.prev_ids[~np.isin(self.prev_ids, ids)]
        ages = np.where(np.isin(ids, new), 0, 1)
        self.prev_true = {int(i): p for i, p in zip(ids, true_ck, strict=True)}
        self.prev_ids = ids
        return FeatureSet(k, k / FPS, ids, uv, meas, cov, ages, off, new, lost)


def run_level(level, scene: Scene, *, tf: bool = False, kinematic: bool = False,
              capture_m: float | None = None) -> list[BodySet]:
    """Run the level over the scene; ``kinematic`` feeds it the true body poses as level 3 would."""
    tracker = Tracker(scene, capture_m)
    out: list[BodySet] = []
    feature_pred = None
    body_pred = None
    for k in range(scene.frames):
        fs = tracker.frame(k, feature_pred)
        bs = level.correct(fs, body_pred, scene.camera(k) if tf else None)
        out.append(bs)
        body_pred = true_prediction(scene, bs, k + 1) if kinematic else None
        feature_pred = level.predict((k + 1) / FPS, body_pred)
    return out


def body_part(scene: Scene, body) -> int:
    """The true part most of a body's supporting features lie on."""
    votes = [scene.label_of[i] for i in body.feature_ids.tolist()]
    return int(np.bincount(votes).argmax()) if votes else -1


def true_prediction(scene: Scene, bs: BodySet, k: int) -> BodyPrediction:
    """A correct kinematic prediction of every moving body's pose at frame k."""
    poses = {}
    for b in bs.bodies[1:]:
        part = body_part(scene, b)
        if part > 0:
            poses[b.id] = scene.truth_body_pose(part, b.first_frame, k)
    return BodyPrediction(k / FPS, poses, {})


def pose_errors(scene: Scene, body, k: int) -> tuple[float, float]:
    """Translation (mm) and rotation (deg) error of a body at frame k against its true part."""
    part = body_part(scene, body)
    T_true = scene.truth_body_pose(part, body.first_frame, k)
    dt, dr = se3.pose_error(body.pose, T_true)
    return 1000.0 * dt, float(np.degrees(dr))


def centroid_error(scene: Scene, body, k: int) -> float:
    """Displacement error (mm) at the body's true part centroid: where the pose puts the part."""
    part = body_part(scene, body)
    p = scene.parts[part]
    c = 0.5 * (np.asarray(p.lo) + np.asarray(p.hi))
    c_b = se3.transform_points(se3.inverse(scene.part_pose(part, body.first_frame)), c[None])
    T_true = scene.truth_body_pose(part, body.first_frame, k)
    d = se3.transform_points(body.pose, c_b) - se3.transform_points(T_true, c_b)
    return 1000.0 * float(np.linalg.norm(d))


def segmentation_scores(scene: Scene, bs: BodySet) -> tuple[np.ndarray, np.ndarray]:
    """Precision and recall (per true part, Hungarian matching of bodies to parts).

    Unmatched parts get recall 0 and precision 1 (the AVPED paper's convention).
    """
    lab = dict(zip(scene.ids.tolist(), scene.labels.tolist(), strict=True))
    n_parts = len(scene.parts)
    sizes = np.bincount(scene.labels, minlength=n_parts)
    overlap = np.zeros((len(bs.bodies), n_parts))
    body_size = np.zeros(len(bs.bodies))
    for bi, b in enumerate(bs.bodies):
        for i in b.feature_ids.tolist():
            if i in lab:
                overlap[bi, lab[i]] += 1
        body_size[bi] = len(b.feature_ids)
    rows, cols = linear_sum_assignment(-overlap)
    precision, recall = np.ones(n_parts), np.zeros(n_parts)
    for r, c in zip(rows, cols, strict=True):
        if overlap[r, c] > 0:
            precision[c] = overlap[r, c] / body_size[r]
            recall[c] = overlap[r, c] / sizes[c]
    return precision, recall


# ---------------------------------------------------------------------------------------------
# the synthetic scenes' ideal point tracks (omip_py.synth.point_tracks)
# ---------------------------------------------------------------------------------------------
@dataclass
class TrackedBody:
    """One body over a run on point tracks: its true part (majority of its features at its last
    frame), the frames it was output, and its last state."""

    part: int
    frames: list[int]
    last: object  # BodyState


def run_point_tracks(level, name: str, frames: int = 120, seed: int = 0, noise_m: float = 0.002,
                     lost_per_frame: float = 0.01):
    """Run the level over a scene's ideal point tracks (static camera, isotropic noise).

    Returns:
        The scene's SceneTruth and a dict body id -> TrackedBody.
    """
    from omip_py.synth import SynthOptions, point_tracks, scene_truth

    opts = SynthOptions(frames=frames, seed=seed)
    tracks = point_tracks(name, opts, n_points=300, noise_m=noise_m, lost_per_frame=lost_per_frame)
    truth = scene_truth(name, opts)
    label = dict(zip(tracks.ids.tolist(), tracks.labels.tolist(), strict=True))
    stamps = tracks.stamps - tracks.stamps[0]
    prev: set[int] = set()
    bodies: dict[int, TrackedBody] = {}
    for k in range(frames):
        ids, pos, _ = tracks.at(k, camera0=False)
        cur = set(ids.tolist())
        new = np.array(sorted(cur - prev), np.int64)
        lost = np.array(sorted(prev - cur), np.int64)
        cov = np.tile(np.eye(3) * max(noise_m, 1e-4) ** 2, (len(ids), 1, 1))
        fs = FeatureSet(k, float(stamps[k]), ids, INTRINSICS.project(pos), pos, cov,
                        np.where(np.isin(ids, new), 0, 1), np.zeros(len(ids), bool), new, lost)
        bs = level.correct(fs, None)
        level.predict(float(stamps[k]) + 1.0 / FPS)
        prev = cur
        for b in bs.bodies[1:]:
            votes = np.bincount([label[i] for i in b.feature_ids.tolist()])
            tb = bodies.setdefault(b.id, TrackedBody(int(votes.argmax()), [], b))
            tb.part, tb.last = int(votes.argmax()), b
            tb.frames.append(k)
    return truth, bodies


def final_pose_error(truth, tb: TrackedBody) -> tuple[float, float]:
    """Error of a body's last pose against the true T_c0_part of its part at that frame: the
    displacement (mm) of the part's centre and the rotation (degrees)."""
    k = tb.frames[-1]
    T_true = truth.T_c0_part[tb.part, k]
    c = truth.centers[tb.part]
    d = se3.transform_points(tb.last.pose, c[None]) - se3.transform_points(T_true, c[None])
    return 1000.0 * float(np.linalg.norm(d)), float(np.degrees(se3.pose_error(tb.last.pose,
                                                                             T_true)[1]))
