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
    "window_depths",
    "backproject_covariance",
    "pixel_gate_radius",
    "pixel_indices",
    "warm_up",
]


def edge_threshold(z: np.ndarray, config: FeaturesConfig) -> np.ndarray:
    """Depth range (m) above which a neighbourhood at depth z (N,) straddles a depth edge."""
    return config.depth_edge_abs_m + config.depth_edge_sigmas * config.depth_noise_coeff * z**2


def trackable_mask(depth: np.ndarray, config: FeaturesConfig) -> np.ndarray:
    """Pixels where a feature may live: valid depth in range, away from depth edges.

    A pixel is on a depth edge when the depth range (max - min) of its 3x3 neighbourhood exceeds
    ``depth_edge_abs_m + depth_edge_sigmas * depth_noise_coeff * z**2`` (a multiple of the depth
    noise) and the neighbourhood is not a plane: a surface seen at a grazing angle spans a wide
    depth range in 3x3 pixels (4 cm at 1.6 m and 80 degrees) with no edge in it. A plane's depth
    is nearly affine in the pixel, so its second differences through the pixel (along the row,
    the column and both diagonals) stay within the same threshold, while a step between two
    pixels of the neighbourhood shows in one of them in full. (A mixed pixel midway across an
    edge, on a straight line between its two sides, passes; its neighbours do not, and the
    dilation removes it.) Isolated invalid pixels (sensor
    dropouts) are filled from their neighbours first, and the boundary of a wider hole is an
    edge. Edges and holes are dilated by ``depth_edge_dilate_px`` (a square).

    Args:
        depth: (H, W) float32 metres, NaN where invalid.
        config: the level's settings.

    Returns:
        (H, W) uint8, 255 where trackable and 0 elsewhere.
    """
    # One compiled pass down the image over a few rows of scratch (``_trackable_rows``): this
    # runs on every pixel of every frame, and whole-image scratch images fell out of the cache
    # between their passes. Its float32 arithmetic is that of the OpenCV calls it replaces
    # (inRange, dilate, morphological gradient, addWeighted, compare against float32
    # thresholds, a square erosion), pixel for pixel.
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


def _workspace(width: int) -> dict[str, np.ndarray]:
    """Scratch rows of one image width for ``_trackable``, kept per thread: a few rows, which
    stay in the cache, instead of whole images."""
    cache = getattr(_workspaces, "by_width", None)
    if cache is None:
        cache = _workspaces.by_width = {}
    ws = cache.get(width)
    if ws is None:
        ws = {name: np.empty((3, width), np.float32)
              for name in ("z", "z_max", "filled", "top", "low")}
        ws["good"] = np.empty(width, np.uint8)
        ws["csum"] = np.empty(width + 1, np.int32)
        ws["across"] = np.empty(width, np.uint8)
        ws["down"] = np.empty(width, np.int32)
        cache.clear()
        cache[width] = ws
    return ws


def _trackable(
    depth: np.ndarray, lo: np.float32, hi: np.float32, minus_noise: np.float32,
    edge_abs: np.float32, r: int,
    border: int,
) -> np.ndarray:
    """``trackable_mask`` on a float32 depth image (see there); thresholds as float32."""
    ws = _workspace(depth.shape[1])
    out = np.zeros(depth.shape, np.uint8)
    _trackable_rows(depth, lo, hi, minus_noise, edge_abs, r, ws["z"], ws["z_max"],
                    ws["filled"], ws["top"], ws["low"], ws["good"], ws["csum"], ws["across"],
                    ws["down"], out)
    if border > 0:
        out[:border, :] = 0
        out[-border:, :] = 0
        out[:, :border] = 0
        out[:, -border:] = 0
    return out


@compiled()
def _row_max3(src: np.ndarray, dst: np.ndarray) -> None:
    """dst: the max of each element of the row ``src`` and its neighbours within the row."""
    w = src.shape[0]
    left, mid, right, inner = src[: w - 2], src[1 : w - 1], src[2:], dst[1 : w - 1]
    # Slices from zero: the form in which these loops are vectorised.
    for x in range(w - 2):
        inner[x] = max(left[x], mid[x], right[x])
    dst[0] = max(src[0], src[min(1, w - 1)])
    dst[w - 1] = max(src[max(w - 2, 0)], src[w - 1])


@compiled()
def _row_min3(src: np.ndarray, dst: np.ndarray) -> None:
    """dst: the min of each element of the row ``src`` and its neighbours within the row."""
    w = src.shape[0]
    left, mid, right, inner = src[: w - 2], src[1 : w - 1], src[2:], dst[1 : w - 1]
    for x in range(w - 2):
        inner[x] = min(left[x], mid[x], right[x])
    dst[0] = min(src[0], src[min(1, w - 1)])
    dst[w - 1] = min(src[max(w - 2, 0)], src[w - 1])


