"""Depth for level 1: the trackable-pixel mask, robust per-feature depth and 3D covariance."""

from __future__ import annotations

from typing import Any, cast

import cv2
import numpy as np

from omip_py.config import FeaturesConfig
from omip_py.estimator import CameraIntrinsics

__all__ = [
    "edge_threshold",
    "trackable_mask",
    "robust_depth",
    "backproject_covariance",
    "pixel_gate_radius",
]


def edge_threshold(z: np.ndarray, config: FeaturesConfig) -> np.ndarray:
    """Depth range (m) above which a neighbourhood at depth z (N,) straddles a depth edge."""
    return config.depth_edge_abs_m + config.depth_edge_sigmas * config.depth_noise_coeff * z**2


def trackable_mask(depth: np.ndarray, config: FeaturesConfig) -> np.ndarray:
    """Pixels where a feature may live: valid depth in range, away from depth edges.

    A pixel is on a depth edge when the depth range (max - min) of its 3x3 neighbourhood exceeds
    ``depth_edge_abs_m + depth_edge_sigmas * depth_noise_coeff * z**2`` (a multiple of the depth
    noise); isolated invalid pixels (sensor dropouts) are filled from their neighbours first,
    and the boundary of a wider hole is an edge. Edges and holes are dilated by
    ``depth_edge_dilate_px`` (a square).

    Args:
        depth: (H, W) float32 metres, NaN where invalid.
        config: the level's settings.

    Returns:
        (H, W) uint8, 255 where trackable and 0 elsewhere.
    """
    # OpenCV calls instead of numpy expressions: this runs on every pixel of every frame.
    valid = cv2.inRange(depth, config.depth_min_m, config.depth_max_m)  # NaN fails the range
    z = np.zeros_like(depth, dtype=np.float32)
    cv2.copyTo(depth.astype(np.float32, copy=False), valid, z)
    # Structured-light sensors drop scattered single pixels (2 % of a frame, changing every
    # frame): fill each from its largest valid 3x3 neighbour so that only holes wider than 3x3
    # count as invalid. Masking every dropout (dilated) would leave a third of the image.
    kernel3 = np.ones((3, 3), np.uint8)
    cv2.copyTo(cv2.dilate(z, kernel3), cv2.bitwise_not(valid), z)
    # OpenCV takes a scalar for src2; its type stubs admit arrays only.
    filled = cv2.compare(z, cast(Any, 0.0), cv2.CMP_GT)
    # Unfilled pixels are 0, so every boundary of a wide hole is a large jump, i.e. an edge.
    z_range = cv2.morphologyEx(z, cv2.MORPH_GRADIENT, kernel3)
    noise_scale = config.depth_edge_sigmas * config.depth_noise_coeff
    excess = cv2.addWeighted(z_range, 1.0, cv2.multiply(z, z), -noise_scale, 0.0)
    small = cv2.compare(excess, cast(Any, config.depth_edge_abs_m), cv2.CMP_LE)
    good = cv2.bitwise_and(small, filled)
    r = int(config.depth_edge_dilate_px)
    if r > 0:
        # A square (separable, hence cheap) rather than a disk.
        good = cv2.erode(
            good,
            np.ones((2 * r + 1, 2 * r + 1), np.uint8),
            borderType=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
    b = int(config.border_px)
    if b > 0:
        good[:b, :] = 0
        good[-b:, :] = 0
        good[:, :b] = 0
        good[:, -b:] = 0
    return good


def robust_depth(
    depth: np.ndarray, pixels: np.ndarray, config: FeaturesConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Median of the valid depths in a small window around each pixel.

    A window is rejected when fewer than ``depth_min_valid_fraction`` of its pixels are valid or
    when its valid depths straddle a depth edge: fewer than ``depth_inlier_fraction`` of them
    within the edge threshold of the median.

    Args:
        depth: (H, W) float32 metres, NaN where invalid.
        pixels: (N, 2) float (u, v).
        config: the level's settings.

    Returns:
        z: (N,) median depth, NaN where rejected.
        ok: (N,) bool, True where the depth is usable.
    """
    n = pixels.shape[0]
    if n == 0:
        return np.zeros(0), np.zeros(0, bool)
    h, w = depth.shape
    r = int(config.depth_window_px)
    offsets = np.arange(-r, r + 1)
    cols = np.clip(np.rint(pixels[:, 0]).astype(np.int64), 0, w - 1)
    rows = np.clip(np.rint(pixels[:, 1]).astype(np.int64), 0, h - 1)
    rr = np.clip(rows[:, None, None] + offsets[None, :, None], 0, h - 1)
    cc = np.clip(cols[:, None, None] + offsets[None, None, :], 0, w - 1)
    win = depth[rr, cc].reshape(n, -1).astype(np.float64)
    in_range = (win >= config.depth_min_m) & (win <= config.depth_max_m)
    win = np.where(in_range, win, np.nan)
    count = in_range.sum(axis=1)
    # NaNs sort last, so the valid values are the first `count` of each sorted row.
    srt = np.sort(win, axis=1)
    lo = np.clip((count - 1) // 2, 0, None)
    hi = np.clip(count // 2, 0, None)
    idx = np.arange(n)
    z = 0.5 * (srt[idx, lo] + srt[idx, hi])
    # A slanted surface spreads the window's depths evenly about the median; an edge puts a
    # second population far from it.
    near = np.abs(win - z[:, None]) <= edge_threshold(z, config)[:, None]
    inliers = near.sum(axis=1)
    ok = (count >= config.depth_min_valid_fraction * win.shape[1]) & (count > 0)
    ok &= inliers >= config.depth_inlier_fraction * count
    z = np.where(ok, z, np.nan)
    return z, ok


def backproject_covariance(
    intrinsics: CameraIntrinsics, pixels: np.ndarray, z: np.ndarray, config: FeaturesConfig
) -> np.ndarray:
    """3D covariance of back-projected features: pixel noise and depth noise sigma_z = c * z**2.

    With p = ((u - cx) z / fx, (v - cy) z / fy, z), the covariance is J diag(s_px^2, s_px^2,
    s_z^2) J^T with J the Jacobian of p in (u, v, z).

    Args:
        intrinsics: the camera.
        pixels: (N, 2) float.
        z: (N,) depths, metres.
        config: the level's settings.

    Returns:
        (N, 3, 3) covariances in the camera frame.
    """
    n = pixels.shape[0]
    jac = np.zeros((n, 3, 3))
    jac[:, 0, 0] = z / intrinsics.fx
    jac[:, 0, 2] = (pixels[:, 0] - intrinsics.cx) / intrinsics.fx
    jac[:, 1, 1] = z / intrinsics.fy
    jac[:, 1, 2] = (pixels[:, 1] - intrinsics.cy) / intrinsics.fy
    jac[:, 2, 2] = 1.0
    var = np.empty((n, 3))
    var[:, 0] = config.pixel_sigma_px**2
    var[:, 1] = config.pixel_sigma_px**2
    var[:, 2] = (config.depth_noise_coeff * z**2) ** 2
    return np.einsum("nij,nj,nkj->nik", jac, var, jac)


def pixel_gate_radius(
    intrinsics: CameraIntrinsics,
    points: np.ndarray,
    covariances: np.ndarray,
    config: FeaturesConfig,
) -> np.ndarray:
    """Gate radius (pixels) of predictions: ``gate_sigma`` standard deviations along the major axis
    of the projected covariance plus pixel noise, never below ``gate_min_px``.

    Args:
        intrinsics: the camera.
        points: (N, 3) predicted camera-frame positions (z > 0).
        covariances: (N, 3, 3) their covariances.
        config: the level's settings.

    Returns:
        (N,) radii in pixels.
    """
    n = points.shape[0]
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    jac = np.zeros((n, 2, 3))
    jac[:, 0, 0] = intrinsics.fx / z
    jac[:, 0, 2] = -intrinsics.fx * x / z**2
    jac[:, 1, 1] = intrinsics.fy / z
    jac[:, 1, 2] = -intrinsics.fy * y / z**2
    s = np.einsum("nij,njk,nlk->nil", jac, covariances, jac)
    a, b, c = s[:, 0, 0], s[:, 0, 1], s[:, 1, 1]
    # Largest eigenvalue of the symmetric 2x2 [[a, b], [b, c]].
    lam = 0.5 * (a + c) + np.sqrt(np.maximum(0.25 * (a - c) ** 2 + b**2, 0.0))
    sigma = np.sqrt(np.maximum(lam, 0.0) + config.pixel_sigma_px**2)
    radius = config.gate_sigma * sigma
    return np.maximum(np.nan_to_num(radius, nan=config.gate_min_px), config.gate_min_px)
