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