@compiled()
def _trackable_rows(
    depth: np.ndarray, lo: np.float32, hi: np.float32, minus_noise: np.float32,
    edge_abs: np.float32, r: int, z: np.ndarray, z_max: np.ndarray, filled: np.ndarray,
    top: np.ndarray, low: np.ndarray, good: np.ndarray, csum: np.ndarray, across: np.ndarray,
    down: np.ndarray, out: np.ndarray,
) -> None:
    """The mask into ``out`` (H, W) uint8 zeros, in one pass down the image that keeps three
    rows of each stage ((3, W) rings indexed by row modulo 3): row y's depth in range, row
    y - 1 filled, row y - 2 tested for an edge and eroded.

    Its float32 arithmetic is that of the OpenCV calls it replaces (inRange, dilate,
    morphological gradient, addWeighted, compare against float32 thresholds, a square erosion
    with the outside counting as an edge), pixel for pixel:
    - z: the depth where within [lo, hi] (NaN fails), else 0;
    - filled: z, or where out of range the largest z of the 3x3 neighbourhood within the image
      (isolated dropouts filled; the 3x3 extremes are taken along the row, then across rows);
    - good: the filled depth positive and its 3x3 range minus the noise allowance
      (``minus_noise`` z^2) within ``edge_abs``, or the largest magnitude of its four second
      differences through the pixel (row, column, diagonals; the neighbourhood clamped to the
      image) within the same (a plane);
    - out: 255 where the whole (2r + 1) square around is good and inside the image: ``across``
      marks the row's pixels whose run of good pixels spans the square's width (differences of
      the running count ``csum``), ``down`` counts the consecutive rows so marked at each
      column.
    """
    h, w = depth.shape
    one, nil = np.float32(1.0), np.float32(0.0)
    width = 2 * r + 1
    down[:] = 0
    for y in range(h + 2):
        if y < h:
            d, zy = depth[y], z[y % 3]
            for x in range(w):
                zy[x] = d[x] if (d[x] >= lo) & (d[x] <= hi) else nil  # NaN fails the range
            _row_max3(zy, z_max[y % 3])
        yf = y - 1
        if 0 <= yf < h:
            up, mid, dn = z_max[max(yf - 1, 0) % 3], z_max[yf % 3], z_max[min(yf + 1, h - 1) % 3]
            d, zy, f = depth[yf], z[yf % 3], filled[yf % 3]
            for x in range(w):
                grown = max(up[x], mid[x], dn[x])
                f[x] = zy[x] if (d[x] >= lo) & (d[x] <= hi) else grown
            _row_max3(f, top[yf % 3])
            _row_min3(f, low[yf % 3])
        yg = y - 2
        if 0 <= yg < h:
            t0, t1, t2 = top[max(yg - 1, 0) % 3], top[yg % 3], top[min(yg + 1, h - 1) % 3]
            l0, l1, l2 = low[max(yg - 1, 0) % 3], low[yg % 3], low[min(yg + 1, h - 1) % 3]
            f = filled[yg % 3]
            fu, fd = filled[max(yg - 1, 0) % 3], filled[min(yg + 1, h - 1) % 3]
            for x in range(w):
                v = f[x]
                allowance = (v * v) * minus_noise + nil
                z_range = max(t0[x], t1[x], t2[x]) - min(l0[x], l1[x], l2[x])
                xl, xr = max(x - 1, 0), min(x + 1, w - 1)
                twice = v + v
                bend = max(abs(f[xl] - twice + f[xr]), abs(fu[x] - twice + fd[x]),
                           abs(fu[xl] - twice + fd[xr]), abs(fu[xr] - twice + fd[xl]))
                flat = ((z_range * one + allowance <= edge_abs)
                        | (bend * one + allowance <= edge_abs))
                good[x] = 1 if flat & (v > nil) else 0
            # across: 1 where the (2r + 1) run centred there is all good, by the running count
            # of good pixels (one serial add a pixel, no branch), then its differences
            count = 0
            csum[0] = 0
            for x in range(w):
                count += good[x]
                csum[x + 1] = count
            across[:] = 0
            if w >= width:
                centre, ahead = across[r : w - r], csum[width:]
                for x in range(w - width + 1):
                    centre[x] = 1 if ahead[x] - csum[x] == width else 0
            for x in range(w):
                down[x] = (down[x] + 1) * across[x]
            if yg >= 2 * r:
                o = out[yg - r]
                for x in range(w):
                    o[x] = 255 if down[x] >= width else 0


