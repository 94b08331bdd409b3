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

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Grid", "corner_candidates", "cell_of", "allocate"]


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
        """Pixels (n_cells,) of ``mask`` (H, W, non-zero = counted) in each cell."""
        return self._cell_reduce((mask > 0).astype(np.float32), np.add)

    def cell_max(self, values: np.ndarray) -> np.ndarray:
        """Largest value (n_cells,) of ``values`` (H, W) float32 in each cell."""
        return self._cell_reduce(values, np.maximum)

    def _cell_reduce(self, values: np.ndarray, op: np.ufunc) -> np.ndarray:
        rows = np.linspace(0, self.height, self.rows + 1).astype(np.int64)
        cols = np.linspace(0, self.width, self.columns + 1).astype(np.int64)
        by_row = op.reduceat(values, rows[:-1], axis=0)
        return op.reduceat(by_row, cols[:-1], axis=1).reshape(-1)


def cell_of(grid: Grid, pixels: np.ndarray) -> np.ndarray:
    """Cell index (N,) of pixels (N, 2) (u, v); row-major, clipped to the image."""
    r = np.clip((pixels[:, 1] * grid.rows / grid.height).astype(np.int64), 0, grid.rows - 1)
    c = np.clip((pixels[:, 0] * grid.columns / grid.width).astype(np.int64), 0, grid.columns - 1)
    return r * grid.columns + c


def corner_candidates(
    grey: np.ndarray,
    trackable: np.ndarray,
    detect: np.ndarray,
    grid: Grid,
    quality_level: float,
    min_eigen: float,
    min_distance_px: float,
    block_size: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Shi-Tomasi corners whose strength passes their cell's threshold.

    The threshold of a cell is ``quality_level`` times the strongest minimum eigenvalue of the
    structure tensor on its trackable pixels, and never below ``min_eigen`` (so that image noise
    on a bare surface is not taken for texture). Corners keep ``min_distance_px`` from each other
    (``cv2.goodFeaturesToTrack``'s greedy rule, strongest first).

    Args:
        grey: (H, W) uint8 image.
        trackable: (H, W) uint8 mask of the pixels a feature may live on (cell maxima over it).
        detect: (H, W) uint8 mask of the pixels where new corners may be placed.
        grid: the cells.
        quality_level: threshold relative to the cell's strongest corner.
        min_eigen: absolute threshold (OpenCV's normalised minimum eigenvalue).
        min_distance_px: least distance between two candidates.
        block_size: structure-tensor window (pixels).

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
    corners = cv2.goodFeaturesToTrack(
        grey,
        maxCorners=0,
        # The weakest threshold of any cell, relative to the image's strongest corner (the
        # detector's own quality level is relative to the whole image).
        qualityLevel=min(max(float(thresh.min()) / top, 1e-6), 1.0),
        minDistance=min_distance_px,
        mask=detect,
        blockSize=block_size,
    )
    if corners is None:
        return empty
    pixels = corners.reshape(-1, 2).astype(np.float32)
    cols = np.clip(np.rint(pixels[:, 0]).astype(np.int64), 0, grid.width - 1)
    rows = np.clip(np.rint(pixels[:, 1]).astype(np.int64), 0, grid.height - 1)
    strength = eig[rows, cols]
    keep = strength >= thresh[cell_of(grid, pixels)]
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
