"""Depth for level 1: the trackable-pixel mask, robust per-feature depth and 3D covariance."""

from __future__ import annotations

import threading

import numpy as np

from omip_py.compiled import compiled
from omip_py.config import FeaturesConfig
from omip_py.estimator import CameraIntrinsics

__all__ = [
    "edge_threshold",
    "trackable_mask",
    "robust_depth",
    "backproject_covariance",
    "pixel_gate_radius",
    "warm_up",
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
    # Compiled passes over preallocated images (``_trackable``): this runs on every pixel of
    # every frame. Their float32 arithmetic is that of the OpenCV calls they replace (inRange,
    # dilate, morphological gradient, addWeighted, compare against float32 thresholds, a
    # square erosion), pixel for pixel.
    return _trackable(
        np.ascontiguousarray(depth, dtype=np.float32),
        np.float32(config.depth_min_m),
        np.float32(config.depth_max_m),
        np.float32(-config.depth_edge_sigmas * config.depth_noise_coeff),
        np.float32(config.depth_edge_abs_m),
        int(config.depth_edge_dilate_px),
        int(config.border_px),
    )


_workspaces = threading.local()


def _workspace(shape: tuple[int, int]) -> dict[str, np.ndarray]:
    """Scratch images of one shape for ``_trackable``, kept per thread: fresh ones each frame
    cost more in page faults than the passes over them."""
    cache = getattr(_workspaces, "by_shape", None)
    if cache is None:
        cache = _workspaces.by_shape = {}
    ws = cache.get(shape)
    if ws is None:
        h, w = shape
        ws = {name: np.empty(shape, np.float32) for name in ("z", "grown", "top", "low")}
        ws["rows"] = np.empty(shape, np.float32)
        ws["good"] = np.empty(shape, np.uint8)
        ws["run"] = np.empty((h, w + 1), np.int32)
        ws["along"] = np.empty((h + 1, w), np.int32)
        cache.clear()
        cache[shape] = ws
    return ws


def _trackable(
    depth: np.ndarray, lo: np.float32, hi: np.float32, minus_noise: np.float32,
    edge_abs: np.float32, r: int,
    border: int,
) -> np.ndarray:
    """``trackable_mask`` on a float32 depth image (see there); thresholds as float32.

    A sequence of compiled passes called from here (called from one compiled function, the
    3x3 extremes were no longer vectorised)."""
    ws = _workspace(depth.shape)
    z, grown, top, low, rows = ws["z"], ws["grown"], ws["top"], ws["low"], ws["rows"]
    _in_range(depth, lo, hi, z)
    # Structured-light sensors drop scattered single pixels (2 % of a frame, changing every
    # frame): fill each from its largest valid 3x3 neighbour so that only holes wider than 3x3
    # count as invalid. Masking every dropout (dilated) would leave a third of the image.
    _extreme3(z, True, rows, grown)
    _fill(z, grown, depth, lo, hi)
    # Unfilled pixels are 0, so every boundary of a wide hole is a large jump, i.e. an edge.
    _extreme3(z, True, rows, top)
    _extreme3(z, False, rows, low)
    _edge_free(z, top, low, minus_noise, edge_abs, ws["good"])
    out = np.zeros(depth.shape, np.uint8)
    _erode(ws["good"], r, ws["run"], ws["along"], out)
    if border > 0:
        out[:border, :] = 0
        out[-border:, :] = 0
        out[:, :border] = 0
        out[:, -border:] = 0
    return out


@compiled()
def _extreme3(a: np.ndarray, largest: bool, rows: np.ndarray, out: np.ndarray) -> None:
    """Max (or min) of each pixel's 3x3 neighbourhood within the image into ``out`` (cv2.dilate
    or erode with a 3x3 square and the default border, which leaves the outside out); ``rows``
    is scratch of a's shape."""
    h, w = a.shape
    for y in range(h):
        src, dst = a[y], rows[y]
        left, mid, right, inner = src[: w - 2], src[1 : w - 1], src[2:], dst[1 : w - 1]
        # Slices from zero: the form in which these loops are vectorised.
        if largest:
            for x in range(w - 2):
                inner[x] = max(left[x], mid[x], right[x])
            dst[0] = max(src[0], src[min(1, w - 1)])
            dst[w - 1] = max(src[max(w - 2, 0)], src[w - 1])
        else:
            for x in range(w - 2):
                inner[x] = min(left[x], mid[x], right[x])
            dst[0] = min(src[0], src[min(1, w - 1)])
            dst[w - 1] = min(src[max(w - 2, 0)], src[w - 1])
    for y in range(h):
        up, mid, down, dst = rows[max(y - 1, 0)], rows[y], rows[min(y + 1, h - 1)], out[y]
        if largest:
            for x in range(w):
                dst[x] = max(up[x], mid[x], down[x])
        else:
            for x in range(w):
                dst[x] = min(up[x], mid[x], down[x])


@compiled()
def _in_range(depth: np.ndarray, lo: np.float32, hi: np.float32, z: np.ndarray) -> None:
    """z: the depth where within [lo, hi] (NaN fails), else 0."""
    h, w = depth.shape
    nil = np.float32(0.0)
    for y in range(h):
        d, zy = depth[y], z[y]
        for x in range(w):
            zy[x] = d[x] if (d[x] >= lo) & (d[x] <= hi) else nil  # NaN fails the range


@compiled()
def _fill(
    z: np.ndarray, grown: np.ndarray, depth: np.ndarray, lo: np.float32, hi: np.float32
) -> None:
    """Pixels of ``depth`` out of range take ``grown`` (in place in z, which ``_in_range`` made:
    the depth where in range, else 0)."""
    h, w = z.shape
    nil = np.float32(0.0)
    if lo > nil:
        # z is positive exactly where the depth is in range: a select the loop vectorises
        for y in range(h):
            zy, gy = z[y], grown[y]
            for x in range(w):
                zy[x] = zy[x] if zy[x] > nil else gy[x]
        return
    for y in range(h):
        d, zy, gy = depth[y], z[y], grown[y]
        for x in range(w):
            zy[x] = zy[x] if (d[x] >= lo) & (d[x] <= hi) else gy[x]


@compiled()
def _edge_free(
    z: np.ndarray, top: np.ndarray, low: np.ndarray, minus_noise: np.float32,
    edge_abs: np.float32,
    good: np.ndarray,
) -> None:
    """good: 1 where the depth is positive and its 3x3 range minus the noise allowance is within
    ``edge_abs`` (cv2.addWeighted's float32 arithmetic), else 0."""
    h, w = z.shape
    one, nil = np.float32(1.0), np.float32(0.0)
    for y in range(h):
        zy, ty, ly, gy = z[y], top[y], low[y], good[y]
        for x in range(w):
            v = zy[x]
            excess = (ty[x] - ly[x]) * one + (v * v) * minus_noise + nil
            gy[x] = 1 if (excess <= edge_abs and v > nil) else 0


@compiled()
def _erode(
    good: np.ndarray, r: int, run: np.ndarray, along: np.ndarray, out: np.ndarray
) -> None:
    """out: 255 where every pixel of the (2r + 1) square around is good and inside the image (a
    square erosion, the outside counting as an edge), else left 0: along the rows and then the
    columns, by counts of good pixels over the window from running sums (``run`` (H, W + 1)
    and ``along`` (H + 1, W) scratch)."""
    h, w = good.shape
    for y in range(h):
        g, c = good[y], run[y]
        c[0] = 0
        for x in range(w):
            c[x + 1] = c[x] + g[x]
    width = 2 * r + 1
    along[0, :] = 0
    for y in range(h):
        c, a_prev, a_next = run[y], along[y], along[y + 1]
        for x in range(w):
            a_next[x] = a_prev[x]
        if w + 1 - width <= 0:
            continue
        ahead, behind, inner = c[width:], c[: w + 1 - width], a_next[r : w - r]
        for x in range(w + 1 - width):
            inner[x] += 1 if ahead[x] - behind[x] == width else 0
    for y in range(r, h - r):
        ahead, behind, o = along[y + r + 1], along[y - r], out[y]
        for x in range(w):
            o[x] = 255 if ahead[x] - behind[x] == width else 0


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
    cols = np.clip(np.rint(pixels[:, 0]).astype(np.int64), 0, w - 1)
    rows = np.clip(np.rint(pixels[:, 1]).astype(np.int64), 0, h - 1)
    return _window_depths(
        depth, rows, cols, int(config.depth_window_px), float(config.depth_min_m),
        float(config.depth_max_m), float(config.depth_edge_abs_m),
        float(config.depth_edge_sigmas * config.depth_noise_coeff),
        float(config.depth_min_valid_fraction), float(config.depth_inlier_fraction),
    )


@compiled()
def _window_depths(
    depth: np.ndarray, rows: np.ndarray, cols: np.ndarray, r: int, lo: float, hi: float,
    edge_abs: float, edge_scale: float, min_valid: float, min_inliers: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``robust_depth`` at the pixels (rows, cols) (N,) (see there): each window clipped to the
    image, its valid depths (in [lo, hi], as float64) sorted for the median, the edge threshold
    ``edge_abs + edge_scale z^2``."""
    h, w = depth.shape
    n = rows.size
    side = 2 * r + 1
    z = np.empty(n)
    ok = np.zeros(n, np.bool_)
    vals = np.empty(side * side)
    for k in range(n):
        count = 0
        for dy in range(-r, r + 1):
            y = min(max(rows[k] + dy, 0), h - 1)
            for dx in range(-r, r + 1):
                x = min(max(cols[k] + dx, 0), w - 1)
                v = np.float64(depth[y, x])
                if v >= lo and v <= hi:
                    # insertion into the sorted valid values
                    j = count
                    while j > 0 and vals[j - 1] > v:
                        vals[j] = vals[j - 1]
                        j -= 1
                    vals[j] = v
                    count += 1
        if count == 0:
            z[k] = np.nan
            continue
        zk = 0.5 * (vals[(count - 1) // 2] + vals[count // 2])
        thr = edge_abs + edge_scale * (zk * zk)
        inliers = 0
        for j in range(count):
            if abs(vals[j] - zk) <= thr:
                inliers += 1
        good = count >= min_valid * (side * side) and inliers >= min_inliers * count
        ok[k] = good
        z[k] = zk if good else np.nan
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
    # J diag(var) J^T in closed form, J = [[z / fx, 0, a], [0, z / fy, b], [0, 0, 1]] with
    # a = (u - cx) / fx and b = (v - cy) / fy: the products and sums in the order of the
    # three-operand einsum it replaces (the same numbers, a third of the time).
    n = pixels.shape[0]
    sx = z / intrinsics.fx
    sy = z / intrinsics.fy
    a = (pixels[:, 0] - intrinsics.cx) / intrinsics.fx
    b = (pixels[:, 1] - intrinsics.cy) / intrinsics.fy
    s2 = config.pixel_sigma_px**2
    vz = (config.depth_noise_coeff * z**2) ** 2
    az, bz = a * vz, b * vz
    out = np.empty((n, 3, 3))
    out[:, 0, 0] = sx * s2 * sx + az * a
    out[:, 0, 1] = az * b
    out[:, 0, 2] = az
    out[:, 1, 0] = bz * a
    out[:, 1, 1] = sy * s2 * sy + bz * b
    out[:, 1, 2] = bz
    out[:, 2, 0] = vz * a
    out[:, 2, 1] = vz * b
    out[:, 2, 2] = vz
    return out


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
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    # J C J^T of the projection's Jacobian J = [[j0, 0, j2], [0, k1, k2]], in closed form: the
    # terms in the order of the three-operand einsum it replaces (the same numbers).
    j0, j2 = intrinsics.fx / z, -intrinsics.fx * x / z**2
    k1, k2 = intrinsics.fy / z, -intrinsics.fy * y / z**2
    C = covariances
    a = (j0 * C[:, 0, 0]) * j0 + (j0 * C[:, 0, 2]) * j2 + (j2 * C[:, 2, 0]) * j0 + (
        j2 * C[:, 2, 2]) * j2
    b = (j0 * C[:, 0, 1]) * k1 + (j0 * C[:, 0, 2]) * k2 + (j2 * C[:, 2, 1]) * k1 + (
        j2 * C[:, 2, 2]) * k2
    c = (k1 * C[:, 1, 1]) * k1 + (k1 * C[:, 1, 2]) * k2 + (k2 * C[:, 2, 1]) * k1 + (
        k2 * C[:, 2, 2]) * k2
    # Largest eigenvalue of the symmetric 2x2 [[a, b], [b, c]].
    lam = 0.5 * (a + c) + np.sqrt(np.maximum(0.25 * (a - c) ** 2 + b**2, 0.0))
    sigma = np.sqrt(np.maximum(lam, 0.0) + config.pixel_sigma_px**2)
    radius = config.gate_sigma * sigma
    return np.maximum(np.nan_to_num(radius, nan=config.gate_min_px), config.gate_min_px)


def warm_up() -> None:
    """Load (or compile) the compiled passes now rather than on the first frame."""
    depth = np.ones((8, 8), np.float32)
    trackable_mask(depth, FeaturesConfig())
    robust_depth(depth, np.full((1, 2), 4.0), FeaturesConfig())
