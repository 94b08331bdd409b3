"""Trajectory windows and the motion tools shared by the LLE and subspace segmenters.

- ``TrackWindow``: the last frames of point tracks, read back as a trajectory tensor of the points
  tracked over the whole window (the trajectory matrix W of the multi-view stereo seed).
- ``point_sigma``: the depth-dependent noise model (sigma_z = k z^2, lateral noise growing with
  depth), as AVPED's.
- ``merge_rigid``: merge segments that one rigid motion explains over the window.
- ``assign_by_motion``: label points tracked over part of the window only, by the segment whose
  rigid motion explains their partial track best.
- ``carry_labels``: keep a part's label across calls (Hungarian matching of overlaps).
- ``centroid_tree``: the minimum spanning tree over segment centroids.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import cKDTree

from omip_py.levels.segmentation.base import Segmentation, checked_points
from omip_py.models.rigid_fit import kabsch_batch, rotations_from_cross_covariance

__all__ = [
    "TrackWindow",
    "point_sigma",
    "merge_rigid",
    "assign_by_motion",
    "carry_labels",
    "centroid_tree",
    "WindowSegmenter",
]


class TrackWindow:
    """The last ``length`` frames of point tracks.

    Args:
        length: frames kept (1 or more).
    """

    def __init__(self, length: int) -> None:
        if length < 1:
            raise ValueError(f"a window holds at least one frame, got {length}")
        self.length = length
        self._frames: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=length)

    def __len__(self) -> int:
        return len(self._frames)

    def push(self, ids: np.ndarray, X: np.ndarray) -> None:
        """Add one frame: ids (N,) int64 unique, positions (N, 3)."""
        order = np.argsort(ids)
        self._frames.append((ids[order], X[order], order))

    def sample_frames(self, samples: int) -> np.ndarray:
        """Indices into the window (0 = oldest) of ``samples`` frames spread evenly, the newest
        always included."""
        n = len(self._frames)
        k = max(1, min(samples, n))
        return np.unique(np.round(np.linspace(0, n - 1, k)).astype(int))

    def trajectories(
        self, ids: np.ndarray, frames: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Positions of points at some window frames.

        Args:
            ids: (N,) ids of the newest frame.
            frames: (S,) window indices.

        Returns:
            X (S, N, 3), NaN where a point was not seen, and seen (S, N) bool.
        """
        S, N = frames.size, ids.size
        X = np.full((S, N, 3), np.nan)
        seen = np.zeros((S, N), dtype=bool)
        for s, f in enumerate(frames.tolist()):
            fid, fx, _ = self._frames[f]
            pos = np.searchsorted(fid, ids)
            pos = np.minimum(pos, max(fid.size - 1, 0))
            hit = fid[pos] == ids if fid.size else np.zeros(N, dtype=bool)
            X[s, hit] = fx[pos[hit]]
            seen[s] = hit
        return X, seen


def point_sigma(
    X: np.ndarray, depth_noise: float, lateral_noise: float, floor_m: float
) -> np.ndarray:
    """Standard deviation (N,) of a point's 3D position error, the third coordinate taken as
    depth: sqrt(2 sigma_xy^2 + sigma_z^2) with sigma_z = k z^2 and sigma_xy = lateral z, each
    with a floor."""
    z = np.abs(X[:, 2])
    f2 = floor_m**2
    sxy2 = (lateral_noise * z) ** 2 + f2
    sz2 = (depth_noise * z**2) ** 2 + f2
    return np.sqrt(2.0 * sxy2 + sz2)


