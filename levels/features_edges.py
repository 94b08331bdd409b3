"""Tracking a feature beside a depth edge on its own surface only.

Where a part leaves its carcass (a drawer pulled, a door swung), a depth edge opens along the
part's border, and the corners of the part's texture that meet its border, often the strongest it
has, fall within the depth-edge band of the trackable mask. Pyramidal LK over a window that
straddles the edge is dragged by the far side, which moves differently; the mask drops such
features. Here the LK window is restricted to the pixels of the feature's own surface (those of
its depth, in the previous frame), so the far side has no say: translation-only, inverse
compositional Gauss-Newton from the pyramidal estimate, over the pixels on the feature's surface
in both frames; the backward check runs the same way. A feature is kept when the refinement
converges, its own pixels fill at least ``edge_min_own_share`` of the window, their texture stands
out of the image noise in every direction (``edge_min_texture``) and their residual is within the
tracker's residual limit. The own pixels next to the far side, which mix both surfaces, are left
out of the fit.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["OwnSurfaceResult", "own_surface_lk"]


class OwnSurfaceResult:
    """Per refined feature: the position (M, 2), and whether it may be kept (M,) bool."""

    __slots__ = ("pixels", "ok", "own_share", "texture", "residual")

    def __init__(self, pixels: np.ndarray, ok: np.ndarray, own_share: np.ndarray,
                 texture: np.ndarray, residual: np.ndarray) -> None:
        self.pixels = pixels
        self.ok = ok
        self.own_share = own_share
        self.texture = texture
        self.residual = residual


def _bilinear(image: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Samples of ``image`` (H, W) float32 at the points (M, K, 2) (u, v), border replicated."""
    m, k, _ = pts.shape
    flat = pts.reshape(1, m * k, 2).astype(np.float32)
    out = cv2.remap(image, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(m, k).astype(np.float64)


def own_surface_lk(
    prev_grey: np.ndarray,
    grey: np.ndarray,
    prev_depth: np.ndarray,
    start: np.ndarray,
    guess: np.ndarray,
    z0: np.ndarray,
    depth: np.ndarray,
    z1: np.ndarray,
    *,
    half_window: int,
    edge_abs_m: float,
    edge_scale: float,
    noise_sigma: float,
    max_residual: float,
    min_own_share: float,
    min_texture: float,
    iterations: int = 20,
    epsilon_px: float = 0.03,
) -> OwnSurfaceResult:
    """Refine tracks (M,) beside depth edges over the pixels of their own surface.

    Args:
        prev_grey, grey: the previous and the current grey image (H, W) uint8.
        prev_depth: the previous depth image (H, W) float32, NaN where invalid.
        start: the features' previous pixels (M, 2).
        guess: where the refinement starts in ``grey`` (M, 2) (the pyramidal LK estimate).
        z0: the features' previous depths (M,).
        depth, z1: the current depth image and the features' depths (M,) at ``guess``: a pixel
            counts only where it lies on the feature's surface in both images (a window that the
            far side covers or uncovers loses those pixels).
        half_window: half the LK window (pixels).
        edge_abs_m, edge_scale: a window pixel is on the feature's surface when its depth lies
            within ``edge_abs_m + edge_scale * z0**2`` of ``z0`` (the depth-edge threshold).
        noise_sigma: the grey-level noise of the images.
        max_residual: the largest mean absolute difference over the own pixels that is kept.
        min_own_share: the smallest share of the window on the own surface that is kept.
        min_texture: the smallest eigenvalue of the own pixels' mean gradient outer product, in
            units of the gradient noise variance (``noise_sigma**2 / 2`` for central differences),
            that is kept.

    Returns:
        the refined positions and their verdicts.
    """
    m = start.shape[0]
    r = int(half_window)
    axis = np.arange(-r, r + 1, dtype=np.float64)
    offs = np.stack(np.meshgrid(axis, axis), axis=-1).reshape(1, -1, 2)  # (1, K, 2) (u, v)
    if m == 0:
        z = np.zeros(0)
        return OwnSurfaceResult(np.zeros((0, 2)), np.zeros(0, bool), z, z, z)
    prev = prev_grey.astype(np.float32)
    cur = grey.astype(np.float32)
    gx_img = cv2.Sobel(prev, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
    gy_img = cv2.Sobel(prev, cv2.CV_32F, 0, 1, ksize=1, scale=0.5)
    tpl_pts = start[:, None, :].astype(np.float64) + offs
    template = _bilinear(prev, tpl_pts)
    gx = _bilinear(gx_img, tpl_pts)
    gy = _bilinear(gy_img, tpl_pts)
    h, w = prev_depth.shape
    cols = np.clip(np.rint(tpl_pts[..., 0]).astype(np.int64), 0, w - 1)
    rows = np.clip(np.rint(tpl_pts[..., 1]).astype(np.int64), 0, h - 1)
    d = prev_depth[rows, cols].astype(np.float64)
    limit = edge_abs_m + edge_scale * z0[:, None] ** 2
    own = np.isfinite(d) & (np.abs(d - z0[:, None]) <= limit)
    tgt = guess[:, None, :].astype(np.float64) + offs
    cols1 = np.clip(np.rint(tgt[..., 0]).astype(np.int64), 0, w - 1)
    rows1 = np.clip(np.rint(tgt[..., 1]).astype(np.int64), 0, h - 1)
    d1 = depth[rows1, cols1].astype(np.float64)
    limit1 = edge_abs_m + edge_scale * z1[:, None] ** 2
    own1 = np.isfinite(d1) & (np.abs(d1 - z1[:, None]) <= limit1)
    # The pixels next to the far side mix both surfaces (and the edge moves): left out.
    side = 2 * r + 1
    grid = np.pad(own.reshape(m, side, side), ((0, 0), (1, 1), (1, 1)), constant_values=True)
    inner = (grid[:, 1:-1, 1:-1] & grid[:, :-2, 1:-1] & grid[:, 2:, 1:-1]
             & grid[:, 1:-1, :-2] & grid[:, 1:-1, 2:])
    share = own.sum(axis=1) / own.shape[1]
    wgt = (inner.reshape(m, -1) & own1).astype(np.float64)
    n_own = wgt.sum(axis=1)
    hxx = (wgt * gx * gx).sum(axis=1)
    hxy = (wgt * gx * gy).sum(axis=1)
    hyy = (wgt * gy * gy).sum(axis=1)
    det = hxx * hyy - hxy * hxy
    trace = hxx + hyy
    lam_min = 0.5 * (trace - np.sqrt(np.maximum(trace * trace - 4.0 * det, 0.0)))
    texture = lam_min / np.maximum(n_own, 1.0) / max(0.5 * noise_sigma**2, 1e-12)
    solvable = (n_own >= 3) & (det > 1e-9 * np.maximum(trace, 1e-12) ** 2)
    inv_det = np.where(solvable, 1.0 / np.where(solvable, det, 1.0), 0.0)
    p = guess.astype(np.float64).copy()
    step = np.full(m, np.inf)
    for _ in range(iterations):
        err = (_bilinear(cur, p[:, None, :] + offs) - template) * wgt
        bx = (err * gx).sum(axis=1)
        by = (err * gy).sum(axis=1)
        du = inv_det * (hyy * bx - hxy * by)
        dv = inv_det * (hxx * by - hxy * bx)
        p[:, 0] -= du
        p[:, 1] -= dv
        step = np.hypot(du, dv)
        if np.all(step[solvable] < epsilon_px):
            break
    residual = (np.abs(_bilinear(cur, p[:, None, :] + offs) - template) * wgt).sum(axis=1) \
        / np.maximum(n_own, 1.0)
    ok = solvable & (step < 10 * epsilon_px) & np.all(np.isfinite(p), axis=1)
    ok &= share >= min_own_share
    ok &= texture >= min_texture
    ok &= residual <= max_residual
    return OwnSurfaceResult(p, ok, share, texture, residual)
