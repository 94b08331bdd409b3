"""The trackable mask and the robust depth are their OpenCV and numpy formulations, pixel for
pixel."""

from __future__ import annotations

import dataclasses
from typing import Any, cast

import cv2
import numpy as np
import pytest

from omip_py.config import FeaturesConfig
from omip_py.levels.features_depth import (
    backproject_covariance,
    edge_threshold,
    robust_depth,
    trackable_mask,
    window_depths,
)


def _opencv_mask(depth: np.ndarray, c: FeaturesConfig) -> np.ndarray:
    """The mask by OpenCV calls: range, dropouts filled from their largest 3x3 neighbour, 3x3
    depth range against the edge threshold unless the four second differences through the pixel
    are within it (a plane), eroded by a square, border cleared."""
    valid = cv2.inRange(depth, c.depth_min_m, c.depth_max_m)
    z = np.zeros_like(depth, dtype=np.float32)
    cv2.copyTo(depth.astype(np.float32, copy=False), valid, z)
    k3 = np.ones((3, 3), np.uint8)
    cv2.copyTo(cv2.dilate(z, k3), cv2.bitwise_not(valid), z)
    filled = cv2.compare(z, cast(Any, 0.0), cv2.CMP_GT)
    z_range = cv2.morphologyEx(z, cv2.MORPH_GRADIENT, k3)
    scale = c.depth_edge_sigmas * c.depth_noise_coeff
    excess = cv2.addWeighted(z_range, 1.0, cv2.multiply(z, z), -scale, 0.0)
    flat = cv2.compare(excess, cast(Any, c.depth_edge_abs_m), cv2.CMP_LE)
    p = np.pad(z, 1, mode="edge")
    twice = z + z
    h, w = z.shape
    at = lambda dy, dx: p[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]  # noqa: E731
    bend = np.maximum.reduce([
        np.abs(at(0, -1) - twice + at(0, 1)), np.abs(at(-1, 0) - twice + at(1, 0)),
        np.abs(at(-1, -1) - twice + at(1, 1)), np.abs(at(-1, 1) - twice + at(1, -1)),
    ])
    allowance = (z * z) * np.float32(-scale) + np.float32(0.0)
    plane = ((bend + allowance) <= np.float32(c.depth_edge_abs_m)).astype(np.uint8) * 255
    good = cv2.bitwise_and(cv2.bitwise_or(flat, plane), filled)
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


def _numpy_robust_depth(depth: np.ndarray, pixels: np.ndarray, c: FeaturesConfig,
                        plane: bool = True):
    """The robust depth in numpy: the window's valid depths, their median, the share within the
    edge threshold of it; with ``plane``, else a plane through the window."""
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
    enough = (count >= c.depth_min_valid_fraction * win.shape[1]) & (count > 0)
    ok = enough & (near.sum(axis=1) >= c.depth_inlier_fraction * count)
    if not plane:
        return np.where(ok, z, np.nan), ok
    side = offsets.size
    xs = np.broadcast_to(cc - cols[:, None, None], (n, side, side)).reshape(n, -1).astype(float)
    ys = np.broadcast_to(rr - rows[:, None, None], (n, side, side)).reshape(n, -1).astype(float)
    du = np.clip(pixels[:, 0] - cols, -0.5, 0.5)
    dv = np.clip(pixels[:, 1] - rows, -0.5, 0.5)
    # The median moved along the plane of its inliers to the sub-pixel position.
    for k in np.flatnonzero(ok):
        use = near[k] & in_range[k]
        a = np.column_stack([np.ones(use.sum()), xs[k, use], ys[k, use]])
        if np.linalg.matrix_rank(a) == 3:
            coef = np.linalg.lstsq(a, win[k, use], rcond=None)[0]
            z[k] += coef[1] * du[k] + coef[2] * dv[k]
    # Else a plane through the window, refitted once on its inliers, evaluated at the sub-pixel
    # position.
    for k in np.flatnonzero(enough & ~ok):
        use = in_range[k].copy()
        for _ in range(2):
            a = np.column_stack([np.ones(use.sum()), xs[k, use], ys[k, use]])
            coef = np.linalg.lstsq(a, win[k, use], rcond=None)[0]
            fit = coef[0] + coef[1] * xs[k] + coef[2] * ys[k]
            use = in_range[k] & (np.abs(win[k] - fit) <= edge_threshold(coef[0], c))
        if use.sum() >= c.depth_inlier_fraction * count[k]:
            ok[k] = True
            z[k] = coef[0] + coef[1] * du[k] + coef[2] * dv[k]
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
    np.testing.assert_allclose(z, z_ref, rtol=1e-9, atol=0)