def merge_rigid(
    traj: np.ndarray, sigma: np.ndarray, labels: np.ndarray, limit: float, quantile: float = 0.9
) -> np.ndarray:
    """Merge segments that one rigid motion explains over the window.

    Greedy: the pair whose union has the smallest ``quantile`` of normalised residuals is merged
    while that stays below ``limit``; the larger segment keeps its label.

    Args:
        traj: (S, N, 3) trajectories of the labelled points.
        sigma: (N,) position noise of each point (m).
        labels: (N,) segment labels.
        limit: largest residual quantile, in sigmas, of a merged pair.
        quantile: the quantile judged.

    Returns:
        (N,) labels after merging.
    """
    labels = labels.copy()
    P, S = traj[-1], traj.shape[0]
    # Per segment the moments of its points that a Kabsch fit of a union needs: count, sum of
    # the newest positions, sums of every frame's positions and of their outer products.
    moments: dict[int, tuple[float, np.ndarray, np.ndarray, np.ndarray]] = {}
    for g in np.unique(labels).tolist():
        m = labels == g
        moments[g] = (float(m.sum()), P[m].sum(axis=0), traj[:, m].sum(axis=1),
                      np.einsum("ki,skj->sij", P[m], traj[:, m]))
    cache: dict[tuple[int, int], float] = {}

    def score(a: int, b: int) -> float:
        key = (min(a, b), max(a, b))
        if key in cache:
            return cache[key]
        na, pa, qa, ha = moments[a]
        nb, pb, qb, hb = moments[b]
        n = na + nb
        mp, mq = (pa + pb) / n, (qa + qb) / n
        R = rotations_from_cross_covariance(ha + hb - n * np.einsum("i,sj->sij", mp, mq))
        t = mq - np.einsum("sij,j->si", R, mp)
        m = (labels == a) | (labels == b)
        fit = np.einsum("sij,kj->ski", R, P[m]) + t[:, None, :]
        r = np.sqrt(np.sum((traj[:, m] - fit) ** 2, axis=2).mean(axis=0)) / sigma[m]
        cache[key] = float(np.quantile(r, quantile)) if r.size >= 3 and S >= 2 else 0.0
        return cache[key]

    while True:
        groups = np.unique(labels).tolist()
        if len(groups) < 2:
            return labels
        best, pair = np.inf, (0, 0)
        for i, a in enumerate(groups):
            for b in groups[i + 1:]:
                sc = score(a, b)
                if sc < best:
                    best, pair = sc, (a, b)
        if best >= limit:
            return labels
        a, b = pair
        keep, drop = (a, b) if np.sum(labels == a) >= np.sum(labels == b) else (b, a)
        labels[labels == drop] = keep
        (n1, p1, q1, h1), (n2, p2, q2, h2) = moments[keep], moments.pop(drop)
        moments[keep] = (n1 + n2, p1 + p2, q1 + q2, h1 + h2)
        cache = {k: v for k, v in cache.items() if keep not in k and drop not in k}


def assign_by_motion(
    X: np.ndarray,
    seen: np.ndarray,
    sigma: np.ndarray,
    labelled: np.ndarray,
    labels: np.ndarray,
    min_frames: int = 3,
    reference: np.ndarray | None = None,
) -> np.ndarray:
    """Labels of points tracked over part of the window only.

    Each segment's rigid motion from the newest frame to every frame is fitted to its labelled
    points; a point seen in at least ``min_frames`` of the frames takes the segment whose motion
    explains its partial track best (normalised rms residual); a point seen less takes the label
    of its nearest labelled point at the newest frame.

    Args:
        X: (S, N, 3) positions, NaN where unseen; every point is seen at the newest frame.
        seen: (S, N) bool.
        sigma: (N,) position noise (m).
        labelled: (N,) bool, the points whose labels are known.
        labels: (N,) labels of the labelled points (others ignored).
        min_frames: least frames seen for the motion test.
        reference: (N,) labels of every point to fit the segments' motions to, when the points
            to label are themselves labelled (a reassignment of all points); None: the labelled
            points' labels.

    Returns:
        (N,) labels of every point.
    """
    out = labels.copy()
    todo = np.flatnonzero(~labelled)
    if todo.size == 0:
        return out
    if reference is not None:
        ref = np.arange(labels.size)
        labels = reference
    else:
        ref = np.flatnonzero(labelled)
        if ref.size == 0:
            out[todo] = 0
            return out
        tree = cKDTree(X[-1, ref])
        _, near = tree.query(X[-1, todo])
        out[todo] = labels[ref[near]]
    groups = np.unique(labels[ref])
    n_seen = seen[:, todo].sum(axis=0)
    motion_pts = todo[n_seen >= min_frames]
    if groups.size < 2 or motion_pts.size == 0:
        return out
    S = X.shape[0]
    cost = np.full((groups.size, motion_pts.size), np.inf)
    for gi, g in enumerate(groups.tolist()):
        m = ref[labels[ref] == g]
        if m.size < 3:
            continue
        R, t = kabsch_batch(np.broadcast_to(X[-1, m], (S, m.size, 3)), X[:, m])
        fit = np.einsum("sij,kj->ski", R, X[-1, motion_pts]) + t[:, None, :]
        r2 = np.sum((X[:, motion_pts] - fit) ** 2, axis=2)
        ok = seen[:, motion_pts]
        r2 = np.where(ok, r2, 0.0).sum(axis=0) / np.maximum(ok.sum(axis=0), 1)
        cost[gi] = np.sqrt(r2) / sigma[motion_pts]
    best = np.argmin(cost, axis=0)
    valid = np.isfinite(cost[best, np.arange(motion_pts.size)])
    out[motion_pts[valid]] = groups[best[valid]]
    return out


