"""Level 1 covers the image: every textured surface gets its share, a part that moves gets more."""

from __future__ import annotations

import numpy as np
import pytest
from test_features import static_prediction
from test_features_planes import Planes

from omip_py.config import FeaturesConfig
from omip_py.levels.features import FeatureTracker
from omip_py.levels.features_allocation import allocate

BIRTH_MINIMUM = 15  # rigid_bodies.min_features


def on_front(planes: Planes, k: int, pixels: np.ndarray) -> np.ndarray:
    lab = planes.labels(k)
    return lab[np.rint(pixels[:, 1]).astype(int), np.rint(pixels[:, 0]).astype(int)] == 1


@pytest.mark.parametrize(
    "name, rect, fg_texture, bg_texture",
    [
        # a finely textured front facing the camera before a coarser wall (a wardrobe door)
        ("fine front", (200, 140, 440, 340), (0.7, 1.0), (3.0, 1.0)),
        ("fine tall front", (150, 60, 260, 420), (0.7, 1.0), (3.0, 1.0)),
        # a weakly textured front (15 % contrast) beside a busy wall
        ("weak front", (200, 140, 440, 340), (1.2, 0.15), (1.2, 1.0)),
        ("weak tall front", (150, 60, 260, 420), (1.2, 0.15), (1.2, 1.0)),
    ],
)
def test_every_front_gets_its_share_of_the_features(name, rect, fg_texture, bg_texture):
    planes = Planes(fg_rect=rect, noise=2.0, fg_texture=fg_texture, bg_texture=bg_texture)
    fs = FeatureTracker().correct(planes.frame(0), None)
    share = planes.labels(0).mean()  # every pixel has valid depth
    n_front = int(on_front(planes, 0, fs.pixels).sum())
    assert len(fs) == 300
    assert n_front >= 0.6 * share * len(fs), f"{name}: {n_front} features, share {share:.3f}"
    assert n_front >= BIRTH_MINIMUM


def test_a_small_part_that_starts_to_move_reaches_the_birth_minimum():
    # A part of 2 % of the image holds 6 of 300 features at rest; once it moves (4 px a frame,
    # predicted static, as the static body predicts every feature), attention brings it to the
    # birth minimum within 10 frames, and the extra features stay within the extra budget.
    onset = 5
    planes = Planes(
        fg_rect=(300, 200, 390, 270), noise=2.0,
        fg_shift=lambda k: (4.0 * max(0, k - onset), 0.0),
    )
    config = FeaturesConfig()
    tracker = FeatureTracker(config)
    fs = tracker.correct(planes.frame(0), None)
    counts = []
    for k in range(1, onset + 11):
        fs = tracker.correct(planes.frame(k), static_prediction(fs))
        counts.append(int(on_front(planes, k, fs.pixels).sum()))
        assert len(fs) <= config.max_features * (1 + config.attention_extra_fraction)
    assert max(counts[:onset]) < BIRTH_MINIMUM  # at rest it has only its share
    assert max(counts[onset:]) >= BIRTH_MINIMUM, counts


def test_static_scene_draws_no_extra_features():
    planes = Planes(noise=2.0)
    tracker = FeatureTracker()
    fs = tracker.correct(planes.frame(0), None)
    for k in range(1, 8):
        fs = tracker.correct(planes.frame(k), static_prediction(fs))
        assert len(fs) <= 300 and fs.new_ids.size == 0


def test_allocation_fills_the_emptiest_cells_first():
    # Cell 0 is empty (quota 4), cell 1 full (quota 4, 4 features), cell 2 bare (quota 4, no
    # candidates): cell 0 gets its 4 first, then the rest goes evenly to cells 0 and 1.
    cells = np.array([0] * 10 + [1] * 10)
    priority = np.zeros(20)
    eligible = np.ones(20, bool)
    eligible[3] = False  # over-dense: never taken
    quota = np.array([4.0, 4.0, 4.0])
    existing = np.array([0.0, 4.0, 0.0])
    taken = allocate(cells, priority, eligible, quota, existing, 4)
    assert sorted(taken.tolist()) == [0, 1, 2, 4]
    taken = allocate(cells, priority, eligible, quota, existing, 8)
    assert np.sum(cells[taken] == 0) == 6 and np.sum(cells[taken] == 1) == 2
    assert 3 not in taken.tolist()
    # The least dense candidates of a cell first.
    priority = np.arange(20)[::-1].astype(float)
    assert sorted(allocate(cells, priority, eligible, quota, existing, 2).tolist()) == [8, 9]


