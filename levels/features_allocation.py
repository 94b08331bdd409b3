"""Where level 1 places new features: corner candidates per image cell, and each cell's quota.

Coverage comes first. The image is cut into a grid of cells; every cell's quota of the feature
budget is its share of the trackable (valid-depth) area, and its corner threshold is relative to
its own strongest corner, so that a weakly textured surface beside a busy one still gets corners.
Cells where motion shows get a raised quota (``attention``), above the budget if need be, so that a
part that starts to move soon carries enough features to become a body.

Within a cell the candidates are taken least dense first, density being the count of EXISTING
features around a candidate (AVPED section 3.6, ``features_density.existing_counts``): ranking
candidates by their density among themselves would fill finely textured, fronto-parallel fronts
last, since their many corners crowd each other.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from omip_py.compiled import compiled
from omip_py.levels.features_depth import pixel_indices
from omip_py.levels.features_gftt import good_features, window_eigenvalues

__all__ = [
    "Grid", "corner_candidates", "cell_of", "allocate", "image_noise_sigma", "noise_eigen",
    "warm_up",
]

#: Largest ``cv2.cornerMinEigenVal`` (Sobel 3) of pure Gaussian grey-level noise of unit sigma
#: over a 640x480 image, per block size: 3.4e-5 at 5 pixels, 1.9e-5 at 15; measured, it scales
#: with sigma squared and falls with the block, as the block averages more pixels' noise.
_NOISE_EIGEN_MAX = {3: 5.5e-5, 5: 3.4e-5, 7: 2.6e-5, 9: 2.2e-5, 11: 2.0e-5, 13: 1.95e-5,
                    15: 1.9e-5}


def noise_eigen(sigma: float, block_size: int) -> float:
    """The strongest corner (``cv2.cornerMinEigenVal``, Sobel 3, ``block_size``) that grey-level
    noise of ``sigma`` alone makes on a flat 640x480 image."""
    sizes = np.array(sorted(_NOISE_EIGEN_MAX))
    k = float(np.interp(block_size, sizes, [_NOISE_EIGEN_MAX[s] for s in sizes]))
    return k * sigma**2


def image_noise_sigma(grey: np.ndarray, stride: int = 4, block: int = 8) -> float:
    """The grey-level noise of an image: Immerkaer's Laplacian-difference estimate, made robust.

    The 3x3 mask [[1,-2,1],[-2,4,-2],[1,-2,1]] cancels smooth image structure and gives noise of
    sigma a response of std 6 sigma (median magnitude 0.674 of that for Gaussian noise). Fine
    texture passes the mask too, so the estimate is taken where the image is flattest: the
    median magnitude within blocks of ``block`` x ``block`` samples, and of those the 20th
    percentile. Evaluated on every ``stride``-th pixel; quantisation to integers leaves at least
    0.29 (1/sqrt(12)).
    """
    g = np.asarray(grey, dtype=np.float32)
    h, w = g.shape
    if h < 3 or w < 3:
        return 0.29
    # Rows i-1, i, i+1 of every stride-th row i, then the same along the columns (views).
    n_r, n_c = (h - 2 + stride - 1) // stride, (w - 2 + stride - 1) // stride
    rows = [g[d : d + stride * n_r : stride] for d in range(3)]
    d2 = rows[0] - 2 * rows[1] + rows[2]
    cols = [d2[:, d : d + stride * n_c : stride] for d in range(3)]
    r = np.abs(cols[0] - 2 * cols[1] + cols[2])
    br, bc = r.shape[0] // block, r.shape[1] // block
    if br * bc >= 4:
        tiles = r[: br * block, : bc * block].reshape(br, block, bc, block).swapaxes(1, 2)
        level = float(np.percentile(np.median(tiles.reshape(br * bc, -1), axis=1), 20))
    else:
        level = float(np.median(r))
    # The 20th percentile of 64-sample medians lies at 0.874 of the noise's own median (measured
    # on pure Gaussian noise, sigma 1-3).
    return max(level / (0.874 * 0.6745 * 6.0), 1.0 / np.sqrt(12.0))


@functools.lru_cache(maxsize=16)
def _cell_edges(size: int, cells: int) -> np.ndarray:
    """Pixel edges (cells + 1,) of ``cells`` equal cells over ``size`` pixels, read-only, kept
    per size (every frame asks for the same)."""
    edges = np.linspace(0, size, cells + 1).astype(np.int64)
    edges.flags.writeable = False
    return edges


@dataclass(frozen=True)
class Grid:
    """A grid of ``rows`` x ``columns`` cells over an image of ``height`` x ``width`` pixels."""

    height: int
    width: int
    rows: int
    columns: int

    @property
    def n_cells(self) -> int:
        return self.rows * self.columns

    def cell_area(self, mask: np.ndarray) -> np.ndarray:
        """Pixels (n_cells,) float32 of ``mask`` (H, W, non-zero = counted) in each cell (one
        compiled pass of row-segment counts)."""
        counts = np.empty((self.rows, self.columns), np.int64)
        _cell_counts(
            np.ascontiguousarray(mask),
            self._edges(self.height, self.rows),
            self._edges(self.width, self.columns),
            counts,
        )
        return counts.reshape(-1).astype(np.float32)

    @staticmethod
    def _edges(size: int, cells: int) -> np.ndarray:
        return _cell_edges(size, cells)

    def cell_max(self, values: np.ndarray) -> np.ndarray:
        """Largest value (n_cells,) of ``values`` (H, W) float32 in each cell (one compiled
        pass)."""
        out = np.empty((self.rows, self.columns), np.float32)
        _cell_max(
            np.ascontiguousarray(values, dtype=np.float32),
            self._edges(self.height, self.rows),
            self._edges(self.width, self.columns),
            out,
        )
        return out.reshape(-1)


@compiled()
def _cell_counts(
    mask: np.ndarray, row_edges: np.ndarray, col_edges: np.ndarray, counts: np.ndarray
) -> None:
    """counts[i, j] = the non-zero pixels of ``mask`` in cell (i, j) of the edges given: column
    counts over each band of rows (int32, which the loop vectorises twice as wide), then summed
    over each cell's columns."""
    w = mask.shape[1]
    column = np.zeros(w, np.int32)
    for i in range(row_edges.size - 1):
        column[:] = 0
        for y in range(row_edges[i], row_edges[i + 1]):
            line = mask[y]
            for x in range(w):
                column[x] += np.int32(line[x] != 0)
        for j in range(col_edges.size - 1):
            n = 0
            for x in range(col_edges[j], col_edges[j + 1]):
                n += column[x]
            counts[i, j] = n