def carry_labels(
    prev: dict[int, int], ids: np.ndarray, comp: np.ndarray, next_label: int
) -> tuple[np.ndarray, int]:
    """Give each new group the previous label it overlaps most (Hungarian), else a fresh one.

    Args:
        prev: previous label of each point id.
        ids: (N,) point ids.
        comp: (N,) group of each point (any integers).
        next_label: the first label never used.

    Returns:
        (N,) labels and the new first unused label.
    """
    before = np.array([prev.get(int(i), -1) for i in ids.tolist()], dtype=np.int64)
    comps = np.unique(comp)
    olds = np.unique(before[before >= 0])
    assigned: dict[int, int] = {}
    if olds.size:
        overlap = np.array([[np.sum((comp == c) & (before == o)) for o in olds] for c in comps])
        rows, cols = linear_sum_assignment(overlap, maximize=True)
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            if overlap[r, c] > 0:
                assigned[int(comps[r])] = int(olds[c])
        next_label = max(next_label, int(olds.max()) + 1)
    labels = np.empty(comp.size, dtype=np.int64)
    for c in comps.tolist():
        if c not in assigned:
            assigned[c] = next_label
            next_label += 1
        labels[comp == c] = assigned[c]
    return labels, next_label


def centroid_tree(X: np.ndarray, labels: np.ndarray) -> list[tuple[int, int]]:
    """Minimum spanning tree over segment centroids (3D distance).

    Args:
        X: (N, 3) points.
        labels: (N,) their segments.

    Returns:
        Edges (label_a, label_b), label_a < label_b.
    """
    groups = np.unique(labels)
    if groups.size < 2:
        return []
    centres = np.array([X[labels == g].mean(axis=0) for g in groups])
    D = np.linalg.norm(centres[:, None] - centres[None], axis=2) + 1e-12
    np.fill_diagonal(D, 0.0)
    tree = minimum_spanning_tree(csr_matrix(D)).tocoo()
    return sorted(
        (min(int(groups[a]), int(groups[b])), max(int(groups[a]), int(groups[b])))
        for a, b in zip(tree.row.tolist(), tree.col.tolist(), strict=True)
    )