def test_random_fronts_and_walls_each_get_their_share():
    # Randomised: front size 3-20 % of the image anywhere in it, texture scale and contrast of
    # front and wall each drawn on their own, depths 0.8-3 m (front nearer). Textured surfaces:
    # at the smoothest and weakest drawn (blur 2.5 px, 30 % contrast) the median corner is
    # 5e-4, above ``min_corner_eigen``; below about 2e-4 a surface is as flat as the image noise
    # (sigma 2 grey levels) and is left bare by design. The front starts to slide at frame 3 (4 px
    # a frame, every feature predicted static): within 10 frames it must hold 60 % of its share
    # of the features and never fewer than the birth minimum.
    rng = np.random.default_rng(11)
    onset = 3
    at_rest = []
    for seed in range(12):
        area = rng.uniform(0.03, 0.20) * 640 * 480
        aspect = rng.uniform(0.4, 2.5)
        w = int(min(560, np.sqrt(area * aspect)))
        h = int(min(400, area / w))
        x0, y0 = int(rng.integers(40, 600 - w)), int(rng.integers(10, 470 - h))
        z_bg = rng.uniform(1.2, 3.0)
        planes = Planes(
            fg_rect=(x0, y0, x0 + w, y0 + h), noise=2.0, seed=seed,
            z_fg=rng.uniform(0.8, z_bg - 0.1), z_bg=z_bg,
            fg_texture=(rng.uniform(0.6, 2.5), rng.uniform(0.3, 1.0)),
            bg_texture=(rng.uniform(0.6, 2.5), rng.uniform(0.3, 1.0)),
            fg_shift=lambda k: (4.0 * max(0, k - onset), 0.0),
        )
        share = planes.labels(0).mean()
        tracker = FeatureTracker()
        fs = tracker.correct(planes.frame(0), None)
        at_rest.append(on_front(planes, 0, fs.pixels).sum() / (share * len(fs)))
        counts = []
        for k in range(1, onset + 11):
            fs = tracker.correct(planes.frame(k), static_prediction(fs))
            counts.append(int(on_front(planes, k, fs.pixels).sum()))
        best = max(counts[onset - 1 :])
        assert best >= max(0.6 * share * 300, BIRTH_MINIMUM), (seed, share, counts)
    # At rest, before any motion, the fronts hold about their share too.
    assert np.median(at_rest) > 0.8, at_rest


@pytest.mark.parametrize("look", [(3.0, 0.25), (2.5, 0.2)])
def test_a_blurred_low_contrast_scene_still_gets_its_features(look):
    # Every surface blurred (2.5-3 px) and of 20-25 % contrast, noise sigma 1.7: at the
    # detector's 5-pixel block almost every corner is under 4e-4 (an absolute floor there left
    # 35 corners in the whole image, most on the front's border), while the 15-pixel tracking
    # windows are well textured.
    planes = Planes(fg_rect=(200, 140, 440, 340), noise=1.7, fg_texture=look, bg_texture=look)
    fs = FeatureTracker().correct(planes.frame(0), None)
    share = planes.labels(0).mean()
    assert len(fs) == 300
    assert on_front(planes, 0, fs.pixels).sum() >= 0.6 * share * 300


def test_sensor_noise_on_a_flat_wall_is_not_taken_for_texture():
    # A flat wall with noise of sigma 3 and a textured front: the wall gets no features.
    planes = Planes(fg_rect=(200, 140, 440, 340), noise=3.0, fg_texture=(1.2, 1.0),
                    bg_texture=(1.2, 0.0))
    fs = FeatureTracker().correct(planes.frame(0), None)
    assert len(fs) > 30
    assert (~on_front(planes, 0, fs.pixels)).sum() <= 2


@pytest.mark.parametrize("sigma", [1.0, 2.0, 3.0])
def test_the_image_noise_is_measured_where_the_image_is_flattest(sigma):
    from omip_py.levels.features_allocation import image_noise_sigma

    rng = np.random.default_rng(int(sigma * 10))
    yy, xx = np.mgrid[0:480, 0:640]
    smooth = 100 + 40 * np.sin(xx / 60.0) * np.cos(yy / 45.0)
    grey = np.clip(smooth + rng.normal(0.0, sigma, smooth.shape), 0, 255).astype(np.uint8)
    assert abs(image_noise_sigma(grey) - sigma) < 0.15 * sigma + 0.1


def test_cell_areas_and_maxima_equal_the_integral_image_and_reduceat():
    """The compiled per-cell counts and maxima equal OpenCV's integral image and numpy's
    reduceat on uneven cells (a 479 x 641 image), NaN maxima included."""
    import cv2

    from omip_py.levels.features_allocation import Grid

    rng = np.random.default_rng(2)
    grid = Grid(479, 641, 12, 16)
    rows = grid._edges(grid.height, grid.rows)
    cols = grid._edges(grid.width, grid.columns)
    for k in range(4):
        mask = ((rng.random((479, 641)) < 0.3 * k) * 255).astype(np.uint8)
        ii = cv2.integral((mask > 0).view(np.uint8))
        S = ii[np.ix_(rows, cols)]
        area = (S[1:, 1:] - S[:-1, 1:] - S[1:, :-1] + S[:-1, :-1]).reshape(-1)
        np.testing.assert_array_equal(grid.cell_area(mask), area.astype(np.float32))
        values = (rng.random((479, 641)) * (mask > 0)).astype(np.float32)
        if k == 2:
            values[300, 17] = np.nan
        top = np.maximum.reduceat(np.maximum.reduceat(values, rows[:-1], axis=0), cols[:-1],
                                  axis=1).reshape(-1)
        np.testing.assert_array_equal(grid.cell_max(values), top)
