"""Level 1's corner selection on a precomputed eigenvalue image gives OpenCV's corners."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from omip_py.levels.features_gftt import good_features, window_eigenvalues, window_min_eigen


def _image(seed: int, flat: bool) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (120, 160)).astype(np.uint8)
    img = cv2.GaussianBlur(img, (0, 0), 1.5)
    if flat:
        # Flat areas and repeated patterns: many equal eigenvalues (ties in the sort).
        img[:, :60] = 90
        img[40:80, 60:] = np.tile(np.array([[0, 255], [255, 0]], np.uint8), (20, 50))
    return img


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("flat", [False, True])
@pytest.mark.parametrize("quality, min_distance", [(0.01, 8.0), (0.001, 2.5), (0.2, 7.6),
                                                   (1e-6, 1.0)])
def test_corners_are_opencvs(seed, flat, quality, min_distance):
    grey = _image(seed, flat)
    rng = np.random.default_rng(seed + 10)
    mask = np.where(rng.random(grey.shape) < 0.8, 255, 0).astype(np.uint8)
    mask[:20] = 0
    eig = cv2.cornerMinEigenVal(grey, 5, ksize=3)
    expected = cv2.goodFeaturesToTrack(grey, maxCorners=0, qualityLevel=quality,
                                       minDistance=min_distance, mask=mask, blockSize=5)
    expected = expected.reshape(-1, 2)
    assert expected.shape[0] > 20
    np.testing.assert_array_equal(good_features(eig, mask, quality, min_distance), expected)


def test_no_corner_outside_an_empty_mask():
    grey = _image(0, False)
    eig = cv2.cornerMinEigenVal(grey, 5, ksize=3)
    assert good_features(eig, np.zeros_like(grey), 0.01, 8.0).shape == (0, 2)


@pytest.mark.parametrize("block", [15, 7, 4])
@pytest.mark.parametrize("flat", [False, True])
def test_window_eigenvalues_at_pixels_are_opencvs(block, flat):
    grey = _image(3, flat)
    rng = np.random.default_rng(block)
    h, w = grey.shape
    # the corners and edges of the image (mirrored windows) and pixels anywhere
    rows = np.r_[0, 0, h - 1, h - 1, 1, block, rng.integers(0, h, 300)]
    cols = np.r_[0, w - 1, 0, w - 1, w - 2, block, rng.integers(0, w, 300)]
    expected = cv2.cornerMinEigenVal(grey, block, ksize=3)[rows, cols]
    np.testing.assert_array_equal(window_min_eigen(grey, block, rows, cols), expected)


@pytest.mark.parametrize("block", [15, 5])
def test_both_window_eigenvalues_at_pixels_are_opencvs(block):
    grey = _image(4, True)
    rng = np.random.default_rng(block)
    h, w = grey.shape
    rows, cols = rng.integers(0, h, 300), rng.integers(0, w, 300)
    ev = cv2.cornerEigenValsAndVecs(grey, block, ksize=3)[rows, cols]
    expected_low, expected_high = np.sort(ev[:, :2], axis=1).T
    low, high = window_eigenvalues(grey, block, rows, cols)
    scale = float(expected_high.max())
    np.testing.assert_allclose(low, expected_low, rtol=1e-4, atol=1e-6 * scale)
    np.testing.assert_allclose(high, expected_high, rtol=1e-4, atol=1e-6 * scale)
