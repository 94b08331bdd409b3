"""The camera's pose in camera0 from the static body's features, and its extrapolation."""

from __future__ import annotations

import functools

import numpy as np
from scipy.spatial import cKDTree

from omip_py.compiled import compiled
from omip_py.estimator import DepthView
from omip_py.models import se3
from omip_py.models.rigid_fit import (
    RansacResult,
    consensus,
    ransac_rigid,
    refine_consensus,
    skip_ransac_draws,
    weighted_kabsch,
)
from omip_py.models.small_arrays import row_norms
from omip_py.models.sym3 import largest_eigenvalues
from omip_py.models.sym3 import warm_up as warm_up_sym3

__all__ = ["coverage_weights", "estimate_camera_pose", "extrapolate_pose", "warm_up"]

_IRLS_ITERATIONS = 10
"""Iterations at most of the reweighted refinement (it converges in a few)."""


def coverage_weights(points: np.ndarray, cell: float, view: DepthView | None = None) -> np.ndarray:
    """Each point's share (N,) of the view: 1 / the number of points in its cell of the viewing
    directions (cells ``cell`` wide in x/z and y/z), so that every occupied part of the view
    weighs alike however many features its texture holds.

    With the frame's depth (``view``), the cells that hold no feature but see a surface count
    too: each is given to the occupied cell nearest to it in space (its surface point against
    the occupied cell's mean feature), so that the features of a plain wall stand for the
    whole wall and a finely textured part in a bare room holds the share of the view it
    covers, not nearly all of it."""
    p = np.asarray(points, dtype=float)
    if p.shape[0] == 0:
        return np.zeros(0)
    z = np.where(p[:, 2] > 1e-6, p[:, 2], 1e-6)
    absolute = np.floor(p[:, :2] / z[:, None] / cell).astype(np.int64)
    key = absolute - absolute.min(axis=0)
    # One integer a cell (a 1-D unique is several times cheaper than a unique of rows).
    flat = key[:, 0] * (int(key[:, 1].max()) + 1) + key[:, 1]
    _, first, inverse, counts = np.unique(flat, return_index=True, return_inverse=True,
                                          return_counts=True)
    if view is None:
        return 1.0 / counts[inverse]
    sums = np.stack([np.bincount(inverse, p[:, a], counts.size) for a in range(3)], axis=1)
    centres = sums.astype(float) / counts[:, None]
    units = 1.0 + _unseen_cells(view, cell, absolute[first], centres)
    return units[inverse] / counts[inverse]


def _unseen_cells(view: DepthView, cell: float, occupied: np.ndarray, centres: np.ndarray
                  ) -> np.ndarray:
    """How many of the view's cells that hold no feature are nearest (in space) to each
    occupied cell (K,); ``occupied`` (K, 2) are the occupied cells' keys, ``centres`` (K, 3)
    their features' mean. A cell's surface point is the depth at its centre pixel; a cell
    without valid depth there counts for none."""
    intr = view.intrinsics
    D = view.depth
    h, w = D.shape
    (lo_x, hi_x, lo_y, hi_y), xz, yz, u, v = _view_cells(
        intr.fx, intr.fy, intr.cx, intr.cy, w, h, cell)
    ny = hi_y - lo_y + 1
    free = np.ones(xz.size, bool)
    inside = ((occupied[:, 0] >= lo_x) & (occupied[:, 0] <= hi_x) & (occupied[:, 1] >= lo_y)
              & (occupied[:, 1] <= hi_y))
    free[(occupied[inside, 0] - lo_x) * ny + (occupied[inside, 1] - lo_y)] = False
    zc = np.asarray(D[v[free], u[free]], dtype=float)
    seen = np.isfinite(zc) & (zc > 0)
    if not seen.any():
        return np.zeros(len(centres))
    zc = zc[seen]
    points = np.stack([xz[free][seen] * zc, yz[free][seen] * zc, zc], axis=1)
    _, nearest = cKDTree(centres).query(points)
    return np.bincount(nearest, minlength=len(centres)).astype(float)