class WindowSegmenter:
    """The online frame of the trajectory segmenters (implements ``Segmenter`` with
    ``_cluster``).

    ``update`` keeps a window of tracks; ``segment`` clusters the points tracked over the whole
    sampled window (``_cluster``), absorbs groups smaller than ``min_segment_points``, merges
    groups that one rigid motion explains (``merge_rigid``), carries the labels over from the
    last call (``carry_labels``) and labels the points tracked over part of the window by motion
    (``assign_by_motion``).

    Args:
        window_frames: frames kept.
        samples: frames sampled in the window.
        min_segment_points: smallest group kept.
        merge_sigmas: residual limit of ``merge_rigid``.
        noise: (depth_noise, lateral_noise, floor_m) of ``point_sigma``.
    """

    def __init__(
        self,
        window_frames: int,
        samples: int,
        min_segment_points: int,
        merge_sigmas: float,
        noise: tuple[float, float, float],
    ) -> None:
        self._window = TrackWindow(window_frames)
        self._samples = samples
        self._min_points = min_segment_points
        self._merge_sigmas = merge_sigmas
        self._noise = noise
        self._ids = np.zeros(0, dtype=np.int64)
        self._X = np.zeros((0, 3))
        self._prev: dict[int, int] = {}
        self._next_label = 0
        self._version = 0
        self._cached: tuple[int, Segmentation] | None = None

    def update(self, ids: np.ndarray, points: np.ndarray) -> None:
        """Fold in one frame: ids (N,) unique, positions (N, 3), the third coordinate taken as
        depth by the noise model.

        Raises:
            ValueError: shapes do not match, ids repeat, or positions are not finite.
        """
        ids, X = checked_points(ids, points)
        self._window.push(ids, X)
        self._ids, self._X = ids, X
        self._version += 1

    def _cluster(self, traj: np.ndarray, sigma: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Groups (K,) of the points tracked over the whole window: trajectories (S, K, 3),
        noise (K,), ids (K,)."""
        raise NotImplementedError

    def segment(self) -> Segmentation:
        """Segment the points of the last update.

        Returns:
            ``Segmentation`` of the points of the last update, labels stable across calls.
        """
        if self._cached is not None and self._cached[0] == self._version:
            return self._cached[1]
        ids = self._ids
        n = ids.size
        labels = np.zeros(n, dtype=np.int64)
        if n:
            frames = self._window.sample_frames(self._samples)
            X, seen = self._window.trajectories(ids, frames)
            sigma = point_sigma(self._X, *self._noise)
            full: np.ndarray = np.asarray(seen.all(axis=0), dtype=bool)
            comp = np.zeros(n, dtype=np.int64)
            if full.sum() >= 2 * self._min_points and frames.size >= 2:
                comp[full] = self._cluster(X[:, full], sigma[full], ids[full])
                comp[full] = self._refine(X[:, full], sigma[full], comp[full])
            comp = assign_by_motion(X, seen, sigma, full, comp)
            labels, self._next_label = carry_labels(self._prev, ids, comp, self._next_label)
        self._prev = dict(zip(ids.tolist(), labels.tolist(), strict=True))
        seg = Segmentation(ids=ids.copy(), labels=labels, n_segments=int(np.unique(labels).size))
        self._cached = (self._version, seg)
        return seg

    def _refine(self, X: np.ndarray, sigma: np.ndarray, comp: np.ndarray) -> np.ndarray:
        """Absorb small groups, merge groups of one motion, then give every point the group
        whose motion explains it best (a group straddling two parts fits neither), and again."""
        seen = np.ones(X.shape[:2], dtype=bool)
        for _ in range(2):
            comp = self._absorb(X, seen, sigma, comp)
            comp = merge_rigid(X, sigma, comp, self._merge_sigmas)
            comp = assign_by_motion(X, seen, sigma, np.zeros(comp.size, dtype=bool), comp,
                                    reference=comp)
        comp = self._absorb(X, seen, sigma, comp)
        return merge_rigid(X, sigma, comp, self._merge_sigmas)

    def _absorb(
        self, X: np.ndarray, seen: np.ndarray, sigma: np.ndarray, comp: np.ndarray
    ) -> np.ndarray:
        """Groups smaller than ``min_segment_points`` relabelled by motion."""
        groups, counts = np.unique(comp, return_counts=True)
        small = np.isin(comp, groups[counts < self._min_points])
        if not small.any() or small.all():
            return comp
        return assign_by_motion(X, seen, sigma, ~small, comp)

    def structure(self) -> list[tuple[int, int]]:
        """Kinematic structure: the minimum spanning tree over segment centroids (3D).

        Returns:
            Edges (label_a, label_b), label_a < label_b.
        """
        seg = self.segment()
        return centroid_tree(self._X, seg.labels)


def spectral_embedding(A: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k leading eigenpairs of the normalised affinity Delta^-1/2 A Delta^-1/2.

    Args:
        A: (N, N) symmetric non-negative affinity.
        k: eigenpairs wanted (at most N).

    Returns:
        Eigenvalues (k,) in descending order and eigenvectors (N, k).
    """
    d = A.sum(axis=1)
    s = 1.0 / np.sqrt(np.maximum(d, 1e-300))
    L = A * s[:, None] * s[None, :]
    vals, vecs = np.linalg.eigh(L)
    k = min(k, A.shape[0])
    return vals[::-1][:k], vecs[:, ::-1][:, :k]


def kmeans(Y: np.ndarray, init: np.ndarray, iters: int = 50) -> np.ndarray:
    """Lloyd's k-means from given centres (deterministic).

    Args:
        Y: (N, d) points.
        init: (n, d) initial centres.
        iters: most iterations.

    Returns:
        (N,) index of each point's centre; a centre that loses every point keeps its place.
    """
    C = np.array(init, dtype=np.float64)
    assign = np.full(Y.shape[0], -1)
    for _ in range(iters):
        d2 = np.sum((Y[:, None, :] - C[None, :, :]) ** 2, axis=2)
        new = np.argmin(d2, axis=1)
        if np.array_equal(new, assign):
            break
        assign = new
        for c in range(C.shape[0]):
            if np.any(assign == c):
                C[c] = Y[assign == c].mean(axis=0)
    return assign


def farthest_points(Y: np.ndarray, n: int, first: int) -> np.ndarray:
    """Indices (n,) of points spread by farthest-point sampling from ``first``."""
    chosen = [first]
    d = np.sum((Y - Y[first]) ** 2, axis=1)
    while len(chosen) < min(n, Y.shape[0]):
        nxt = int(np.argmax(d))
        chosen.append(nxt)
        d = np.minimum(d, np.sum((Y - Y[nxt]) ** 2, axis=1))
    return np.array(chosen, dtype=np.int64)
