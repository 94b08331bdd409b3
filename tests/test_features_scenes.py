"""Level 1 on rendered synthetic scenes, against their ground truth (labels, exact depth, poses)."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.estimator import FeaturePrediction, FeatureSet, Frame
from omip_py.levels.features import FeatureTracker
from omip_py.models.se3 import inverse, transform_points
from omip_py.synth import SynthOptions
from omip_py.synth.render import FrameTruth, Renderer
from omip_py.synth.scenes import get_scene

pytestmark = pytest.mark.slow


class Scene:
    """Rendered frames of a scene (rendered once, on demand) and its truth."""

    def __init__(self, name: str, options: SynthOptions) -> None:
        self.renderer = Renderer(get_scene(name), options)
        self.truth = self.renderer.truth()
        self._cache: dict[int, tuple[Frame, FrameTruth]] = {}

    def __getitem__(self, k: int) -> tuple[Frame, FrameTruth]:
        if k not in self._cache:
            self._cache[k] = self.renderer.render(k)
        return self._cache[k]

    def T_ck_part(self, k: int, part: int) -> np.ndarray:
        """Pose (4, 4) of a part in camera frame k."""
        return inverse(self.truth.T_c0_ck[k]) @ self.truth.T_c0_part[part, k]


class Origins:
    """Where each feature started: its part and its true point in the part's frame."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.part: dict[int, int] = {}
        self.point: dict[int, np.ndarray] = {}

    def record(self, k: int, fs: FeatureSet) -> None:
        """Remember the features detected in frame k (true depth, label at the pixel)."""
        frame, truth = self.scene[k]
        new = np.isin(fs.ids, fs.new_ids)
        px = fs.pixels[new]
        cols, rows = np.rint(px[:, 0]).astype(int), np.rint(px[:, 1]).astype(int)
        labels = truth.labels[rows, cols]
        p_ck = frame.intrinsics.backproject(px, truth.depth[rows, cols])
        for i, lab, p in zip(fs.ids[new], labels, p_ck, strict=True):
            self.part[int(i)] = int(lab)
            if lab >= 0:
                self.point[int(i)] = transform_points(inverse(self.scene.T_ck_part(k, lab)), p)

    def true_points(self, k: int, ids: np.ndarray) -> np.ndarray:
        """True camera-frame-k positions (N, 3) of the points the features started on."""
        out = np.full((ids.size, 3), np.nan)
        for n, i in enumerate(ids.tolist()):
            if i in self.point:
                T = self.scene.T_ck_part(k, self.part[i])
                out[n] = transform_points(T, self.point[i])
        return out

    def errors(self, k: int, fs: FeatureSet) -> tuple[np.ndarray, np.ndarray]:
        """2D error (N,) of the features against the true projection, and their parts (N,)."""
        frame, _ = self.scene[k]
        truth_px = frame.intrinsics.project(self.true_points(k, fs.ids))
        parts = np.array([self.part[int(i)] for i in fs.ids])
        return np.linalg.norm(truth_px - fs.pixels, axis=1), parts

    def perfect_prediction(self, k: int, fs: FeatureSet) -> FeaturePrediction:
        """Each feature of ``fs`` (frame k - 1) moved with its part's true motion into frame k."""
        points = fs.points.copy()
        for n, i in enumerate(fs.ids.tolist()):
            part = self.part[i]
            if part >= 0:
                motion = self.scene.T_ck_part(k, part) @ inverse(self.scene.T_ck_part(k - 1, part))
                points[n] = transform_points(motion, fs.points[n])
        return FeaturePrediction(fs.ids.copy(), points, fs.covariances.copy())


def static_prediction(fs: FeatureSet) -> FeaturePrediction:
    """Every feature predicted where it was, as before any body has been seen to move."""
    return FeaturePrediction(fs.ids.copy(), fs.points.copy(), fs.covariances.copy())


