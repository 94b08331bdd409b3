"""Rigid fits of corresponding 3D point sets: Kabsch/Umeyama and seeded RANSAC over 3-point fits.

Every fit returns ``T_a_b`` (4, 4) such that ``Q ~= T_a_b @ P`` for points ``P`` (N, 3) given in
frame b and ``Q`` (N, 3) in frame a (``omip_py.models.se3`` convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omip_py.compiled import compiled

__all__ = [
    "kabsch", "kabsch_batch", "trimmed_kabsch", "RansacResult", "ransac_rigid",
    "rotations_from_cross_covariance", "skip_ransac_draws", "consensus", "refine_consensus",
    "weighted_kabsch", "rotation_std_deg",
]


def kabsch(P: np.ndarray, Q: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Least-squares rigid transform mapping P onto Q (Kabsch/Umeyama without scale).

    Args:
        P: points (N, 3) in frame b, N >= 3 and not collinear.
        Q: the same points (N, 3) in frame a.
        weights: optional non-negative weights (N,).

    Returns:
        T_a_b (4, 4) minimising sum w_i |Q_i - T P_i|^2.
    """
    P = np.ascontiguousarray(P, dtype=float)
    Q = np.ascontiguousarray(Q, dtype=float)
    w = np.ones(len(P)) if weights is None else np.ascontiguousarray(weights, dtype=float)
    T = np.empty((4, 4))
    weighted_kabsch(P, Q, w, T)
    return T


