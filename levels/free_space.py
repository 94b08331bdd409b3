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

from omip_py.compiled import compiled
from omip_py.estimator import CameraIntrinsics

__all__ = ["FreeSpace", "warm_up"]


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

    def grid(
        self, depth: np.ndarray, intrinsics: CameraIntrinsics, T_c0_ck: np.ndarray, step: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Every ``step``-th pixel of a depth image (H, W) seen from ``T_c0_ck``: its point
        (h, w, 3) in camera0 (NaN where invalid) and whether it lies in front of the first
        surface (h, w) (``in_front``, in one compiled pass)."""
        d = np.ascontiguousarray(depth, dtype=np.float32)
        half = step // 2
        h, w = (d.shape[0] - half + step - 1) // step, (d.shape[1] - half + step - 1) // step
        points = np.empty((h, w, 3))
        ahead = np.zeros((h, w), np.bool_)
        K0, K = self._intrinsics, intrinsics
        _grid(d, step, K.fx, K.fy, K.cx, K.cy, np.asarray(T_c0_ck, dtype=float), self._T_cr_c0,
              self._nearest, K0.fx, K0.fy, K0.cx, K0.cy, self._margin, self._sigmas, self._coeff,
              points, ahead)
        return points, ahead


@compiled()
def _grid(depth: np.ndarray, step: int, fx: float, fy: float, cx: float, cy: float,
          T: np.ndarray, T_r: np.ndarray, nearest: np.ndarray, fx0: float, fy0: float,
          cx0: float, cy0: float, margin: float, sigmas: float, coeff: float,
          points: np.ndarray, ahead: np.ndarray) -> None:
    """``FreeSpace.grid``'s pass: back-projected, carried into camera0 (T), into the first
    camera (T_r) and tested against its surface (``nearest``) as ``in_front`` does."""
    h, w = ahead.shape
    H, W = nearest.shape
    half = step // 2
    for i in range(h):
        v = half + i * step
        for j in range(w):
            u = half + j * step
            z = depth[v, u]
            if not (z > 0.0) or not np.isfinite(z):
                points[i, j, 0] = points[i, j, 1] = points[i, j, 2] = np.nan
                continue
            x, y = (u - cx) / fx * z, (v - cy) / fy * z
            p0 = T[0, 0] * x + T[0, 1] * y + T[0, 2] * z + T[0, 3]
            p1 = T[1, 0] * x + T[1, 1] * y + T[1, 2] * z + T[1, 3]
            p2 = T[2, 0] * x + T[2, 1] * y + T[2, 2] * z + T[2, 3]
            points[i, j, 0], points[i, j, 1], points[i, j, 2] = p0, p1, p2
            q0 = T_r[0, 0] * p0 + T_r[0, 1] * p1 + T_r[0, 2] * p2 + T_r[0, 3]
            q1 = T_r[1, 0] * p0 + T_r[1, 1] * p1 + T_r[1, 2] * p2 + T_r[1, 3]
            q2 = T_r[2, 0] * p0 + T_r[2, 1] * p1 + T_r[2, 2] * p2 + T_r[2, 3]
            if q2 <= 1e-6:
                continue
            uu = np.rint(fx0 * q0 / q2 + cx0)
            vv = np.rint(fy0 * q1 / q2 + cy0)
            if uu < 0 or uu > W - 1 or vv < 0 or vv > H - 1:
                continue
            surface = float(nearest[int(vv), int(uu)])
            if surface > 0.0 and q2 < surface - (margin + sigmas * coeff * surface * surface):
                ahead[i, j] = True


def warm_up() -> None:
    """Compile the grid pass (on disk once; in each new process otherwise)."""
    _grid(np.ones((4, 4), np.float32), 2, 1.0, 1.0, 1.0, 1.0, np.eye(4), np.eye(4),
          np.ones((4, 4), np.float32), 1.0, 1.0, 1.0, 1.0, 0.03, 6.0, 1e-3,
          np.empty((2, 2, 3)), np.zeros((2, 2), np.bool_))