@functools.lru_cache(maxsize=8)
def _view_cells(
    fx: float, fy: float, cx: float, cy: float, w: int, h: int, cell: float
) -> tuple[tuple[int, int, int, int], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cells of a camera's view (one per ``cell`` of x/z and y/z, row-major by x/z key):
    their key bounds (lo_x, hi_x, lo_y, hi_y), their centre directions x/z and y/z, and the
    pixels (u, v) of those centres, clamped to the image. Fixed for a camera."""
    lo_x = int(np.floor((0.0 - cx) / fx / cell))
    hi_x = int(np.floor((w - 1.0 - cx) / fx / cell))
    lo_y = int(np.floor((0.0 - cy) / fy / cell))
    hi_y = int(np.floor((h - 1.0 - cy) / fy / cell))
    ny = hi_y - lo_y + 1
    k = np.arange((hi_x - lo_x + 1) * ny)
    xz, yz = (k // ny + lo_x + 0.5) * cell, (k % ny + lo_y + 0.5) * cell
    u = np.clip(np.rint(fx * xz + cx), 0, w - 1).astype(np.intp)
    v = np.clip(np.rint(fy * yz + cy), 0, h - 1).astype(np.intp)
    for a in (xz, yz, u, v):
        a.setflags(write=False)
    return (lo_x, hi_x, lo_y, hi_y), xz, yz, u, v


def estimate_camera_pose(
    points_c0: np.ndarray,
    points_ck: np.ndarray,
    covs_ck: np.ndarray,
    threshold: float,
    iterations: int,
    rng: np.random.Generator,
    min_inliers: int,
    gate_chi2: float,
    model_std_m: float,
    coverage_cell: float = 0.0,
    predicted: np.ndarray | None = None,
    predicted_share: float = 1.0,
    view: DepthView | None = None,
    weights: np.ndarray | None = None,
) -> RansacResult | None:
    """``T_c0_ck`` from static features known in camera0 and measured in camera k.

    RANSAC over 3-point fits keeps features on parts that move (not yet split off the static body)
    from dragging the estimate, as long as they are a minority of the VIEW: with
    ``coverage_cell`` each feature's support is its share of the view (``coverage_weights``), so a
    finely textured drawer that holds most features in front of a plain wall does not outvote
    the wall's few features spread over the rest of the image. A feature is an inlier within
    ``sqrt(gate_chi2)`` of its own noise (largest std, at most ``threshold``), so that a part
    that has just begun to move leaves the consensus early. The fit is not weighted by noise: near
    features (low depth noise) would outweigh the far background, and a near part that begins to
    move would then carry the camera pose with it and push the background out instead.

    Args:
        points_c0: static features' coordinates (N, 3) in camera0.
        points_ck: the same features measured (N, 3) in camera k.
        covs_ck: their covariances (N, 3, 3) in camera k.
        threshold: the largest inlier distance (m).
        iterations: RANSAC samples.
        rng: seeded generator.
        min_inliers: fewer inliers and there is no estimate.
        gate_chi2: squared Mahalanobis gate of the refinement.
        model_std_m: model error added to every feature's covariance.
        coverage_cell: width of the view cells that weigh alike (x/z, y/z); 0: every feature
            weighs alike.
        predicted: the pose ``T_c0_ck`` (4, 4) extrapolated from the last frames, or None.
        predicted_share: when ``predicted`` puts at least this share of the features' weight
            within their gates (and ``min_inliers`` features), the refinement starts from it
            and RANSAC is not run (``rng`` advances as if it had been, so that later draws do
            not depend on it); above 1, RANSAC always runs.
        view: the frame's depth, with which the view's cells that hold no feature count in
            each feature's share of the view too (``coverage_weights``); or None.
        weights: the features' shares of the view (N,) when the caller has them already
            (``coverage_weights`` of these points, cell and view); None computes them.

    Returns:
        The fit (``T`` is ``T_c0_ck``) or None when the static features do not determine it.
    """
    if len(points_c0) < max(3, min_inliers):
        return None
    S = covs_ck + np.eye(3) * model_std_m**2
    std = np.sqrt(largest_eigenvalues(S))
    scale = np.minimum(std, threshold)
    prior = None
    if coverage_cell > 0:
        prior = (coverage_weights(points_ck, coverage_cell, view) if weights is None
                 else np.asarray(weights, dtype=float))
    gate = np.sqrt(gate_chi2) * scale
    fit = None
    if predicted is not None and predicted_share <= 1.0:
        # The extrapolated pose as the consensus RANSAC would have found: refined the same way
        # (a least-squares fit on the set decides, not the pose that found it, so the same set
        # gives the same fit).
        P, Q = np.asarray(points_ck, float), np.asarray(points_c0, float)
        thr2 = np.sqrt(gate_chi2) ** 2 * scale**2  # ransac_rigid's, to the last bit
        inliers = consensus(P, Q, predicted, thr2)
        weight = np.ones(len(P)) if prior is None else prior
        if (inliers.sum() >= max(3, min_inliers)
                and weight[inliers].sum() >= predicted_share * weight.sum()):
            skip_ransac_draws(rng, len(P), iterations, weighted=prior is not None)
            fit = refine_consensus(P, Q, predicted, inliers, thr2, prior)
    if fit is None:
        fit = ransac_rigid(points_ck, points_c0, np.sqrt(gate_chi2), iterations, rng,
                           scale=scale, weights=prior)
    if fit.n_inliers < min_inliers:
        return None
    return _reweighted(fit, points_ck, points_c0, gate, prior)


def _reweighted(
    fit: RansacResult,
    points_ck: np.ndarray,
    points_c0: np.ndarray,
    gate: np.ndarray,
    prior: np.ndarray | None = None,
) -> RansacResult:
    """The RANSAC fit refined by iteratively reweighted least squares with Tukey's biweight
    (weight ``(1 - (r / gate)^2)^2``, zero beyond each feature's gate (N,)).

    A part that begins to move stays inside the hard gate of a fit that follows it partly, and a
    least-squares refit over every inlier keeps that compromise (the camera was dragged along by
    a drawer until its features held the static body); the biweight lowers the part's features
    as their residuals grow, and the fit settles on the majority."""
    P = np.ascontiguousarray(points_ck, dtype=float)
    Q = np.ascontiguousarray(points_c0, dtype=float)
    T = np.array(fit.T, dtype=float)
    weights = np.ones(len(P)) if prior is None else np.ascontiguousarray(prior, dtype=float)
    if not _irls(T, P, Q, np.ascontiguousarray(gate, dtype=float), weights, _IRLS_ITERATIONS):
        return fit
    r = row_norms(se3.transform_points(T, points_ck) - points_c0)
    inliers = r < gate
    rms = float(np.sqrt(np.mean(r[inliers] ** 2))) if inliers.any() else float("inf")
    return RansacResult(T, inliers, rms)


@compiled()
def _irls(
    T: np.ndarray, P: np.ndarray, Q: np.ndarray, gate: np.ndarray, prior: np.ndarray,
    iterations: int,
) -> bool:
    """``_reweighted``'s iterations on T (4, 4), in place: the biweight of each residual against
    its gate times its prior weight, a weighted Kabsch fit, until the fit moves less than 1e-6
    (m and rad); False (T unchanged) when fewer than three features keep a weight."""
    n = P.shape[0]
    w = np.empty(n)
    T_next = np.eye(4)
    start = T.copy()
    for _ in range(iterations):
        kept = 0
        for i in range(n):
            e2 = 0.0
            for a in range(3):
                e = P[i, 0] * T[a, 0] + P[i, 1] * T[a, 1] + P[i, 2] * T[a, 2] + T[a, 3] - Q[i, a]
                e2 += e * e
            u = np.sqrt(e2) / gate[i]
            b = max(1.0 - u * u, 0.0)
            w[i] = b * b * prior[i]
            kept += 1 if w[i] != 0.0 else 0
        if kept < 3:
            T[:, :] = start
            return False
        weighted_kabsch(P, Q, w, T_next)
        moved = np.sqrt((T_next[0, 3] - T[0, 3]) ** 2 + (T_next[1, 3] - T[1, 3]) ** 2
                        + (T_next[2, 3] - T[2, 3]) ** 2)
        # rotation angle of T^-1 T_next: trace(R^T R_next)
        tr = 0.0
        for a in range(3):
            for b in range(3):
                tr += T[b, a] * T_next[b, a]
        turned = np.arccos(min(max((tr - 1.0) / 2.0, -1.0), 1.0))
        T[:, :] = T_next
        if moved < 1e-6 and turned < 1e-6:
            break
    return True


def extrapolate_pose(
    T_prev: np.ndarray, T_prev2: np.ndarray | None, dt_prev: float, dt: float
) -> np.ndarray:
    """Constant-velocity extrapolation of a pose sequence.

    Args:
        T_prev: the last pose (4, 4).
        T_prev2: the pose before it, or None (then the pose is held).
        dt_prev: time between the two (s).
        dt: time from the last pose to the extrapolated one (s).

    Returns:
        The extrapolated pose (4, 4).
    """
    if T_prev2 is None or dt_prev <= 0:
        return T_prev.copy()
    xi = se3.log(se3.inverse(T_prev2) @ T_prev) / dt_prev
    return T_prev @ se3.exp(xi * dt)


def warm_up() -> None:
    """Load (or compile) the compiled refinement now rather than on the first frames."""
    warm_up_sym3()
    P = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 1.0, 2.0]])
    _irls(np.eye(4), P, P + 0.001, np.ones(4), np.ones(4), 2)