def trimmed_kabsch(P: np.ndarray, Q: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """The rigid motion (4, 4) from P (N, 3) to Q (N, 3), refitted three times without the points
    further than their ``limit`` (N,) from it (deterministic: no random draw)."""
    T = kabsch(P, Q)
    for _ in range(3):
        keep = np.linalg.norm(Q - (P @ T[:3, :3].T + T[:3, 3]), axis=1) <= limit
        if keep.sum() < 3 or keep.all():
            break
        T = kabsch(P[keep], Q[keep])
    return T


@compiled()
def weighted_kabsch(P: np.ndarray, Q: np.ndarray, w: np.ndarray, T: np.ndarray) -> None:
    """T (4, 4) = the least-squares rigid map of P (N, 3) onto Q with weights w (N,), in one
    compiled pass (``kabsch``)."""
    total = w.sum()
    mp = np.zeros(3)
    mq = np.zeros(3)
    for i in range(P.shape[0]):
        wi = w[i] / total
        for a in range(3):
            mp[a] += wi * P[i, a]
            mq[a] += wi * Q[i, a]
    H = np.zeros((3, 3))
    for i in range(P.shape[0]):
        wi = w[i] / total
        for a in range(3):
            pa = P[i, a] - mp[a]
            for b in range(3):
                H[a, b] += pa * ((Q[i, b] - mq[b]) * wi)
    U, _, Vt = np.linalg.svd(H)
    V = Vt.T.copy()
    if np.linalg.det(V @ U.T) < 0:
        V[:, 2] = -V[:, 2]
    R = V @ U.T
    for a in range(3):
        for b in range(3):
            T[a, b] = R[a, b]
        T[a, 3] = mq[a] - (R[a, 0] * mp[0] + R[a, 1] * mp[1] + R[a, 2] * mp[2])
    T[3, :3] = 0.0
    T[3, 3] = 1.0


def kabsch_batch(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kabsch fits of many small correspondence sets at once.

    Args:
        P: points (M, K, 3) in frame b, one set of K >= 3 points per row.
        Q: the same points (M, K, 3) in frame a.

    Returns:
        R (M, 3, 3) and t (M, 3) with Q[m] ~= P[m] @ R[m].T + t[m].
    """
    mp = P.mean(axis=1, keepdims=True)
    mq = Q.mean(axis=1, keepdims=True)
    R = rotations_from_cross_covariance(np.einsum("mki,mkj->mij", P - mp, Q - mq))
    t = mq[:, 0] - np.einsum("mij,mj->mi", R, mp[:, 0])
    return R, t


def rotations_from_cross_covariance(H: np.ndarray) -> np.ndarray:
    """The rotations (M, 3, 3) of Kabsch fits from their centred cross-covariances H (M, 3, 3)
    (sum over points of (p - mean p)(q - mean q)^T): R maximises trace(R H), det R = +1."""
    U, _, Vt = np.linalg.svd(H)
    V = np.transpose(Vt, (0, 2, 1))
    d = np.sign(np.linalg.det(V @ np.transpose(U, (0, 2, 1))))
    d[d == 0] = 1.0
    V[:, :, 2] *= d[:, None]
    return V @ np.transpose(U, (0, 2, 1))


@dataclass(frozen=True)
class RansacResult:
    """Outcome of a RANSAC rigid fit.

    Attributes:
        T: the refined transform T_a_b (4, 4) (identity when no fit was possible).
        inliers: (N,) bool, the correspondences within the threshold of T.
        rms: root-mean-square residual (m) of the inliers (inf when there are none).
    """

    T: np.ndarray
    inliers: np.ndarray
    rms: float

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())


def _draws(rng: np.random.Generator, n: int, iterations: int, weighted: bool) -> np.ndarray:
    """The random numbers of RANSAC's samples of n points: a key per point and sample when n is
    small (ranked: distinct points), else 3 per sample (duplicates rejected later): indices,
    or uniform numbers that the weights' cumulative sum turns into indices."""
    if n <= 64:
        return rng.random((iterations, n))
    if weighted:
        return rng.random((iterations, 3))
    return rng.integers(0, n, size=(iterations, 3))


def _samples(
    rng: np.random.Generator, n: int, iterations: int, weights: np.ndarray | None = None
) -> np.ndarray:
    """RANSAC's 3-point samples (iterations, 3) of n points, each point drawn with probability
    in proportion to its weight (N,) when given (without replacement for n <= 64: Efraimidis
    and Spirakis's keys, the smallest -ln(u) / w; with replacement above). A point of weight 0
    is drawn only where fewer than 3 have weight (n <= 64), never above."""
    draws = _draws(rng, n, iterations, weights is not None)
    if weights is None:
        return np.argsort(draws, axis=1)[:, :3] if n <= 64 else draws
    w = np.maximum(np.asarray(weights, float), 0.0)
    if not w.sum() > 0:
        w = np.ones(n)
    if n <= 64:
        with np.errstate(divide="ignore"):
            keys = -np.log(np.maximum(draws, 1e-300)) / w[None, :]
        return np.argsort(keys, axis=1)[:, :3]
    cdf = np.cumsum(w)
    return np.minimum(np.searchsorted(cdf, draws * cdf[-1], side="right"), n - 1)


def skip_ransac_draws(
    rng: np.random.Generator, n: int, iterations: int, weighted: bool = False
) -> None:
    """Advance ``rng`` by the draws ``ransac_rigid`` makes for n points and ``iterations``
    samples (``weighted``: with ``weights``), without fitting."""
    if n >= 3:
        _draws(rng, n, iterations, weighted)


def ransac_rigid(
    P: np.ndarray,
    Q: np.ndarray,
    threshold: float,
    iterations: int,
    rng: np.random.Generator,
    min_spread: float = 0.01,
    scale: np.ndarray | None = None,
    weights: np.ndarray | None = None,
) -> RansacResult:
    """RANSAC over 3-point Kabsch fits, then least-squares refinement on the consensus set.

    Args:
        P: points (N, 3) in frame b.
        Q: the same points (N, 3) in frame a.
        threshold: inlier distance (m) between Q_i and T P_i.
        iterations: number of 3-point samples.
        rng: the random generator (seeded by the caller, so runs are reproducible).
        min_spread: samples whose points span less than this (m, smallest singular value of the
            centred triangle) are degenerate and skipped.
        scale: optional per-correspondence factor (N,) of the threshold (e.g. each point's noise
            std, with ``threshold`` then in standard deviations).
        weights: optional support (N,) each correspondence lends the sample it agrees with
            (default 1 each: the consensus is the largest inlier count); samples are then drawn
            in proportion to it too, so that a minority of correspondences holding most of the
            support (the static view behind a finely textured part) is sampled as often as it
            weighs.

    Returns:
        The best transform, its inliers and their rms residual.
    """
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = len(P)
    if n < 3:
        return RansacResult(np.eye(4), np.zeros(n, bool), float("inf"))
    idx = _samples(rng, n, iterations, weights)
    sp = P[idx]
    centred = sp - sp.mean(axis=1, keepdims=True)
    spread = np.linalg.svd(centred, compute_uv=False)[:, 1]
    distinct = (idx[:, 0] != idx[:, 1]) & (idx[:, 1] != idx[:, 2]) & (idx[:, 0] != idx[:, 2])
    ok = (spread > min_spread) & distinct
    if not ok.any():
        return RansacResult(np.eye(4), np.zeros(n, bool), float("inf"))
    R, t = kabsch_batch(sp[ok], Q[idx[ok]])
    # every sample's prediction of every point in one matrix product (N, 3M), kept (N, M, 3)
    # (contiguous) for the residuals
    pred = (P @ R.reshape(-1, 3).T).reshape(n, -1, 3)
    pred += t[None]
    pred -= Q[:, None, :]
    err2 = np.einsum("nmi,nmi->mn", pred, pred)
    thr2 = threshold**2 * (np.ones(n) if scale is None else np.asarray(scale, float) ** 2)
    inl = err2 < thr2
    if weights is None:
        counts = inl.sum(axis=1)
        # Among samples of equal support, the one with the smallest truncated residual wins.
        cost = np.minimum(err2 / thr2, 1.0).sum(axis=1)
    else:
        w = np.asarray(weights, dtype=float)
        counts = inl.astype(float) @ w
        cost = np.minimum(err2 / thr2, 1.0) @ w
    best = int(np.lexsort((cost, -counts))[0])
    T = np.eye(4)
    T[:3, :3] = R[best]
    T[:3, 3] = t[best]
    return refine_consensus(P, Q, T, inl[best], thr2,
                            None if weights is None else np.asarray(weights, dtype=float))


def consensus(P: np.ndarray, Q: np.ndarray, T: np.ndarray, thr2: np.ndarray) -> np.ndarray:
    """The correspondences (N,) bool within their squared threshold ``thr2`` (N,) of T."""
    e2 = ((P @ T[:3, :3].T + T[:3, 3] - Q) ** 2).sum(axis=1)
    return e2 < thr2


def refine_consensus(
    P: np.ndarray,
    Q: np.ndarray,
    T: np.ndarray,
    inliers: np.ndarray,
    thr2: np.ndarray,
    weights: np.ndarray | None = None,
) -> RansacResult:
    """RANSAC's refinement of a transform T and its consensus set ``inliers`` (N,): two rounds
    of a least-squares fit on the set and the set within the squared thresholds ``thr2`` (N,)
    of that fit.

    Args:
        P: points (N, 3) in frame b.
        Q: the same points (N, 3) in frame a.
        T: the transform T_a_b (4, 4) the set was found with.
        inliers: its consensus set.
        thr2: squared inlier distance (N,) of each correspondence.
        weights: the support (N,) each correspondence lent the consensus (RANSAC's
            ``weights``), which the fit weighs them by too; None: alike.

    Returns:
        The refined transform, its inliers and their rms residual.
    """
    for _ in range(2):
        if inliers.sum() < 3:
            break
        T = kabsch(P[inliers], Q[inliers], None if weights is None else weights[inliers])
        inliers = consensus(P, Q, T, thr2)
    if inliers.sum() == 0:
        return RansacResult(T, inliers, float("inf"))
    e2 = ((P[inliers] @ T[:3, :3].T + T[:3, 3] - Q[inliers]) ** 2).sum(axis=1)
    return RansacResult(T, inliers, float(np.sqrt(e2.mean())))


def rotation_std_deg(points: np.ndarray, covs: np.ndarray) -> float:
    """The 1-sigma error (deg) of a rotation fitted to points (K, 3) with covariances (K, 3, 3),
    about their principal axis (the worst determined): the points' noise over the root sum of
    squares of their distances from that axis."""
    if len(points) < 3:
        return float("inf")
    sv = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    noise = float(np.sqrt(np.mean(np.trace(covs, axis1=1, axis2=2)) / 3.0))
    return float(np.degrees(noise / max(float(np.hypot(sv[1], sv[2])), 1e-9)))
