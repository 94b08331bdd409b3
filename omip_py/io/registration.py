"""Registering a depth image into the colour camera when the two come from different cameras.

Every valid depth pixel is back-projected with the depth camera (its distortion included), moved
into the colour camera by the extrinsic ``T_colour_depth`` and projected into the colour image.
A depth pixel covers its footprint there (its size scaled by the ratio of the focal lengths and
of the depths, so a coarser depth camera leaves no grid of holes), and where several land on one
colour pixel the nearest wins (z-buffer): the
background behind a foreground edge does not shine through. Colour pixels that no depth pixel
reaches (occlusion shadows, outside the depth camera's view) stay invalid (NaN).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from omip_py.estimator import CameraIntrinsics

__all__ = ["register_depth", "is_identity", "MAX_FOOTPRINT_PX"]

_MARGIN_PX = 0.02
SAME_SURFACE = 0.03
"""Neighbouring depth pixels whose depths differ by less than this share lie on one surface (the
gap between them is filled); across a larger step, the edge of an object, it is not."""
MAX_FOOTPRINT_PX = 6
"""The widest footprint (colour pixels) one depth pixel may fill; wider ones (a depth pixel seen
at a grazing angle, or across a depth edge) are clipped to it."""


def is_identity(T: np.ndarray, tol_m: float = 1e-4, tol_rad: float = 1e-4) -> bool:
    """True when the pose (4, 4) moves nothing by more than the tolerances."""
    T = np.asarray(T, dtype=float)
    angle = np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1.0, 1.0))
    return bool(np.linalg.norm(T[:3, 3]) <= tol_m and angle <= tol_rad)


def register_depth(depth: np.ndarray, depth_camera: CameraIntrinsics,
                   colour_camera: CameraIntrinsics, T_colour_depth: np.ndarray) -> np.ndarray:
    """The depth image as seen from the colour camera.

    Args:
        depth: (Hd, Wd) float32 metres in the depth camera, NaN invalid.
        depth_camera: the depth camera (a ``DistortedIntrinsics`` for a distorted one).
        colour_camera: the colour camera, whose image size the result has.
        T_colour_depth: (4, 4) pose of the depth camera in the colour camera (maps depth-camera
            coordinates to colour-camera coordinates).

    Returns:
        (H, W) float32 metres along the colour camera's optical axis, NaN where no depth pixel
        lands.
    """
    depth = np.asarray(depth, dtype=np.float32)
    H, W = colour_camera.height, colour_camera.width
    rows, cols = np.nonzero(np.isfinite(depth) & (depth > 0))
    if rows.size == 0:
        return np.full((H, W), np.nan, dtype=np.float32)
    if depth.shape != (depth_camera.height, depth_camera.width):
        raise ValueError(f"depth image {depth.shape[1]}x{depth.shape[0]} is not the depth "
                         f"camera's {depth_camera.width}x{depth_camera.height}")
    z = depth[rows, cols]
    R = np.asarray(T_colour_depth, dtype=np.float32)[:3, :3]
    t = np.asarray(T_colour_depth, dtype=np.float32)[:3, 3]
    rays = _rays(depth_camera)
    xn, yn = rays[0][rows, cols], rays[1][rows, cols]
    size_x, size_y = rays[2][rows, cols], rays[3][rows, cols]
    # p = R (z r) + t, with r the pixel's ray (x/z, y/z, 1).
    x, y, zc = ((R[i, 0] * xn + R[i, 1] * yn + R[i, 2]) * z + t[i] for i in range(3))
    uv = _project(colour_camera, x, y, zc)
    # The footprint of a depth pixel in the colour image reaches halfway to where its
    # neighbours on the same surface land (lens distortion of both cameras, slant and rotation
    # included); without such a neighbour, its size scaled by the focal lengths and the change
    # of depth. A hair of margin makes neighbours' footprints meet.
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = z / zc
    spans = _neighbour_spans(depth, rows, cols, uv)
    fallback = (colour_camera.fx * size_x * scale, 0.0, 0.0, colour_camera.fy * size_y * scale)
    du_col, du_row, dv_col, dv_row = (np.where(np.isfinite(sp), sp, fb)
                                      for sp, fb in zip(spans, fallback, strict=True))
    half = np.stack([0.5 * (du_col + du_row), 0.5 * (dv_col + dv_row)], axis=1) + _MARGIN_PX
    a, b = uv - half, uv + half
    # Colour pixels whose centres lie in the footprint; a footprint smaller than a pixel
    # takes the pixel nearest its centre.
    lo = np.ceil(a)
    hi = np.floor(b)
    small = hi < lo
    lo = np.where(small, np.rint(uv), lo)
    hi = np.where(small, lo, hi)
    ok = np.isfinite(lo).all(axis=1) & np.isfinite(hi).all(axis=1) & (zc > 0)
    ok &= (hi[:, 0] >= 0) & (lo[:, 0] < W) & (hi[:, 1] >= 0) & (lo[:, 1] < H)
    lo, hi, zc = lo[ok].astype(np.int32), hi[ok].astype(np.int32), zc[ok].astype(np.float32)
    hi = np.minimum(hi, lo + MAX_FOOTPRINT_PX - 1)
    # Footprints cut to the image, so every pixel they name exists.
    np.maximum(lo, 0, out=lo)
    np.minimum(hi, [W - 1, H - 1], out=hi)
    span_u, span_v = hi[:, 0] - lo[:, 0], hi[:, 1] - lo[:, 1]
    base = lo[:, 1] * W + lo[:, 0]
    index, value = [], []
    for dy in range(int(span_v.max(initial=0)) + 1):
        for dx in range(int(span_u.max(initial=0)) + 1):
            if dx == 0 and dy == 0:
                index.append(base)
                value.append(zc)
                continue
            sel = (span_u >= dx) & (span_v >= dy)
            index.append(base[sel] + (dy * W + dx))
            value.append(zc[sel])
    idx = np.concatenate(index)
    val = np.concatenate(value)
    # z-buffer: the nearest of the depths landing on a pixel wins.
    out = np.full(H * W, np.inf, dtype=np.float32)
    np.minimum.at(out, idx, val)
    out[np.isinf(out)] = np.nan
    return out.reshape(H, W)


def _neighbour_spans(depth: np.ndarray, rows: np.ndarray, cols: np.ndarray, uv: np.ndarray
                     ) -> tuple[np.ndarray, ...]:
    """How far (colour pixels) each depth pixel's neighbours on the same surface land from it:
    |du|, |dv| towards the column and the row neighbours (the mean of the two sides), NaN
    where no neighbour is on the same surface. Each (N,) for the pixels (rows, cols)."""
    H, W = depth.shape
    out = []
    for k in range(2):
        grid = np.full((H, W), np.nan, dtype=np.float32)
        grid[rows, cols] = uv[:, k]
        for axis in (1, 0):
            d = np.abs(np.diff(grid, axis=axis))
            z0 = depth[:, :-1] if axis == 1 else depth[:-1, :]
            z1 = depth[:, 1:] if axis == 1 else depth[1:, :]
            with np.errstate(invalid="ignore"):
                d[~(np.abs(z1 - z0) <= SAME_SURFACE * np.fmin(z0, z1))] = np.nan
            pad = np.full((H, 1) if axis == 1 else (1, W), np.nan, dtype=np.float32)
            forward = np.concatenate([d, pad], axis=axis)
            backward = np.concatenate([pad, d], axis=axis)
            f, b = forward[rows, cols], backward[rows, cols]
            out.append(np.where(np.isnan(f), b, np.where(np.isnan(b), f, 0.5 * (f + b))))
    return tuple(out)


@lru_cache(maxsize=4)
def _rays(camera: CameraIntrinsics) -> tuple[np.ndarray, ...]:
    """Per pixel of the camera (each (H, W) float32): its ray's normalised coordinates x/z and
    y/z (through the lens distortion, if any) and the pixel's size in them along x and y."""
    W, H = camera.width, camera.height
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))

    def normalised(uu: np.ndarray, vv: np.ndarray) -> np.ndarray:
        p = camera.backproject(np.stack([uu.ravel(), vv.ravel()], axis=1), np.ones(uu.size))
        return p[:, :2].reshape(H, W, 2)

    centre = normalised(u, v)
    size_x = np.linalg.norm(normalised(u + 0.5, v) - normalised(u - 0.5, v), axis=2)
    size_y = np.linalg.norm(normalised(u, v + 0.5) - normalised(u, v - 0.5), axis=2)
    return tuple(a.astype(np.float32) for a in (centre[..., 0], centre[..., 1], size_x, size_y))


def _project(camera: CameraIntrinsics, x: np.ndarray, y: np.ndarray, z: np.ndarray
             ) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points; NaN where z <= 0."""
    if type(camera) is not CameraIntrinsics:
        return camera.project(np.stack([x, y, z], axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(z > 0, np.float32(1.0) / z, np.float32(np.nan))
    return np.stack([np.float32(camera.fx) * x * inv + np.float32(camera.cx),
                     np.float32(camera.fy) * y * inv + np.float32(camera.cy)], axis=1)
