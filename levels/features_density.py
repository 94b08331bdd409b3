"""The 3D density policy of level 1 (AVPED paper section 3.6): cull over-dense, refill sparse.

The density of a point is its neighbour count within a sphere of radius r around it (eq. 12, the
point itself included); r may differ per point (level 1 scales it with depth). A point is
over-dense when its count exceeds ceil(f / N * sum of counts), f = 2 in the paper (twice the mean
count). Over-dense features are culled, and new features are taken from the candidates in the
least dense regions.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["density_threshold", "neighbour_counts", "cull_over_dense", "rank_candidates"]


def density_threshold(counts: np.ndarray, factor: float) -> int:
    """ceil(factor / N * sum(counts)), the over-density threshold of the paper."""
    if counts.size == 0:
        return 0
    return int(math.ceil(factor * float(counts.sum()) / counts.size - 1e-9))


def neighbour_counts(tree: cKDTree, points: np.ndarray, radius: np.ndarray | float) -> np.ndarray:
    """Number of tree points within ``radius`` (scalar or (N,)) of each of ``points`` (N, 3)."""
    return np.asarray(tree.query_ball_point(points, radius, return_length=True), dtype=np.int64)


def cull_over_dense(
    points: np.ndarray,
    ages: np.ndarray,
    radius: np.ndarray | float,
    factor: float,
    max_cull: int,
) -> np.ndarray:
    """Which features to keep after culling over-dense regions.

    Greedy: the feature with the largest count goes first (the youngest of equals, so that
    long tracks survive), the counts of the neighbours that counted it drop by one, until no
    feature is over-dense or ``max_cull`` features are gone. The threshold is the one of the
    counts before culling.

    Args:
        points: (N, 3) positions.
        ages: (N,) feature ages.
        radius: sphere radius r (metres), scalar or per point (N,).
        factor: threshold factor f.
        max_cull: most features removed.

    Returns:
        (N,) bool, True for the features to keep.
    """
    n = points.shape[0]
    keep = np.ones(n, bool)
    if n < 2 or max_cull <= 0:
        return keep
    radius = np.broadcast_to(np.asarray(radius, float), (n,))
    tree = cKDTree(points)
    counts = neighbour_counts(tree, points, radius)
    thresh = density_threshold(counts, factor)
    over = np.flatnonzero(counts > thresh)
    if over.size == 0:
        return keep
    rho = counts.copy()
    # A culled feature i was counted by every j with |x_i - x_j| < r_j; with r_j <= r_max the
    # candidates are i's neighbours within r_max.
    reach = tree.query_ball_point(points[over], float(radius.max()))
    neighbours_of = {}
    for i, cand in zip(over.tolist(), reach, strict=True):
        cand = np.asarray(cand, np.int64)
        d = np.linalg.norm(points[cand] - points[i], axis=1)
        neighbours_of[i] = cand[d <= radius[cand]]
    ages = np.asarray(ages)
    for _ in range(max_cull):
        alive = over[keep[over]]
        if alive.size == 0:
            break
        # Largest count first, then youngest.
        order = np.lexsort((ages[alive], -rho[alive]))
        i = int(alive[order[0]])
        if rho[i] <= thresh:
            break
        keep[i] = False
        rho[neighbours_of[i]] -= 1
    return keep


def rank_candidates(
    existing: np.ndarray,
    candidates: np.ndarray,
    radius: np.ndarray | float,
    factor: float,
    existing_radius: np.ndarray | float | None = None,
) -> np.ndarray:
    """Candidates in order of increasing density, over-dense ones left out.

    A candidate's density counts the existing features and the other candidates within its
    radius; ties keep the candidates' own order (corner strength). The threshold is taken over
    the counts of existing features and candidates together.

    Args:
        existing: (M, 3) positions of the features alive.
        candidates: (K, 3) positions of detected corners.
        radius: sphere radius r (metres) of the candidates, scalar or (K,).
        factor: threshold factor f.
        existing_radius: radius of the existing features, scalar or (M,) (default ``radius``
            when scalar).

    Returns:
        (K',) indices into ``candidates``, least dense first.
    """
    k = candidates.shape[0]
    if k == 0:
        return np.zeros(0, np.int64)
    existing = existing.reshape(-1, 3)
    m = existing.shape[0]
    r_cand = np.broadcast_to(np.asarray(radius, float), (k,))
    r_exist = np.broadcast_to(
        np.asarray(radius if existing_radius is None else existing_radius, float), (m,)
    )
    everything = np.concatenate([existing, candidates], axis=0)
    tree = cKDTree(everything)
    counts = neighbour_counts(tree, everything, np.concatenate([r_exist, r_cand]))
    thresh = density_threshold(counts, factor)
    cand_counts = counts[m:]
    order = np.argsort(cand_counts, kind="stable")
    return order[cand_counts[order] <= thresh]
