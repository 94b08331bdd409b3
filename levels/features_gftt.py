"""Shi-Tomasi corner selection from a minimum-eigenvalue image already computed, and the
minimum eigenvalue over a larger window at given pixels only.

``cv2.goodFeaturesToTrack`` computes ``cv2.cornerMinEigenVal`` itself, a third of a detection's
cost, and level 1 needs that image for its per-cell thresholds anyway. ``good_features`` runs
the detector's own selection on the image it is given, step for step, so that it returns the
same corners in the same order: the threshold relative to the strongest value under the mask
(``THRESH_TOZERO``, strictly above), the local maxima of a 3x3 dilation off the image's
one-pixel border, the sort by strength (ties: the later pixel in row-major order first), and the
greedy minimum distance on a grid of cells ``round(min_distance)`` wide, each corner checked
against the accepted ones in its own and the eight neighbouring cells.

``window_min_eigen`` gives ``cv2.cornerMinEigenVal``'s value at a few pixels without the
whole-image box filter (``window_eigenvalues`` both eigenvalues, as
``cv2.cornerEigenValsAndVecs`` gives them up to rounding): OpenCV's own Sobel derivatives
(scaled as it scales them), the structure tensor summed over the block in double precision
(OpenCV's box filter sums in double: the same sums, whatever their order, for these float32
products), mirrored at the image border (``BORDER_REFLECT_101``), and its smaller eigenvalue in
float32 as OpenCV computes it.
"""

from __future__ import annotations

import cv2
import numpy as np

from omip_py.compiled import compiled

__all__ = ["good_features", "warm_up", "window_eigenvalues", "window_min_eigen"]


@compiled()
def _spaced(xs: np.ndarray, ys: np.ndarray, min_distance: float, cell: int, width: int,
            height: int) -> np.ndarray:
    """Greedy selection (in the given order) of the corners at least ``min_distance`` from every
    corner selected before them in the neighbouring grid cells (``cell`` pixels wide); returns
    their indices."""
    gw = (width + cell - 1) // cell
    gh = (height + cell - 1) // cell
    count = np.zeros(gw * gh, np.int64)
    # Every corner of a cell is at least 1 px from the others: a cell holds at most cell^2.
    members = np.empty((gw * gh, cell * cell), np.int64)
    d2 = min_distance * min_distance
    out = np.empty(xs.size, np.int64)
    n = 0
    for i in range(xs.size):
        x, y = xs[i], ys[i]
        xc, yc = x // cell, y // cell
        good = True
        for yy in range(max(0, yc - 1), min(gh - 1, yc + 1) + 1):
            for xx in range(max(0, xc - 1), min(gw - 1, xc + 1) + 1):
                g = yy * gw + xx
                for m in range(count[g]):
                    j = members[g, m]
                    dx = np.float32(x - xs[j])
                    dy = np.float32(y - ys[j])
                    if dx * dx + dy * dy < d2:
                        good = False
                        break
                if not good:
                    break
            if not good:
                break
        if good:
            g = yc * gw + xc
            members[g, count[g]] = i
            count[g] += 1
            out[n] = i
            n += 1
    return out[:n]


