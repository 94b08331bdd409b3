"""The 3D density policy of level 1 (AVPED paper section 3.6): cull over-dense, refill sparse.

The density of a point is its neighbour count within a sphere of radius r around it (eq. 12, the
point itself included). A point is over-dense when its count exceeds ceil(f / N * sum of counts),
f = 2 in the paper (twice the mean count). Over-dense features are culled, and new features are
taken from the candidates in the least dense regions -- dense as measured against the existing
features, never among the candidates themselves (``existing_counts``).

``depth_normalised`` maps camera-frame points to (x/z, y/z, ln z): a sphere of radius r there is,
to first order, a sphere of radius r * z around a point at depth z -- a radius that grows with
depth like the sensor's footprint -- and stays symmetric, so one fixed radius serves every
point.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from omip_py.compiled import compiled

__all__ = [
    "density_threshold",
    "depth_normalised",
    "neighbour_pairs",
    "cull_over_dense",
    "existing_counts",
    "warm_up",
]


def density_threshold(counts: np.ndarray, factor: float) -> int:
    """ceil(factor / N * sum(counts)), the over-density threshold of the paper."""
    if counts.size == 0:
        return 0
    return int(math.ceil(factor * float(counts.sum()) / counts.size - 1e-9))


def depth_normalised(points: np.ndarray) -> np.ndarray:
    """(x/z, y/z, ln z) of camera-frame points (N, 3) with z > 0."""
    z = points[:, 2]
    return np.stack([points[:, 0] / z, points[:, 1] / z, np.log(z)], axis=1)


def neighbour_pairs(points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (P, 2) of points (N, 3) closer than ``radius``, and the counts (N,) of eq. 12.

    The pairs (i < j, in lexicographic order) are those of ``cKDTree.query_pairs``: a squared
    distance, summed over x, y and z in that order, at most ``radius**2``. A few hundred
    features a frame are tested pair by pair in one compiled pass, in less time than a tree
    takes to build."""
    n = points.shape[0]
    if n == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    p = np.ascontiguousarray(points, dtype=np.float64).reshape(n, 3)
    counts = np.ones(n, np.int64)
    total = _close_counts(p, float(radius) * float(radius), counts)
    pairs = np.empty((total, 2), np.int64)
    _close_pairs(p, float(radius) * float(radius), pairs)
    return pairs, counts


@compiled()
def _close_counts(p: np.ndarray, r2: float, counts: np.ndarray) -> int:
    """counts[i] += the points within sqrt(r2) of point i (itself not); returns the pairs."""
    n = p.shape[0]
    total = 0
    for i in range(n):
        xi, yi, zi = p[i, 0], p[i, 1], p[i, 2]
        for j in range(i + 1, n):
            dx, dy, dz = xi - p[j, 0], yi - p[j, 1], zi - p[j, 2]
            if dx * dx + dy * dy + dz * dz <= r2:
                counts[i] += 1
                counts[j] += 1
                total += 1
    return total


@compiled()
def _close_pairs(p: np.ndarray, r2: float, pairs: np.ndarray) -> None:
    """pairs: every (i, j), i < j, within sqrt(r2), in lexicographic order."""
    n = p.shape[0]
    k = 0
    for i in range(n):
        xi, yi, zi = p[i, 0], p[i, 1], p[i, 2]
        for j in range(i + 1, n):
            dx, dy, dz = xi - p[j, 0], yi - p[j, 1], zi - p[j, 2]
            if dx * dx + dy * dy + dz * dz <= r2:
                pairs[k, 0] = i
                pairs[k, 1] = j
                k += 1


def cull_over_dense(
    points: np.ndarray, ages: np.ndarray, radius: float, factor: float, max_cull: int
) -> np.ndarray:
    """Which features to keep after culling over-dense regions.

    Greedy: the feature with the largest count goes first (the youngest of equals, so that
    long tracks survive), its neighbours' counts drop by one, until no feature is over-dense or
    ``max_cull`` features are gone. The threshold is the one of the counts before culling.

    Args:
        points: (N, 3) positions.
        ages: (N,) feature ages.
        radius: sphere radius r.
        factor: threshold factor f.
        max_cull: most features removed.

    Returns:
        (N,) bool, True for the features to keep.
    """
    n = points.shape[0]
    keep = np.ones(n, bool)
    if n < 2 or max_cull <= 0:
        return keep
    pairs, counts = neighbour_pairs(points, radius)
    thresh = density_threshold(counts, factor)
    over = np.flatnonzero(counts > thresh)
    if over.size == 0:
        return keep
    # Adjacency in CSR form: the neighbours of i are nbr[start[i]:start[i + 1]].
    both = np.concatenate([pairs, pairs[:, ::-1]])
    both = both[np.argsort(both[:, 0], kind="stable")]
    start = np.searchsorted(both[:, 0], np.arange(n + 1))
    nbr = both[:, 1]
    rho = counts.copy()
    ages = np.asarray(ages)
    for _ in range(max_cull):
        alive = over[keep[over]]
        if alive.size == 0:
            break
        order = np.lexsort((ages[alive], -rho[alive]))
        i = int(alive[order[0]])
        if rho[i] <= thresh:
            break
        keep[i] = False
        rho[nbr[start[i] : start[i + 1]]] -= 1
    return keep


def existing_counts(
    existing: np.ndarray, candidates: np.ndarray, radius: float, factor: float
) -> tuple[np.ndarray, np.ndarray]:
    """Density of candidates measured against the existing features only.

    A candidate's count is the number of existing features within ``radius`` of it, plus one
    (itself, as in eq. 12). A candidate is over-dense when that count exceeds the threshold of the
    existing features' own counts, ceil(factor / N * sum of counts); with no existing feature
    nothing is over-dense. The candidates are not counted against each other: a finely textured
    front has many corners close together, and counting them would fill it last.

    Args:
        existing: (M, 3) positions of the features alive.
        candidates: (K, 3) positions of detected corners.
        radius: sphere radius r.
        factor: threshold factor f.

    Returns:
        counts (K,) and eligible (K,) bool (not over-dense).
    """
    k = candidates.shape[0]
    existing = existing.reshape(-1, 3)
    if k == 0 or existing.shape[0] == 0:
        return np.ones(k, np.int64), np.ones(k, bool)
    tree = cKDTree(existing)
    counts = 1 + tree.query_ball_point(candidates, radius, return_length=True).astype(np.int64)
    _, own = neighbour_pairs(existing, radius)
    return counts, counts <= density_threshold(own, factor)


def warm_up() -> None:
    """Load (or compile) the compiled passes now rather than on the first frame."""
    neighbour_pairs(np.zeros((2, 3)), 1.0)