@pytest.mark.parametrize("shape", [(96, 9), (9, 128), (15, 15), (16, 17), (1, 40), (40, 1)])
def test_mask_near_the_erosion_square_is_the_opencv_one(shape):
    # Images about the size of the erosion square (15 x 15) and single rows or columns: the
    # ends of the one-pass mask, whose rows lag two behind its depth rows.
    c = dataclasses.replace(FeaturesConfig(), depth_edge_dilate_px=7, border_px=0)
    depth = np.ascontiguousarray(_depth(3)[: shape[0], : shape[1]])
    np.testing.assert_array_equal(trackable_mask(depth, c), _opencv_mask(depth, c))
    c = dataclasses.replace(c, depth_edge_dilate_px=1)
    np.testing.assert_array_equal(trackable_mask(depth, c), _opencv_mask(depth, c))


def _grazing_plane(h: int = 96, w: int = 64, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A plane turned 80 degrees from the image plane about the vertical, 1.6 m away at the
    middle column (depth 1.2-2.5 m across, 17-41 mm of depth a pixel), with the depth noise of
    the model; and its noise-free depth as a function of the column (f = 525)."""
    f, angle, z0 = 525.0, np.radians(80.0), 1.6
    d = z0 * np.cos(angle)

    def exact(col: np.ndarray) -> np.ndarray:
        return d / (np.sin(angle) * (col - (w - 1) / 2.0) / f + np.cos(angle))

    z = np.tile(exact(np.arange(w, dtype=float)), (h, 1))
    rng = np.random.default_rng(seed)
    noisy = z + 1.5e-3 * z**2 * rng.standard_normal(z.shape)
    return noisy.astype(np.float32), exact


def test_a_surface_at_a_grazing_angle_is_trackable_and_a_step_on_it_is_an_edge():
    # A door seen nearly edge-on spans more depth in 3x3 pixels than the edge threshold: by the
    # range alone, dilated, 6-12 % of its inside was trackable (seeds 0-2). Where the noise
    # bends a neighbourhood beyond the threshold the range decides, as before (94-99 % here).
    c = dataclasses.replace(FeaturesConfig(), border_px=0)
    depth, _ = _grazing_plane()
    r = c.depth_edge_dilate_px
    inner = trackable_mask(depth, c)[r:-r, r:-r] > 0
    assert inner.mean() > 0.9
    # A 12 cm step across it (the part's border, a door's front over its carcass).
    stepped = depth.copy()
    stepped[:, 32:] += 0.12
    mask = trackable_mask(stepped, c)
    assert not mask[:, 32 - r : 32 + r].any()
    assert (mask[r:-r, r : 32 - r - 1] > 0).mean() > 0.9


def test_robust_depth_on_a_grazing_surface_is_its_depth_at_the_sub_pixel_position():
    c = FeaturesConfig()
    depth, exact = _grazing_plane()
    h, w = depth.shape
    rng = np.random.default_rng(5)
    pixels = np.column_stack([rng.uniform(4, w - 5, 200), rng.uniform(4, h - 5, 200)])
    z, ok, slopes = window_depths(depth, pixels, c)
    assert ok.all()
    truth = exact(pixels[:, 0])
    sigma = 1.5e-3 * truth**2
    # Rounded to the pixel the depth would be off by up to half a pixel's depth, 8-20 mm: 1.1
    # sigma at the median, 2.2 at most.
    assert np.median(np.abs(z - truth) / sigma) < 0.5
    assert np.all(np.abs(z - truth) < 2.0 * sigma)
    true_slope = np.gradient(exact(np.arange(w, dtype=float)))[np.rint(pixels[:, 0]).astype(int)]
    np.testing.assert_allclose(slopes[:, 0], true_slope, rtol=0.2)
    assert np.all(np.abs(slopes[:, 1]) < 0.15 * np.abs(true_slope))


def test_slanted_covariance_moves_a_pixel_error_along_the_surface():
    # The covariance with the slopes is J diag(s_px^2, s_px^2, s_z^2) J^T for the Jacobian of
    # the point on the surface z(u, v), taken here by finite differences.
    from omip_py.estimator import CameraIntrinsics

    c = FeaturesConfig()
    intr = CameraIntrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
    pixels = np.array([[100.0, 50.0], [400.0, 300.0]])
    z = np.array([1.2, 2.5])
    slopes = np.array([[0.02, -0.004], [-0.03, 0.01]])

    def point(px, zz):
        return np.array([(px[0] - intr.cx) * zz / intr.fx, (px[1] - intr.cy) * zz / intr.fy, zz])

    cov = backproject_covariance(intr, pixels, z, c, slopes)
    flat = backproject_covariance(intr, pixels, z, c)
    for k in range(2):
        e = 1e-4
        ju = (point(pixels[k] + [e, 0], z[k] + slopes[k, 0] * e) - point(pixels[k], z[k])) / e
        jv = (point(pixels[k] + [0, e], z[k] + slopes[k, 1] * e) - point(pixels[k], z[k])) / e
        je = (point(pixels[k], z[k] + e) - point(pixels[k], z[k])) / e
        jac = np.column_stack([ju, jv, je])
        sz = c.depth_noise_coeff * z[k] ** 2
        var = np.diag([c.pixel_sigma_px**2, c.pixel_sigma_px**2, sz**2])
        np.testing.assert_allclose(cov[k], jac @ var @ jac.T, rtol=1e-4, atol=1e-12)
    # Without slopes: the fronto-parallel formula; with them, the depth is less certain by the
    # pixel noise times the slope.
    np.testing.assert_allclose(backproject_covariance(intr, pixels, z, c, np.zeros((2, 2))), flat,
                               rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(cov[:, 2, 2] - flat[:, 2, 2],
                               c.pixel_sigma_px**2 * (slopes**2).sum(axis=1), rtol=1e-9)


def test_robust_depth_on_a_grazing_surface_with_outliers_is_the_numpy_one():
    # The plane path, its refit on its inliers and its sub-pixel depth, against the numpy
    # formulation: a grazing plane with scattered wild depths, dropouts and a 12 cm step.
    depth, _ = _grazing_plane(seed=3)
    rng = np.random.default_rng(3)
    wild = rng.random(depth.shape) < 0.03
    depth[wild] = depth[wild] + rng.uniform(-0.3, 0.3, wild.sum()).astype(np.float32)
    depth[rng.random(depth.shape) < 0.03] = np.nan
    depth[:, 40:] += 0.12
    h, w = depth.shape
    pixels = np.column_stack([rng.uniform(-1, w, 400), rng.uniform(-1, h, 400)])
    c = FeaturesConfig()
    z, ok = robust_depth(depth, pixels, c)
    z_ref, ok_ref = _numpy_robust_depth(depth, pixels, c)
    plane = ok_ref & ~_numpy_robust_depth(depth, pixels, c, plane=False)[1]
    assert plane.sum() >= 50
    np.testing.assert_array_equal(ok, ok_ref)
    np.testing.assert_allclose(z, z_ref, rtol=1e-9, atol=0)