def pixel_indices(pixels: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns (N,) int64 of pixels (N, 2) (u, v), rounded to the nearest and clipped
    to an image of ``height`` x ``width`` (np.clip's values, without its per-call checks)."""
    cols = np.minimum(np.maximum(np.rint(pixels[:, 0]).astype(np.int64), 0), width - 1)
    rows = np.minimum(np.maximum(np.rint(pixels[:, 1]).astype(np.int64), 0), height - 1)
    return rows, cols


def robust_depth(
    depth: np.ndarray, pixels: np.ndarray, config: FeaturesConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The depth of each pixel from the valid depths of a small window around it
    (``window_depths`` without the slopes)."""
    z, ok, _ = window_depths(depth, pixels, config)
    return z, ok


def window_depths(
    depth: np.ndarray, pixels: np.ndarray, config: FeaturesConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth and depth slope at each pixel from the valid depths of a small window around it.

    The depth is the median of the window's valid depths, moved along the window's slope to the
    pixel's sub-pixel position (half a pixel of a slanted floor is millimetres of depth). A
    window is rejected when fewer than ``depth_min_valid_fraction`` of its pixels are valid, or
    when its valid depths straddle a depth edge: fewer than ``depth_inlier_fraction`` of them
    within the edge threshold of the median -- unless they lie on a plane. A surface seen at a
    grazing angle spans more than the threshold within the window; then a plane is fitted (least
    squares, then again on its inliers), the window is kept when as many of its depths lie
    within the threshold of the plane, and the depth is the plane's at the pixel's sub-pixel
    position (one pixel of such a surface spans centimetres of depth).

    The slope (d z / d u, d z / d v) is the plane's, fitted to the depths that make the depth:
    the median's inliers (the feature's own surface beside an edge) or the plane's. It is what
    a pixel error does to the depth (``backproject_covariance``).

    Args:
        depth: (H, W) float32 metres, NaN where invalid.
        pixels: (N, 2) float (u, v).
        config: the level's settings.

    Returns:
        z: (N,) depth, NaN where rejected.
        ok: (N,) bool, True where the depth is usable.
        slopes: (N, 2) metres per pixel along u and v, 0 where rejected.
    """
    n = pixels.shape[0]
    if n == 0:
        return np.zeros(0), np.zeros(0, bool), np.zeros((0, 2))
    h, w = depth.shape
    rows, cols = pixel_indices(pixels, h, w)
    du = np.clip(pixels[:, 0] - cols, -0.5, 0.5).astype(np.float64)
    dv = np.clip(pixels[:, 1] - rows, -0.5, 0.5).astype(np.float64)
    return _window_depths(
        depth, rows, cols, du, dv, int(config.depth_window_px), float(config.depth_min_m),
        float(config.depth_max_m), float(config.depth_edge_abs_m),
        float(config.depth_edge_sigmas * config.depth_noise_coeff),
        float(config.depth_min_valid_fraction), float(config.depth_inlier_fraction),
    )


@compiled()
def _plane_fit(
    xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, use: np.ndarray, count: int
) -> tuple[bool, float, float, float]:
    """Least-squares plane z = c + gx x + gy y through the samples ``use`` of the first ``count``
    (x, y, z): whether it is determined, c, gx, gy."""
    s1 = sx = sy = sxx = sxy = syy = sz = sxz = syz = 0.0
    for j in range(count):
        if use[j]:
            x, y, v = xs[j], ys[j], zs[j]
            s1 += 1.0
            sx += x
            sy += y
            sxx += x * x
            sxy += x * y
            syy += y * y
            sz += v
            sxz += x * v
            syz += y * v
    if s1 < 3.0:
        return False, 0.0, 0.0, 0.0
    # Centred normal equations: the 2x2 of the slopes, then the intercept.
    mx, my, mz = sx / s1, sy / s1, sz / s1
    a, b, d = sxx - s1 * mx * mx, sxy - s1 * mx * my, syy - s1 * my * my
    ex, ey = sxz - s1 * mx * mz, syz - s1 * my * mz
    det = a * d - b * b
    if det <= 1e-9 * max(a * d, 1e-300):
        return False, 0.0, 0.0, 0.0
    gx = (d * ex - b * ey) / det
    gy = (a * ey - b * ex) / det
    return True, mz - gx * mx - gy * my, gx, gy


@compiled()
def _window_depths(
    depth: np.ndarray, rows: np.ndarray, cols: np.ndarray, du: np.ndarray, dv: np.ndarray,
    r: int, lo: float, hi: float, edge_abs: float, edge_scale: float, min_valid: float,
    min_inliers: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``window_depths`` at the pixels (rows, cols) (N,), sub-pixel offsets (du, dv) (see
    there): each window clipped to the image, its valid depths (in [lo, hi], as float64) sorted
    for the median, the edge threshold ``edge_abs + edge_scale z^2``."""
    h, w = depth.shape
    n = rows.size
    side = 2 * r + 1
    z = np.empty(n)
    ok = np.zeros(n, np.bool_)
    slopes = np.zeros((n, 2))
    vals = np.empty(side * side)
    xs = np.empty(side * side)
    ys = np.empty(side * side)
    zs = np.empty(side * side)
    use = np.zeros(side * side, np.bool_)
    for k in range(n):
        count = 0
        for dy in range(-r, r + 1):
            y = min(max(rows[k] + dy, 0), h - 1)
            for dx in range(-r, r + 1):
                x = min(max(cols[k] + dx, 0), w - 1)
                v = np.float64(depth[y, x])
                if v >= lo and v <= hi:
                    xs[count], ys[count], zs[count] = x - cols[k], y - rows[k], v
                    # insertion into the sorted valid values
                    j = count
                    while j > 0 and vals[j - 1] > v:
                        vals[j] = vals[j - 1]
                        j -= 1
                    vals[j] = v
                    count += 1
        z[k] = np.nan
        if count == 0:
            continue
        zk = 0.5 * (vals[(count - 1) // 2] + vals[count // 2])
        thr = edge_abs + edge_scale * (zk * zk)
        inliers = 0
        for j in range(count):
            use[j] = abs(zs[j] - zk) <= thr
            inliers += use[j]
        enough = count >= min_valid * (side * side)
        if enough and inliers >= min_inliers * count:
            ok[k] = True
            z[k] = zk
            fitted, _, gx, gy = _plane_fit(xs, ys, zs, use, count)
            if fitted:
                slopes[k, 0], slopes[k, 1] = gx, gy
                z[k] = zk + gx * du[k] + gy * dv[k]
            continue
        if not enough:
            continue
        # A surface at a grazing angle: a plane through the window, refitted on its inliers.
        for j in range(count):
            use[j] = True
        for _ in range(2):
            fitted, c0, gx, gy = _plane_fit(xs, ys, zs, use, count)
            if not fitted:
                break
            thr = edge_abs + edge_scale * (c0 * c0)
            inliers = 0
            for j in range(count):
                use[j] = abs(zs[j] - (c0 + gx * xs[j] + gy * ys[j])) <= thr
                inliers += use[j]
        if fitted and inliers >= min_inliers * count:
            ok[k] = True
            z[k] = c0 + gx * du[k] + gy * dv[k]
            slopes[k, 0], slopes[k, 1] = gx, gy
    return z, ok, slopes


def backproject_covariance(
    intrinsics: CameraIntrinsics, pixels: np.ndarray, z: np.ndarray, config: FeaturesConfig,
    slopes: np.ndarray | None = None,
) -> np.ndarray:
    """3D covariance of back-projected features: pixel noise and depth noise sigma_z = c * z**2.

    With p = ((u - cx) z / fx, (v - cy) z / fy, z), the covariance is J diag(s_px^2, s_px^2,
    s_z^2) J^T with J the Jacobian of p in (u, v, z). On a slanted surface a pixel error moves
    the point along the surface, so its depth too: with ``slopes`` (d z / d u, d z / d v), the
    pixel columns of J carry the depth's change (a surface seen at 80 degrees, 2 cm of depth a
    pixel, makes its features' depth that uncertain along the surface).

    Args:
        intrinsics: the camera.
        pixels: (N, 2) float.
        z: (N,) depths, metres.
        config: the level's settings.
        slopes: (N, 2) metres per pixel, or None for a fronto-parallel surface.

    Returns:
        (N, 3, 3) covariances in the camera frame.
    """
    if slopes is not None:
        return _slanted_covariance(intrinsics, pixels, z, config, slopes)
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


def _slanted_covariance(
    intrinsics: CameraIntrinsics, pixels: np.ndarray, z: np.ndarray, config: FeaturesConfig,
    slopes: np.ndarray,
) -> np.ndarray:
    """``backproject_covariance`` with the depth slopes: s_px^2 (Ju Ju^T + Jv Jv^T) + s_z^2 Je
    Je^T, Ju = (z / fx + a gx, b gx, gx), Jv = (a gy, z / fy + b gy, gy), Je = (a, b, 1)."""
    a = (pixels[:, 0] - intrinsics.cx) / intrinsics.fx
    b = (pixels[:, 1] - intrinsics.cy) / intrinsics.fy
    gx, gy = slopes[:, 0], slopes[:, 1]
    ones = np.ones_like(a)
    ju = np.stack([z / intrinsics.fx + a * gx, b * gx, gx], axis=1)
    jv = np.stack([a * gy, z / intrinsics.fy + b * gy, gy], axis=1)
    je = np.stack([a, b, ones], axis=1)
    s2 = config.pixel_sigma_px**2
    vz = (config.depth_noise_coeff * z**2) ** 2
    return (s2 * (ju[:, :, None] * ju[:, None, :] + jv[:, :, None] * jv[:, None, :])
            + vz[:, None, None] * (je[:, :, None] * je[:, None, :]))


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
