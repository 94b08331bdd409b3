"""The space the static scene left free: what is seen in front of its first surface moved there.

The first depth image shows, along every ray, the nearest surface of the scene as it was. Nothing
static can later appear in front of that surface: a point that does (a lid lifted past vertical,
a door swung open towards the camera, the other face of a part that turned) lies in space that was
seen empty, so it is on something that moved there. A part that has stopped looks still, as the
static scene does, and its features' motion cannot tell the two apart; this can, and it keeps the
static body from taking the features detected on a part after it stopped.

The test is one-sided and conservative. Behind the first surface nothing is decided (a scene
revealed behind a part that moved away is static). The surface is read over a window around the
pixel the point projects to, and a window that is not one surface decides nothing: one with an
invalid pixel, or whose depths span more than the margin (a depth edge of the first view, where
a static point on the near side, projected a few pixels off by the camera's error, would land on
the far side). A point counts as in front only by more than a margin of the depth noise.
"""

from __future__ import annotations

import cv2
import numpy as np

from omip_py.estimator import CameraIntrinsics

__all__ = ["FreeSpace"]


class FreeSpace:
    """The first depth image of the static scene, seen from ``T_c0_cr`` (its camera in camera0).

    Args:
        depth: (H, W) float32 metres, NaN (or <= 0) where invalid.
        intrinsics: its camera.
        T_c0_cr: the pose (4, 4) of its camera in camera0.
        window_px: half side of the window the surface is read over.
        margin_m: least distance in front of the surface, in metres...
        sigmas: ... plus this many depth-noise standard deviations (``noise_coeff * z**2``).
        noise_coeff: the depth noise model's coefficient.
    """

    def __init__(
        self,
        depth: np.ndarray,
        intrinsics: CameraIntrinsics,
        T_c0_cr: np.ndarray,
        window_px: int,
        margin_m: float,
        sigmas: float,
        noise_coeff: float,
    ) -> None:
        d = np.nan_to_num(np.asarray(depth, dtype=np.float32), nan=0.0)
        d[d < 0] = 0.0
        side = 2 * window_px + 1
        # The window's smallest and largest depths; an invalid pixel (0) makes the smallest 0,
        # which decides nothing, as does a window that spans more than the margin.
        kernel = np.ones((side, side), np.uint8)
        nearest = cv2.erode(d, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0.0)
        farthest = cv2.dilate(d, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0.0)
        spread = farthest - nearest
        nearest[spread > margin_m + sigmas * noise_coeff * nearest**2] = 0.0
        self._nearest = nearest
        self._depth = np.where(d > 0, d, np.nan).astype(np.float32)
        self._T_c0_cr = np.asarray(T_c0_cr, dtype=float).copy()
        self._intrinsics = intrinsics
        self._T_cr_c0 = np.linalg.inv(np.asarray(T_c0_cr, dtype=float))
        self._margin, self._sigmas, self._coeff = float(margin_m), float(sigmas), float(noise_coeff)

    def _pixels(self, points_c0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                      np.ndarray]:
        """The first view's pixel (u, v) (N,) of points (N, 3) in camera0, their depth there,
        and whether they project into it."""
        p = np.asarray(points_c0, dtype=float).reshape(-1, 3)
        q = p @ self._T_cr_c0[:3, :3].T + self._T_cr_c0[:3, 3]
        intr = self._intrinsics
        h, w = self._nearest.shape
        z = q[:, 2]
        ok = np.isfinite(z) & (z > 1e-6)
        zs = np.where(ok, z, 1.0)
        u = np.rint(intr.fx * q[:, 0] / zs + intr.cx)
        v = np.rint(intr.fy * q[:, 1] / zs + intr.cy)
        ok &= (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
        return np.where(ok, u, 0).astype(np.int64), np.where(ok, v, 0).astype(np.int64), z, ok

    def surface_points(self, points_c0: np.ndarray) -> np.ndarray:
        """The first surface (N, 3), in camera0, along the first view's rays through the points
        (N, 3): where what is in front of it now was seen behind; NaN where that view had no
        depth or does not see them."""
        u, v, _, ok = self._pixels(points_c0)
        out = np.full((len(u), 3), np.nan)
        if not ok.any():
            return out
        z = self._depth[v[ok], u[ok]].astype(float)
        intr = self._intrinsics
        q = np.stack([(u[ok] - intr.cx) / intr.fx * z, (v[ok] - intr.cy) / intr.fy * z, z], 1)
        out[ok] = q @ self._T_c0_cr[:3, :3].T + self._T_c0_cr[:3, 3]
        return out

    def in_front(self, points_c0: np.ndarray) -> np.ndarray:
        """(N,) bool: which points (N, 3) in camera0 lie in front of the first surface."""
        p = np.asarray(points_c0, dtype=float)
        out = np.zeros(len(p), bool)
        if len(p) == 0:
            return out
        u, v, z, ok = self._pixels(p)
        idx = np.flatnonzero(ok)
        surface = self._nearest[v[idx], u[idx]].astype(float)
        limit = surface - (self._margin + self._sigmas * self._coeff * surface**2)
        out[idx] = (surface > 0) & (z[idx] < limit)
        return out