@compiled()
def _cell_max(
    values: np.ndarray, row_edges: np.ndarray, col_edges: np.ndarray, out: np.ndarray
) -> None:
    """out[i, j] = the largest of ``values`` in cell (i, j) of the edges given: column maxima
    over each band of rows, then over each cell's columns (NaN propagates, as in np.maximum)."""
    w = values.shape[1]
    column = np.empty(w, np.float32)
    for i in range(row_edges.size - 1):
        column[:] = values[row_edges[i]]
        for y in range(row_edges[i] + 1, row_edges[i + 1]):
            line = values[y]
            for x in range(w):
                v = line[x]
                column[x] = v if (v > column[x] or v != v) else column[x]
        for j in range(col_edges.size - 1):
            m = column[col_edges[j]]
            for x in range(col_edges[j] + 1, col_edges[j + 1]):
                v = column[x]
                m = v if (v > m or v != v) else m
            out[i, j] = m


def cell_of(grid: Grid, pixels: np.ndarray) -> np.ndarray:
    """Cell index (N,) of pixels (N, 2) (u, v); row-major, clipped to the image."""
    # np.clip's values, without its per-call checks
    r = np.minimum(np.maximum((pixels[:, 1] * grid.rows / grid.height).astype(np.int64), 0),
                   grid.rows - 1)
    c = np.minimum(np.maximum((pixels[:, 0] * grid.columns / grid.width).astype(np.int64), 0),
                   grid.columns - 1)
    return r * grid.columns + c


