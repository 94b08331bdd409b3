"""A tracked feature's appearance against the patch it was detected on.

Frame-to-frame Lucas-Kanade can drift: every step is a good match to the previous frame, yet the
feature slides over its surface. Texture finer than a pixel aliases (its image is a moiré whose
pattern moves at its own speed as the camera moves), and so do repetitive patterns; a band of
features then slides together over a static wall, looks like a rigid body moving, and level 2
founds a body on it. The forward-backward test and the residual test compare consecutive frames
only, so they cannot see it. Shi and Tomasi's remedy is to compare each feature with its first
appearance (Shi and Tomasi 1994, "Good features to track", feature monitoring): here a
zero-mean normalised cross-correlation of the patch around the feature now against the patch at
its detection, weighted by a Gaussian centred on the feature so that the foreshortening of a
turning part, which moves the patch's rim most, costs less than a slide of the centre. It is
invariant to gain and offset (exposure drift, lighting).
"""

from __future__ import annotations

import cv2
import numpy as np


def patch_weights(radius: int) -> np.ndarray:
    """Gaussian weights (P,) over a (2r+1)^2 patch, sigma r/2, summing to 1."""
    offs = np.arange(-radius, radius + 1, dtype=float)
    sigma = max(radius / 2.0, 0.5)
    g = np.exp(-0.5 * (offs / sigma) ** 2)
    w = np.outer(g, g).reshape(-1)
    return w / w.sum()


def patches(grey: np.ndarray, pixels: np.ndarray, radius: int) -> np.ndarray:
    """Bilinearly sampled square patches (N, (2r+1)^2) of ``grey`` centred at ``pixels`` (N, 2)
    (sub-pixel; replicated at the border), as float32."""
    n = pixels.shape[0]
    side = 2 * radius + 1
    if n == 0:
        return np.zeros((0, side * side), np.float32)
    offs = np.arange(-radius, radius + 1, dtype=np.float32)
    px = np.asarray(pixels, np.float32)
    map_x = (px[:, 0, None, None] + offs[None, None, :]).repeat(side, axis=1)
    map_y = (px[:, 1, None, None] + offs[None, :, None]).repeat(side, axis=2)
    # One row per patch: OpenCV's maps must have fewer than 32767 rows.
    sampled = cv2.remap(
        grey,
        map_x.reshape(n, side * side),
        map_y.reshape(n, side * side),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return sampled.reshape(n, side * side).astype(np.float32)


def similarity(a: np.ndarray, b: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted zero-mean normalised cross-correlation (N,) of patches ``a`` and ``b`` (N, P),
    in [-1, 1]; 0 where either patch is flat."""
    a = a.astype(float)
    b = b.astype(float)
    a = a - (a @ weights)[:, None]
    b = b - (b @ weights)[:, None]
    num = (a * b) @ weights
    den = np.sqrt(((a * a) @ weights) * ((b * b) @ weights))
    out = np.zeros(a.shape[0])
    ok = den > 1e-12
    out[ok] = num[ok] / den[ok]
    return out
