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

from omip_py.compiled import compiled


def patch_weights(radius: int) -> np.ndarray:
    """Gaussian weights (P,) over a (2r+1)^2 patch, sigma r/2, summing to 1."""
    offs = np.arange(-radius, radius + 1, dtype=float)
    sigma = max(radius / 2.0, 0.5)
    g = np.exp(-0.5 * (offs / sigma) ** 2)
    w = np.outer(g, g).reshape(-1)
    return w / w.sum()


def patches(grey: np.ndarray, pixels: np.ndarray, radius: int) -> np.ndarray:
    """Bilinearly sampled square patches (N, (2r+1)^2) of ``grey`` (uint8) centred at ``pixels``
    (N, 2) (sub-pixel; replicated at the border), as uint8 (the grey levels OpenCV rounds to)."""
    n = pixels.shape[0]
    side = 2 * radius + 1
    if n == 0:
        return np.zeros((0, side * side), np.uint8)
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
    return sampled.reshape(n, side * side)


def similarity(a: np.ndarray, b: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted zero-mean normalised cross-correlation (N,) of patches ``a`` and ``b`` (N, P),
    in [-1, 1]; 0 where either patch is flat (weighted variance product at most 1e-12).

    One compiled pass a patch pair, in float64: the weighted means, then the weighted sums of
    the centred products (the numpy formulation, ``((a - a @ w) * (b - b @ w)) @ w`` over the
    square root of the variances' product, summed in another order)."""
    a = np.ascontiguousarray(a)
    b = np.ascontiguousarray(b)
    if a.shape != b.shape or a.ndim != 2 or weights.shape != (a.shape[1],):
        raise ValueError(f"patches {a.shape} and {b.shape} with weights {weights.shape}")
    out = np.empty(a.shape[0])
    _similarity(a, b, np.ascontiguousarray(weights, dtype=np.float64), out)
    return out


@compiled()
def _similarity(a: np.ndarray, b: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
    """``similarity`` into ``out`` (N,)."""
    n, p = a.shape
    for k in range(n):
        ak, bk = a[k], b[k]
        ma = 0.0
        mb = 0.0
        for i in range(p):
            ma += np.float64(ak[i]) * w[i]
            mb += np.float64(bk[i]) * w[i]
        sab = 0.0
        saa = 0.0
        sbb = 0.0
        for i in range(p):
            da = np.float64(ak[i]) - ma
            db = np.float64(bk[i]) - mb
            sab += (da * db) * w[i]
            saa += (da * da) * w[i]
            sbb += (db * db) * w[i]
        den = np.sqrt(saa * sbb)
        out[k] = sab / den if den > 1e-12 else 0.0


def warm_up() -> None:
    """Load (or compile) the compiled pass now rather than on the first frame."""
    w = patch_weights(1)
    similarity(np.zeros((1, 9), np.uint8), np.ones((1, 9), np.uint8), w)