def corner_candidates(
    grey: np.ndarray,
    trackable: np.ndarray,
    detect: np.ndarray,
    grid: Grid,
    quality_level: float,
    min_eigen: float,
    min_window_eigen: float,
    strong_eigen: float,
    min_distance_px: float,
    block_size: int,
    window_px: int = 0,
    min_eigen_ratio: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Shi-Tomasi corners whose strength passes their cell's threshold and whose tracking window
    is textured above the image noise.

    The threshold of a cell is ``quality_level`` times the strongest minimum eigenvalue of the
    structure tensor on its trackable pixels, and never below ``min_eigen``. Corners keep
    ``min_distance_px`` from each other (``cv2.goodFeaturesToTrack``'s greedy rule, strongest
    first). Whether a corner can be tracked is a property of the tracker's window as much as of
    the detector's small block: a blurred or faint texture has weak corners at ``block_size`` but
    a well-conditioned window (Shi and Tomasi's criterion). With ``window_px`` a corner is kept
    when it reaches ``strong_eigen`` at ``block_size`` or ``min_window_eigen`` over the window;
    and, with ``min_eigen_ratio``, when its window's smaller eigenvalue is at least that fraction
    of the larger (an edge, textured across and barely along, is no corner).

    Args:
        grey: (H, W) uint8 image.
        trackable: (H, W) uint8 mask of the pixels a feature may live on (cell maxima over it).
        detect: (H, W) uint8 mask of the pixels where new corners may be placed.
        grid: the cells.
        quality_level: threshold relative to the cell's strongest corner.
        min_eigen: absolute threshold at ``block_size`` (OpenCV's normalised minimum eigenvalue).
        min_window_eigen: least minimum eigenvalue over the tracker's window...
        strong_eigen: ... unless the corner reaches this at ``block_size``.
        min_distance_px: least distance between two candidates.
        block_size: structure-tensor window (pixels) of the detector.
        window_px: the tracker's window (pixels); 0: no noise test beyond ``min_eigen``.
        min_eigen_ratio: least ratio of the window's eigenvalues (with ``window_px``).

    Returns:
        pixels (K, 2) float32 and relative strengths (K,) float32 (a corner's strength over the
        strongest within half a cell of it), strongest first.
    """
    empty = np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
    eig = np.asarray(cv2.cornerMinEigenVal(grey, block_size, ksize=3))
    on_mask = np.where(trackable > 0, eig, np.float32(0.0)).astype(np.float32)
    cell_max = grid.cell_max(on_mask)
    thresh = np.maximum(quality_level * cell_max, min_eigen)
    top = float(cell_max.max())
    if top <= min_eigen:
        return empty
    # cv2.goodFeaturesToTrack's selection on the eigenvalues above (it would compute them again).
    pixels = good_features(
        eig,
        detect,
        # The weakest threshold of any cell, relative to the image's strongest corner (the
        # detector's own quality level is relative to the whole image).
        min(max(float(thresh.min()) / top, 1e-6), 1.0),
        min_distance_px,
    )
    if pixels.shape[0] == 0:
        return empty
    rows, cols = pixel_indices(pixels, grid.height, grid.width)
    strength = eig[rows, cols]
    keep = strength >= thresh[cell_of(grid, pixels)]
    if window_px > 0 and keep.any():
        # Textured above the noise at the detector's scale (fine texture) or over the tracker's
        # window (blurred or faint texture, whose small-block corners are weak); the window's
        # structure tensor is computed only at the corners that need it.
        # Along an edge the track is held only by fine structure that need not move with the
        # surface (texels, aliasing): it slides along the edge. With the ratio test every
        # corner's window is needed, else only the weak ones'.
        check = np.flatnonzero(keep if min_eigen_ratio > 0 else keep & (strength < strong_eigen))
        if check.size:
            low, high = window_eigenvalues(grey, window_px, rows[check], cols[check])
            keep[check] = (strength[check] >= strong_eigen) | (low >= min_window_eigen)
            keep[check] &= low >= min_eigen_ratio * high
    pixels, rows, cols = pixels[keep], rows[keep], cols[keep]
    # Ranked by strength relative to the strongest corner within a cell's size around each: a
    # weakly textured surface sharing a cell with a busy one still offers its best corners first.
    r = max(1, int(round(0.5 * min(grid.height / grid.rows, grid.width / grid.columns))))
    local = cv2.dilate(on_mask, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
    relative = eig[rows, cols] / np.maximum(local[rows, cols], 1e-12)
    order = np.argsort(-relative, kind="stable")
    return pixels[order], relative[order]


def allocate(
    cells: np.ndarray,
    priority: np.ndarray,
    eligible: np.ndarray,
    quota: np.ndarray,
    existing: np.ndarray,
    budget: int,
) -> np.ndarray:
    """Which candidates to take: the cells least filled against their quota first.

    Candidates are ranked within their cell by ``priority`` (lower first); taking the candidate of
    rank r in a cell brings the cell to the fill level (existing + r + 1) / quota, and candidates
    are taken in order of that level (water filling). Every cell under its quota is filled before
    any goes over, cells of every size alike; slots that a bare cell cannot use go to the cells
    with texture, evenly over their quotas.

    Args:
        cells: cell index (K,) of each candidate.
        priority: (K,) rank key within a cell, lower first (ties: candidate order).
        eligible: (K,) bool, False for candidates never to take (over-dense).
        quota: features (C,) each cell should hold (float, >= 0).
        existing: features (C,) each cell holds.
        budget: most candidates taken.

    Returns:
        Indices (M,) into the candidates, in the order they were taken.
    """
    idx = np.flatnonzero(eligible)
    if idx.size == 0 or budget <= 0:
        return np.zeros(0, np.int64)
    order = idx[np.lexsort((idx, priority[idx], cells[idx]))]
    c = cells[order]
    rank = np.arange(order.size) - np.searchsorted(c, c, side="left")
    with np.errstate(divide="ignore"):
        level = (existing[c] + rank + 1.0) / quota[c]
    keep = np.isfinite(level)
    order, level = order[keep], level[keep]
    # Equal levels (cells of equal quota): the least dense, then the strongest candidate first.
    return order[np.lexsort((order, priority[order], level))][:budget]


def warm_up() -> None:
    """Load (or compile) the compiled pass now rather than on the first frame."""
    Grid(4, 4, 2, 2).cell_area(np.zeros((4, 4), np.uint8))
    Grid(4, 4, 2, 2).cell_max(np.zeros((4, 4), np.float32))