@pytest.fixture(scope="module")
def static_kinect() -> Scene:
    return Scene("static", SynthOptions(frames=60, noise="kinect"))


def test_static_scene_with_sensor_noise_keeps_its_features(static_kinect):
    tracker, origins = FeatureTracker(), Origins(static_kinect)
    lost = []
    for k in range(12):
        fs = tracker.correct(static_kinect[k][0], None)
        origins.record(k, fs)
        if k:
            lost.append(fs.lost_ids.size / tracker.config.max_features)
    # Depth dropouts, depth noise and colour noise change every frame; features must not.
    assert max(lost) < 0.02
    err, _ = origins.errors(11, fs)
    assert np.median(err) < 0.2 and np.percentile(err, 90) < 0.5


def _track(scene: Scene, frames: int, predict: bool) -> tuple[Origins, list, FeatureSet]:
    """Level 1 alone over a scene; with ``predict`` it gets perfect predictions from the truth."""
    tracker, origins = FeatureTracker(), Origins(scene)
    errors, fs = [], None
    for k in range(frames):
        prediction = origins.perfect_prediction(k, fs) if (predict and fs is not None) else None
        fs = tracker.correct(scene[k][0], prediction)
        origins.record(k, fs)
        errors.append(origins.errors(k, fs))
    return origins, errors, fs


@pytest.mark.parametrize("noise", ["none", "kinect"])
def test_tracking_error_on_static_and_moving_parts(noise):
    """2D error against the true projection of the point each feature started on, over a drawer
    pulled out and pushed back (60 frames): static features stay put, moving ones within a pixel.
    Measured: static 0.00/0.00 px (none) and 0.02/0.03 px (kinect), moving 0.34/0.93 px."""
    _, errors, _ = _track(Scene("drawer", SynthOptions(frames=60, seed=1, noise=noise)), 60, False)
    err = np.concatenate([e for e, _ in errors])
    part = np.concatenate([p for _, p in errors])
    static, moving = err[part == 0], err[part >= 1]
    assert moving.size > 2000, "the drawer keeps features while it moves"
    assert np.median(static) < 0.1 and np.percentile(static, 90) < 0.2
    assert np.median(moving) < 0.5 and np.percentile(moving, 90) < 1.5


def test_prediction_keeps_a_fast_part_tracked():
    """A drawer pulled out at up to 4 cm a frame (24 frames): with perfect predictions nearly all
    its first features survive the pull; plain LK from the previous positions loses them.
    Measured: 34 of 39 against 0 of 39 (the drawer, 16 % of the image, holds its share)."""
    scene = Scene("drawer", SynthOptions(frames=24, seed=1))
    frame0, truth0 = scene[0]
    share = (truth0.labels >= 1).sum() / np.isfinite(frame0.depth).sum()
    survivors = {}
    for predict in (True, False):
        origins, _, fs = _track(scene, 24, predict)
        first = [i for i, p in origins.part.items() if p >= 1 and i < 300 and i in origins.point]
        assert len(first) >= max(30, 0.6 * share * 300)
        survivors[predict] = np.isin(first, fs.ids).mean()
    assert survivors[True] > 0.8
    assert survivors[False] < 0.2


def test_features_do_not_jump_to_the_occluding_hand():
    """The hand that pulls the drawer passes in front of tracked features: they are rejected, not
    carried along. Measured: 8 of 15,989 tracks more than 3 px off, none on the hand."""
    scene = Scene("drawer", SynthOptions(frames=60, seed=1, hand=True))
    from omip_py.synth import OCCLUDER_LABEL

    hand = max(float((scene[k][1].labels == OCCLUDER_LABEL).mean()) for k in range(0, 60, 5))
    assert hand > 0.05, "the hand is in view"
    _, errors, _ = _track(scene, 60, False)
    wrong = sum(int((e > 3.0).sum()) for e, _ in errors)
    total = sum(e.size for e, _ in errors)
    assert wrong < 0.005 * total
