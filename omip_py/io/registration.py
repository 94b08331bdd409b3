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

import numpy as np

from omip_py.estimator import CameraIntrinsics

__all__ = ["register_depth", "is_identity", "MAX_FOOTPRINT_PX"]

_MARGIN_PX = 0.02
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
    z = depth[rows, cols]
    R = np.asarray(T_colour_depth, dtype=np.float32)[:3, :3]
    t = np.asarray(T_colour_depth, dtype=np.float32)[:3, 3]
    xn, yn = _normalised(depth_camera, cols.astype(np.float32), rows.astype(np.float32))
    # p = R (z r) + t, with r the pixel's ray (x/z, y/z, 1).
    x, y, zc = ((R[i, 0] * xn + R[i, 1] * yn + R[i, 2]) * z + t[i] for i in range(3))
    uv = _project(colour_camera, x, y, zc)
    # The footprint of a depth pixel in the colour image: its size scaled by the focal lengths
    # and the change of depth, with a hair of margin so that neighbours' footprints meet.
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = z / zc
    half = np.stack([0.5 * colour_camera.fx / depth_camera.fx * scale,
                     0.5 * colour_camera.fy / depth_camera.fy * scale], axis=1) + _MARGIN_PX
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


def _normalised(camera: CameraIntrinsics, u: np.ndarray, v: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates (x/z, y/z) of pixels, through the camera's distortion if any."""
    if type(camera) is CameraIntrinsics:
        return ((u - np.float32(camera.cx)) * np.float32(1 / camera.fx),
                (v - np.float32(camera.cy)) * np.float32(1 / camera.fy))
    xn = camera.backproject(np.stack([u, v], axis=1), np.ones(u.shape)).astype(np.float32)
    return xn[:, 0], xn[:, 1]


def _project(camera: CameraIntrinsics, x: np.ndarray, y: np.ndarray, z: np.ndarray
             ) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points; NaN where z <= 0."""
    if type(camera) is not CameraIntrinsics:
        return camera.project(np.stack([x, y, z], axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(z > 0, np.float32(1.0) / z, np.float32(np.nan))
    return np.stack([np.float32(camera.fx) * x * inv + np.float32(camera.cx),
                     np.float32(camera.fy) * y * inv + np.float32(camera.cy)], axis=1)
