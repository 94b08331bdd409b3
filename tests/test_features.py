"""Level 1 on textured planes with exactly known motion: accuracy, rejection rules, predictions."""

from __future__ import annotations

import numpy as np
import pytest
from test_features_planes import INTRINSICS, Planes

from omip_py.config import FeaturesConfig
from omip_py.errors import ConfigError
from omip_py.estimator import FeaturePrediction, FeatureSet, Frame
from omip_py.levels.features import FeatureTracker
from omip_py.levels.features_density import cull_over_dense, existing_counts
from omip_py.levels.features_depth import pixel_gate_radius


class Track:
    """Runs a tracker over planes frames and records where every feature started."""

    def __init__(self, planes: Planes, config: FeaturesConfig | None = None) -> None:
        self.planes = planes
        self.tracker = FeatureTracker(config)
        self.start: dict[int, tuple[int, np.ndarray]] = {}
        self.sets: list[FeatureSet] = []

    def step(self, k: int, prediction: FeaturePrediction | None = None) -> FeatureSet:
        fs = self.tracker.correct(self.planes.frame(k), prediction)
        new = np.isin(fs.ids, fs.new_ids)
        for i, p in zip(fs.ids[new], fs.pixels[new], strict=True):
            self.start[int(i)] = (k, p.copy())
        self.sets.append(fs)
        return fs

    def errors(self, fs: FeatureSet, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per feature: 2D error to the true position, start label, label under the track."""
        err, part, now = [], [], []
        lab = self.planes.labels(k)
        for i, p in zip(fs.ids, fs.pixels, strict=True):
            k0, p0 = self.start[int(i)]
            truth, lab0 = self.planes.true_pixels(p0[None], k0, k)
            err.append(float(np.linalg.norm(truth[0] - p)))
            part.append(int(lab0[0]))
            now.append(int(lab[int(round(p[1])), int(round(p[0]))]))
        return np.array(err), np.array(part), np.array(now)

    def truth_prediction(self, fs: FeatureSet, k: int, sigma_m: float = 0.002) -> FeaturePrediction:
        """Perfect prediction for frame k of the features of ``fs`` (taken at frame k - 1)."""
        truth, part = self.planes.true_pixels(fs.pixels, k - 1, k)
        z = np.where(part == 1, self.planes.z_fg, self.planes.z_bg)
        if self.planes.fg_depth is not None:
            z = np.where(part == 1, self.planes.fg_depth(k), z)
        points = INTRINSICS.backproject(truth, z)
        cov = np.repeat((sigma_m**2 * np.eye(3))[None], len(fs), axis=0)
        return FeaturePrediction(fs.ids.copy(), points, cov)


def static_prediction(fs: FeatureSet, sigma_m: float = 0.001) -> FeaturePrediction:
    """Every feature predicted where it was."""
    cov = np.repeat((sigma_m**2 * np.eye(3))[None], len(fs), axis=0)
    return FeaturePrediction(fs.ids.copy(), fs.points.copy(), cov)


def test_static_scene_keeps_every_feature_with_stable_ids():
    run = Track(Planes())
    first = run.step(0)
    assert len(first) == 300 and len(first.new_ids) == 300 and first.lost_ids.size == 0
    for k in range(1, 4):
        fs = run.step(k, static_prediction(run.sets[-1]))
        assert np.array_equal(fs.ids, first.ids)
        assert np.all(fs.ages == k)
        assert fs.new_ids.size == 0 and fs.lost_ids.size == 0 and not fs.off_prediction.any()
        assert np.abs(fs.pixels - first.pixels).max() < 0.01


@pytest.mark.parametrize("noise, bound_median, bound_p90", [(0.0, 0.05, 0.1), (4.0, 0.15, 0.3)])
def test_translating_planes_tracked_subpixel(noise, bound_median, bound_p90):
    planes = Planes(
        fg_shift=lambda k: (2.3 * k, -1.4 * k), bg_shift=lambda k: (0.6 * k, 0.3 * k), noise=noise
    )
    run = Track(planes)
    for k in range(6):
        fs = run.step(k)
    err, part, now = run.errors(fs, 5)
    assert len(fs) >= 290
    for p in (0, 1):
        assert np.median(err[part == p]) < bound_median
        assert np.percentile(err[part == p], 90) < bound_p90
    # No feature slid onto the other plane.
    assert np.all(part == now)


def test_covered_background_features_are_rejected_not_dragged():
    # The foreground slides 3 px a frame over static background features: they must be dropped
    # (depth jump, depth edge), never tracked onto the occluder.
    planes = Planes(fg_shift=lambda k: (3.0 * k, 0.0))
    run = Track(planes)
    for k in range(12):
        fs = run.step(k)
        err, part, now = run.errors(fs, k)
        assert np.all(part == now), f"frame {k}: {np.sum(part != now)} tracks jumped plane"
        assert np.all(err < 0.3)
    # every background feature of frame 0 that the foreground has covered by the last frame is
    # lost, and there were some
    first = run.sets[0]
    truth, part0 = planes.true_pixels(first.pixels, 0, 11)
    lab = planes.labels(11)
    covered = (part0 == 0) & (lab[np.rint(truth[:, 1]).astype(int),
                                  np.rint(truth[:, 0]).astype(int)] == 1)
    assert covered.sum() >= 3
    assert not np.isin(first.ids[covered], run.sets[-1].ids).any()


def test_large_jump_found_with_prediction_and_rejected_without():
    planes = Planes(fg_shift=lambda k: (40.0 * k, 0.0))
    guided, blind = Track(planes), Track(planes)
    g0, b0 = guided.step(0), blind.step(0)
    n_fg = int(np.sum(guided.errors(g0, 0)[1] == 1))
    assert n_fg > 30
    g1 = guided.step(1, guided.truth_prediction(g0, 1))
    b1 = blind.step(1)
    err, part, now = guided.errors(g1, 1)
    kept_fg = np.isin(g0.ids[guided.errors(g0, 0)[1] == 1], g1.ids).mean()
    assert kept_fg > 0.9
    assert np.median(err) < 0.05 and np.all(part == now)
    assert not g1.off_prediction.any()
    # Without a guess a 40 px (7.6 cm) jump is lost, and nothing wrong is passed up instead.
    err_b, part_b, now_b = blind.errors(b1, 1)
    assert np.isin(b0.ids[blind.errors(b0, 0)[1] == 1], b1.ids).mean() < 0.1
    assert np.all(err_b[np.isin(b1.ids, b0.ids)] < 0.3)


def test_feature_leaving_its_prediction_is_retracked_and_flagged():
    # The rectangle starts to move 6 px (1.1 cm) a frame while the predictions say static.
    planes = Planes(fg_shift=lambda k: (6.0 * max(k - 1, 0), 0.0))
    run = Track(planes)
    run.step(0)
    for k in range(1, 5):
        prev = run.sets[-1]
        fs = run.step(k, static_prediction(prev))
    first_fg = run.sets[0].ids[run.errors(run.sets[0], 0)[1] == 1]
    kept = np.isin(first_fg, fs.ids)
    assert kept.mean() > 0.9
    err, part, now = run.errors(fs, 4)
    assert np.median(err) < 0.05 and np.all(part == now)
    # Flagged exactly where the truth left the prediction: the moving part, not the background.
    old = fs.ages > 0
    assert np.all(fs.off_prediction[old] == (part[old] == 1))


def test_fast_part_with_slightly_wrong_prediction_keeps_its_features():
    # 35 px (6.7 cm) a frame: beyond the re-track's 4 cm jump limit. The prediction is 5 px off
    # (outside its 3.5 px gate), yet the guided track converges onto the truth: kept, flagged.
    planes = Planes(fg_shift=lambda k: (35.0 * k, 0.0))
    run = Track(planes)
    f0 = run.step(0)
    fg0 = f0.ids[run.errors(f0, 0)[1] == 1]
    pred = run.truth_prediction(f0, 1)
    shifted = INTRINSICS.backproject(
        INTRINSICS.project(pred.points) + [5.0, 0.0], pred.points[:, 2]
    )
    f1 = run.step(1, FeaturePrediction(pred.ids, shifted, pred.covariances))
    kept = np.isin(f1.ids, fg0)
    assert kept.sum() > 0.9 * fg0.size
    err, part, now = run.errors(f1, 1)
    assert np.median(err[kept]) < 0.05 and np.all(part == now)
    assert f1.off_prediction[kept].all()


def test_depth_jump_rejected_against_reference():
    # Same image, but the rectangle's depth jumps by 10 cm: a 3D jump over 4 cm.
    planes = Planes(fg_depth=lambda k: 1.0 if k == 0 else 1.1)
    blind, guided = Track(planes), Track(planes)
    b0, g0 = blind.step(0), guided.step(0)
    fg0 = b0.ids[blind.errors(b0, 0)[1] == 1]
    b1 = blind.step(1)
    g1 = guided.step(1, guided.truth_prediction(g0, 1))
    assert not np.isin(fg0, b1.ids).any()
    assert np.isin(fg0, g1.ids).all()
    fg1 = np.isin(g1.ids, fg0)
    assert np.allclose(g1.points[fg1, 2], 1.1, atol=1e-6)


def _distance_to_box(pixels: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """Distance (N,) of pixels to the outline of a box (x0, y0, x1, y1), inside or outside."""
    x0, y0, x1, y1 = box
    u, v = pixels[:, 0], pixels[:, 1]
    inside = (u >= x0) & (u < x1) & (v >= y0) & (v < y1)
    dx = np.maximum.reduce([x0 - u, np.zeros_like(u), u - (x1 - 1)])
    dy = np.maximum.reduce([y0 - v, np.zeros_like(v), v - (y1 - 1)])
    outside = np.hypot(dx, dy)
    inner = np.minimum.reduce([u - x0, x1 - 1 - u, v - y0, y1 - 1 - v])
    return np.where(inside, inner, outside)


def test_no_feature_on_depth_edges_or_invalid_depth():
    invalid = (40, 40, 160, 120)
    planes = Planes(invalid_rect=invalid)
    fs = Track(planes).step(0)
    assert len(fs) == 300
    margin = FeaturesConfig().depth_edge_dilate_px
    assert np.all(_distance_to_box(fs.pixels, planes.fg_rect) >= margin)
    inside_invalid = _distance_to_box(fs.pixels, invalid)
    u, v = fs.pixels[:, 0], fs.pixels[:, 1]
    in_box = (u >= 40) & (u < 160) & (v >= 40) & (v < 120)
    assert not in_box.any() and np.all(inside_invalid >= margin)
    assert np.all(np.isfinite(fs.points))


def test_ids_unique_and_never_reused():
    # The rectangle slides out of view: features are lost and replaced every frame.
    planes = Planes(fg_shift=lambda k: (25.0 * k, 0.0))
    run = Track(planes, FeaturesConfig(detect_min_free_fraction=0.0))
    seen: set[int] = set()
    prev = None
    for k in range(8):
        if k == 5:
            run.tracker.reset()
            prev = None
        pred = run.truth_prediction(prev, k) if prev is not None else None
        fs = run.step(k, pred)
        assert len(set(fs.ids.tolist())) == len(fs)
        assert not (set(fs.new_ids.tolist()) & seen)
        if prev is not None:
            assert set(fs.lost_ids.tolist()) == set(prev.ids.tolist()) - set(fs.ids.tolist())
        seen |= set(fs.new_ids.tolist())
        assert set(fs.ids.tolist()) <= seen
        assert len(fs) == 300  # topped up every frame
        prev = fs
    # Features really were lost and replaced in every frame of the slide.
    assert all(s.lost_ids.size > 0 and s.new_ids.size > 0 for s in run.sets[1:5])


def test_covariance_follows_the_depth_noise_model():
    fs = Track(Planes()).step(0)
    cov = fs.covariances
    assert np.allclose(cov, np.transpose(cov, (0, 2, 1)))
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    z = fs.points[:, 2]
    assert set(np.unique(z)) == {1.0, 2.0}
    sigma_z = 1.5e-3 * z**2
    assert np.allclose(np.sqrt(cov[:, 2, 2]), sigma_z, rtol=1e-9)
    # x = (u - cx) z / fx: 0.5 px of pixel noise at depth z plus the ray's share of depth noise.
    ray = (fs.pixels[:, 0] - INTRINSICS.cx) / INTRINSICS.fx
    expected_xx = (0.5 * z / INTRINSICS.fx) ** 2 + (ray * sigma_z) ** 2
    assert np.allclose(cov[:, 0, 0], expected_xx, rtol=1e-9)
    assert np.allclose(cov[:, 0, 2], ray * sigma_z**2, rtol=1e-9)


def test_gate_radius_from_projected_covariance():
    cfg = FeaturesConfig()
    point = np.array([[0.0, 0.0, 1.0]])
    lateral = np.diag([0.01**2, 0.0, 0.0])[None]  # 1 cm at 1 m: 5.25 px
    r = pixel_gate_radius(INTRINSICS, point, lateral, cfg)
    assert r[0] == pytest.approx(3.0 * np.hypot(5.25, 0.5))
    tiny = np.zeros((1, 3, 3))
    assert pixel_gate_radius(INTRINSICS, point, tiny, cfg)[0] == pytest.approx(3.0)


def test_density_culls_the_crowded_region_only():
    rng = np.random.default_rng(0)
    sparse = rng.uniform(-1.0, 1.0, (200, 3))
    crowd = rng.normal(0.0, 0.01, (40, 3)) + [2.0, 0.0, 0.0]
    points = np.concatenate([sparse, crowd])
    # Counts: ~1 in the sparse cube, 40 in the crowd; threshold ceil(2 * 1800 / 240) = 15.
    keep = cull_over_dense(points, np.zeros(len(points)), 0.05, 2.0, max_cull=100)
    assert keep[:200].all()
    assert keep[200:].sum() == 15
    capped = cull_over_dense(points, np.zeros(len(points)), 0.05, 2.0, max_cull=10)
    assert capped[:200].all() and (~capped[200:]).sum() == 10
    # Candidates: counted against the existing features only, the crowded ones left out.
    cands = np.array([[2.0, 0.0, 0.0], [5.0, 5.0, 5.0], [2.005, 0.0, 0.0]])
    counts, eligible = existing_counts(points, cands, 0.05, 2.0)
    assert counts.tolist() == [41, 1, 41] and eligible.tolist() == [False, True, False]
    # A crowd of candidates alone (a finely textured front) is not over-dense.
    counts, eligible = existing_counts(sparse, crowd, 0.05, 2.0)
    assert eligible.all() and counts.max() <= 2


def test_many_features_and_bad_settings():
    fs = Track(Planes(), FeaturesConfig(max_features=2000, min_distance_px=5.0)).step(0)
    assert len(fs) >= 1900
    with pytest.raises(ConfigError, match="lk_window_px"):
        FeatureTracker(FeaturesConfig(lk_window_px=20))
    with pytest.raises(ConfigError, match="max_features"):
        FeatureTracker(FeaturesConfig(max_features=0))


def test_blank_or_depthless_frames_give_empty_sets_and_recover():
    planes = Planes()
    good = planes.frame(0)
    blank = Frame(1, 0.1, np.full_like(good.rgb, 128), good.depth, INTRINSICS)
    no_depth = Frame(2, 0.2, good.rgb, np.full_like(good.depth, np.nan), INTRINSICS)
    tracker = FeatureTracker()
    assert len(tracker.correct(blank, None)) == 0
    # Predictions for unknown ids are ignored.
    stray = FeaturePrediction(np.array([12345]), np.array([[0.0, 0.0, 1.0]]), np.eye(3)[None])
    assert len(tracker.correct(no_depth, stray)) == 0
    first = tracker.correct(good, None)
    assert len(first) == 300
    lost = tracker.correct(no_depth, None)
    assert len(lost) == 0 and set(lost.lost_ids.tolist()) == set(first.ids.tolist())


def test_patches_of_thousands_of_features():
    from omip_py.levels.features_appearance import patch_weights, patches, similarity

    grey = (np.random.default_rng(0).random((480, 640)) * 255).astype(np.uint8)
    px = np.random.default_rng(1).uniform(10, 470, (3000, 2)).astype(np.float32)
    p = patches(grey, px, 7)
    assert p.shape == (3000, 225)
    # the centre of each patch is the bilinear sample at the feature
    assert np.allclose(p[:, 112], patches(grey, px, 0)[:, 0])
    shifted = patches(grey, px + 3.0, 7)
    alike = similarity(p, p, patch_weights(7))
    assert np.allclose(alike, 1.0) and np.median(similarity(p, shifted, patch_weights(7))) < 0.3


def _numpy_similarity(a: np.ndarray, b: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The appearance score in numpy: weighted zero-mean normalised cross-correlation."""
    a, b = a.astype(float), b.astype(float)
    a = a - (a @ weights)[:, None]
    b = b - (b @ weights)[:, None]
    num = (a * b) @ weights
    den = np.sqrt(((a * a) @ weights) * ((b * b) @ weights))
    return np.where(den > 1e-12, num / np.where(den > 1e-12, den, 1.0), 0.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_similarity_is_the_numpy_one(seed):
    from omip_py.levels.features_appearance import patch_weights, patches, similarity

    rng = np.random.default_rng(seed)
    grey = (rng.random((120, 160)) * 255).astype(np.uint8)
    px = rng.uniform(-5, 165, (400, 2)).astype(np.float32)
    p = patches(grey, px, 7)
    # the same patches a little later: moved, brightened, noisy; some flat, some inverted
    q = patches(grey, px + rng.normal(0, 0.7, px.shape).astype(np.float32), 7).astype(float)
    q = np.clip(1.2 * q + 10 + rng.normal(0, 4, q.shape), 0, 255).astype(np.uint8)
    p[:20] = 17
    q[20:40] = 200
    q[40:60] = 255 - p[40:60]
    w = patch_weights(7)
    got, expected = similarity(p, q, w), _numpy_similarity(p, q, w)
    assert np.all(np.abs(got[:40]) < 1e-9) and np.all(got[40:60] < -0.99)
    assert 0.2 < np.median(got) < 0.99
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_neighbour_pairs_are_the_kd_tree_ones(seed):
    from scipy.spatial import cKDTree

    from omip_py.levels.features_density import depth_normalised, neighbour_pairs

    rng = np.random.default_rng(seed)
    # clusters of features on a few surfaces, some duplicated, in the space the density uses
    centres = rng.uniform([-0.5, -0.4, 0.6], [0.5, 0.4, 3.0], (6, 3))
    pts = centres[rng.integers(0, 6, 350)] + rng.normal(0, 0.02, (350, 3))
    pts[-10:] = pts[:10]
    space = depth_normalised(pts)
    for radius in (0.005, 0.02, 0.08):
        pairs, counts = neighbour_pairs(space, radius)
        expected = cKDTree(space).query_pairs(radius, output_type="ndarray")
        expected = expected[np.lexsort((expected[:, 1], expected[:, 0]))]
        np.testing.assert_array_equal(pairs, expected)
        np.testing.assert_array_equal(counts, 1 + np.bincount(expected.ravel(), minlength=350))
        assert len(expected) > 10
    pairs, counts = neighbour_pairs(np.zeros((0, 3)), 0.02)
    assert pairs.shape == (0, 2) and counts.shape == (0,)


def test_pixel_indices_and_cells_are_the_clipped_ones():
    from omip_py.levels.features_allocation import Grid, cell_of
    from omip_py.levels.features_depth import pixel_indices

    rng = np.random.default_rng(5)
    grid = Grid(480, 640, 12, 16)
    for dtype in (np.float32, np.float64):
        px = np.column_stack([rng.uniform(-20, 660, 2000), rng.uniform(-20, 500, 2000)])
        px[:6] = [[0.5, 0.5], [639.5, 479.5], [-0.5, 1.5], [2.5, -0.5], [638.5, 478.5], [0, 0]]
        px = px.astype(dtype)
        rows, cols = pixel_indices(px, 480, 640)
        np.testing.assert_array_equal(cols, np.clip(np.rint(px[:, 0]).astype(np.int64), 0, 639))
        np.testing.assert_array_equal(rows, np.clip(np.rint(px[:, 1]).astype(np.int64), 0, 479))
        r = np.clip((px[:, 1] * 12 / 480).astype(np.int64), 0, 11)
        c = np.clip((px[:, 0] * 16 / 640).astype(np.int64), 0, 15)
        np.testing.assert_array_equal(cell_of(grid, px), r * 16 + c)