@compiled()
def _peaks(
    eig: np.ndarray, mask: np.ndarray, quality_level: float
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (x, y) off the one-pixel border, under the mask, above the threshold and maxima of
    their 3x3 neighbourhood (of the thresholded image), strongest first, ties: later pixel
    first."""
    h, w = eig.shape
    top = -np.inf
    for y in range(h):
        e, m = eig[y], mask[y]
        for x in range(w):
            v = e[x] if m[x] != 0 else -np.inf
            top = max(top, v)
    thresh = np.float32(top * quality_level)
    n = 0
    flat = np.empty(h * w, np.int64)
    vals = np.empty(h * w, np.float32)
    for y in range(1, h - 1):
        up, row, down, m = eig[y - 1], eig[y], eig[y + 1], mask[y]
        for x in range(1, w - 1):
            v = row[x]
            if not (v > thresh) or v == 0 or m[x] == 0:
                continue
            # A neighbour above the threshold and above v (one at or below the threshold is
            # zero in the thresholded image, and v > 0 there).
            if (max(up[x - 1], up[x], up[x + 1], row[x - 1], row[x + 1], down[x - 1], down[x],
                    down[x + 1]) > v):
                continue
            flat[n] = y * w + x
            vals[n] = v
            n += 1
    # Reversed, so that the stable sort puts the later of equal pixels first.
    flat = flat[:n][::-1]
    order = np.argsort(-vals[:n][::-1], kind="mergesort")
    flat = flat[order]
    return flat % w, flat // w


def good_features(
    eig: np.ndarray, mask: np.ndarray, quality_level: float, min_distance: float
) -> np.ndarray:
    """The corners ``cv2.goodFeaturesToTrack`` (no corner limit, Shi-Tomasi) finds on the image
    whose ``cv2.cornerMinEigenVal`` is ``eig``.

    Args:
        eig: (H, W) float32 minimum eigenvalues, at the detector's block size and a 3x3 Sobel.
        mask: (H, W) uint8, non-zero where corners may be placed.
        quality_level: threshold relative to the strongest value under the mask.
        min_distance: least distance between two corners (pixels, >= 1).

    Returns:
        (K, 2) float32 corner pixels (x, y), strongest first.
    """
    h, w = eig.shape
    if not mask.any():
        return np.zeros((0, 2), np.float32)
    xs, ys = _peaks(np.ascontiguousarray(eig, np.float32), np.ascontiguousarray(mask),
                    float(quality_level))
    # OpenCV's cvRound: to the nearest, halves to even.
    cell = max(int(np.rint(min_distance)), 1)
    chosen = _spaced(xs, ys, float(min_distance), cell, w, h)
    return np.stack([xs[chosen], ys[chosen]], axis=1).astype(np.float32)


def window_min_eigen(
    grey: np.ndarray, block_size: int, rows: np.ndarray, cols: np.ndarray
) -> np.ndarray:
    """``cv2.cornerMinEigenVal(grey, block_size, ksize=3)`` at the pixels (rows, cols) (K,).

    Args:
        grey: (H, W) uint8 image.
        block_size: the structure tensor's window (pixels).
        rows, cols: pixel coordinates (K,) int.

    Returns:
        (K,) float32 minimum eigenvalues.
    """
    return window_eigenvalues(grey, block_size, rows, cols)[0]


def window_eigenvalues(
    grey: np.ndarray, block_size: int, rows: np.ndarray, cols: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Both eigenvalues of the structure tensor of ``cv2.cornerMinEigenVal(grey, block_size,
    ksize=3)`` at the pixels (rows, cols) (K,): (smaller, larger), float32."""
    scale = 1.0 / (4.0 * block_size * 255.0)
    dx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3, scale=scale)
    dy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3, scale=scale)
    rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
    low = np.empty(rows.size, np.float32)
    high = np.empty(rows.size, np.float32)
    _eigen_at(dx, dy, int(block_size), rows, cols, low, high)
    return low, high


@compiled()
def _mirror(i: int, n: int) -> int:
    """Index i mirrored into [0, n) without repeating the edge (BORDER_REFLECT_101)."""
    if i < 0:
        return -i
    if i >= n:
        return 2 * n - 2 - i
    return i


@compiled()
def _eigen_at(
    dx: np.ndarray, dy: np.ndarray, block: int, rows: np.ndarray, cols: np.ndarray,
    low: np.ndarray, high: np.ndarray,
) -> None:
    h, w = dx.shape
    half = np.float32(0.5)
    first = block // 2
    for k in range(rows.size):
        sa, sb, sc = 0.0, 0.0, 0.0
        y0, x0 = rows[k] - first, cols[k] - first
        if y0 >= 0 and x0 >= 0 and y0 + block <= h and x0 + block <= w:
            for y in range(y0, y0 + block):
                gxs, gys = dx[y, x0 : x0 + block], dy[y, x0 : x0 + block]
                for x in range(block):
                    gx, gy = gxs[x], gys[x]
                    sa += np.float64(gx * gx)
                    sb += np.float64(gx * gy)
                    sc += np.float64(gy * gy)
        else:
            for yy in range(y0, y0 + block):
                y = _mirror(yy, h)
                for xx in range(x0, x0 + block):
                    x = _mirror(xx, w)
                    gx, gy = dx[y, x], dy[y, x]
                    sa += np.float64(gx * gx)
                    sb += np.float64(gx * gy)
                    sc += np.float64(gy * gy)
        a, b, c = np.float32(sa) * half, np.float32(sb), np.float32(sc) * half
        t = a - c
        root = np.sqrt(t * t + b * b)
        low[k] = (a + c) - root
        high[k] = (a + c) + root


def warm_up() -> None:
    """Load (or compile) the loops now rather than on the first detection."""
    eig = np.zeros((4, 4), np.float32)
    eig[1, 1] = 1.0
    good_features(eig, np.full((4, 4), 255, np.uint8), 0.5, 1.0)
    window_min_eigen(np.zeros((4, 4), np.uint8), 3, np.zeros(1, np.int64), np.zeros(1, np.int64))
