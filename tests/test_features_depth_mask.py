"""The trackable mask and the robust depth are their OpenCV and numpy formulations, pixel for
pixel."""

from __future__ import annotations

import dataclasses
from typing import Any, cast

import cv2
import numpy as np
import pytest

from omip_py.config import FeaturesConfig
from omip_py.levels.features_depth import edge_threshold, robust_depth, trackable_mask


def _opencv_mask(depth: np.ndarray, c: FeaturesConfig) -> np.ndarray:
    """The mask by OpenCV calls: range, dropouts filled from their largest 3x3 neighbour, 3x3
    depth range against the edge threshold, eroded by a square, border cleared."""
    valid = cv2.inRange(depth, c.depth_min_m, c.depth_max_m)
    z = np.zeros_like(depth, dtype=np.float32)
    cv2.copyTo(depth.astype(np.float32, copy=False), valid, z)
    k3 = np.ones((3, 3), np.uint8)
    cv2.copyTo(cv2.dilate(z, k3), cv2.bitwise_not(valid), z)
    filled = cv2.compare(z, cast(Any, 0.0), cv2.CMP_GT)
    z_range = cv2.morphologyEx(z, cv2.MORPH_GRADIENT, k3)
    scale = c.depth_edge_sigmas * c.depth_noise_coeff
    excess = cv2.addWeighted(z_range, 1.0, cv2.multiply(z, z), -scale, 0.0)
    good = cv2.bitwise_and(cv2.compare(excess, cast(Any, c.depth_edge_abs_m), cv2.CMP_LE), filled)
    r = c.depth_edge_dilate_px
    if r > 0:
        good = cv2.erode(good, np.ones((2 * r + 1, 2 * r + 1), np.uint8),
                         borderType=cv2.BORDER_CONSTANT, borderValue=0)
    b = c.border_px
    if b > 0:
        good[:b], good[-b:], good[:, :b], good[:, -b:] = 0, 0, 0, 0
    return good


def _depth(seed: int, h: int = 96, w: int = 128) -> np.ndarray:
    """Slanted planes at several depths, steps between them, wide holes, scattered dropouts,
    out-of-range pixels and noise."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:h, 0:w]
    z = 0.8 + 0.01 * u + 0.005 * v
    z[:, w // 2 :] += 1.5
    z[h // 3 : h // 2, 10:40] = 0.5
    z = z + 1.5e-3 * z**2 * rng.standard_normal(z.shape)
    z[rng.random(z.shape) < 0.03] = np.nan
    z[60:75, 80:100] = np.nan
    z[5:9, 5:9] = 0.05
    z[-6:, :] = 12.0
    return z.astype(np.float32)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("dilate, border", [(7, 4), (0, 0), (2, 1)])
def test_mask_is_the_opencv_one(seed, dilate, border):
    c = dataclasses.replace(FeaturesConfig(), depth_edge_dilate_px=dilate, border_px=border)
    depth = _depth(seed)
    expected = _opencv_mask(depth, c)
    assert 0.2 < (expected > 0).mean() < 0.9
    np.testing.assert_array_equal(trackable_mask(depth, c), expected)


def test_tiny_images():
    c = dataclasses.replace(FeaturesConfig(), depth_edge_dilate_px=0, border_px=0)
    for shape in [(2, 3), (3, 2), (4, 5)]:
        depth = np.full(shape, 1.0, np.float32)
        np.testing.assert_array_equal(trackable_mask(depth, c), _opencv_mask(depth, c))


def _numpy_robust_depth(depth: np.ndarray, pixels: np.ndarray, c: FeaturesConfig):
    """The robust depth in numpy: the window's valid depths, their median, the share within the
    edge threshold of it."""
    n = pixels.shape[0]
    h, w = depth.shape
    r = c.depth_window_px
    offsets = np.arange(-r, r + 1)
    cols = np.clip(np.rint(pixels[:, 0]).astype(np.int64), 0, w - 1)
    rows = np.clip(np.rint(pixels[:, 1]).astype(np.int64), 0, h - 1)
    rr = np.clip(rows[:, None, None] + offsets[None, :, None], 0, h - 1)
    cc = np.clip(cols[:, None, None] + offsets[None, None, :], 0, w - 1)
    win = depth[rr, cc].reshape(n, -1).astype(np.float64)
    in_range = (win >= c.depth_min_m) & (win <= c.depth_max_m)
    win = np.where(in_range, win, np.nan)
    count = in_range.sum(axis=1)
    srt = np.sort(win, axis=1)
    idx = np.arange(n)
    lo, hi = np.clip((count - 1) // 2, 0, None), np.clip(count // 2, 0, None)
    z = 0.5 * (srt[idx, lo] + srt[idx, hi])
    near = np.abs(win - z[:, None]) <= edge_threshold(z, c)[:, None]
    ok = (count >= c.depth_min_valid_fraction * win.shape[1]) & (count > 0)
    ok &= near.sum(axis=1) >= c.depth_inlier_fraction * count
    return np.where(ok, z, np.nan), ok


@pytest.mark.parametrize("seed", [0, 1])
def test_robust_depth_is_the_numpy_one(seed):
    depth = _depth(seed)
    rng = np.random.default_rng(seed)
    h, w = depth.shape
    pixels = np.column_stack([rng.uniform(-2, w + 1, 500), rng.uniform(-2, h + 1, 500)])
    pixels[:4] = [[0, 0], [w - 1, h - 1], [0.5, 2.5], [w - 1.5, 1.0]]
    z, ok = robust_depth(depth, pixels, FeaturesConfig())
    z_ref, ok_ref = _numpy_robust_depth(depth, pixels, FeaturesConfig())
    assert 0.2 < ok_ref.mean() < 0.95
    np.testing.assert_array_equal(ok, ok_ref)
    np.testing.assert_array_equal(z, z_ref)


@pytest.mark.parametrize("shape", [(96, 9), (9, 128), (15, 15), (16, 17), (1, 40), (40, 1)])
def test_mask_near_the_erosion_square_is_the_opencv_one(shape):
    # Images about the size of the erosion square (15 x 15) and single rows or columns: the
    # ends of the one-pass mask, whose rows lag two behind its depth rows.
    c = dataclasses.replace(FeaturesConfig(), depth_edge_dilate_px=7, border_px=0)
    depth = np.ascontiguousarray(_depth(3)[: shape[0], : shape[1]])
    np.testing.assert_array_equal(trackable_mask(depth, c), _opencv_mask(depth, c))
    c = dataclasses.replace(c, depth_edge_dilate_px=1)
    np.testing.assert_array_equal(trackable_mask(depth, c), _opencv_mask(depth, c))
