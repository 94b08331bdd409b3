"""AVPED online motion segmentation and kinematic structure of 3D point tracks.

The method of "Online unsupervised learning of the 3D kinematic structure of arbitrary rigid bodies"
(seed 000), fed frame by frame with the ids and 3D positions of tracked points:

- ``update`` (every frame, O(N^2) in one compiled pass over the pairs): the accumulated variation
  of pairwise Euclidean distances D~ <- D~ + |D^f - D^(f-1)| / t_s (eq. 2). A new point's row
  starts as the average of its nearest neighbours' rows, weights exp(-alpha |x_i - x_j|) (eq. 13);
  a lost point's row and column drop out. New points inherit their neighbours' label the same way.
  The pair matrices are kept in one slot a point (``_PairSlots``): a frame that loses and gains a
  few points costs O(N) a changed point, not a re-index of every N x N matrix.
- ``segment`` (on demand, the paper's split): classical MDS of D~ (B = -1/2 J (D~ o D~) J, eqs. 5-7)
  by a partial eigen-solver, negative eigenvalues dropped; RBF similarity
  w_ij = exp(-(|z_i - z_j| / gamma)^2) with gamma = e^-2 / N^2 sum d~_ij (eq. 8); the rank-l
  spectrum folded back into D~ (section 3.7); label spreading Y = (1 - mu)(I - mu L)^-1 Y_prev with
  L = Delta^-1/2 W Delta^-1/2 (eqs. 9-10), which keeps labels across calls; then each label's
  sub-graph is cut by a normalised cut (second eigenvector of its L_g, split at its mean) when the
  cut cost is below tau, the smaller side getting a new label.
- ``structure``: minimum spanning tree over segments with E_gh = beta AVPED_gh + (1 - beta)
  biharmonic_gh (eq. 11); see ``_biharmonic_embedding`` for how the biharmonic distance is computed.

Departures from the paper, each fixing a trap measured on ``articulated_chain`` tracks (static base
with a back wall and a floor spanning 1-3 m of depth, depth noise 1.5e-3 z^2 m; numbers from the
tests' scenes; ``bench/segmentation.py`` measures the result against the Delaunay baseline):

- Noise accumulating without bound. With raw eq. 2 the AVPED of a static scene grows linearly: over
  300 frames its mean reached 0.96 m on the static 300-point scene, against 0.18 m of real
  accumulated motion of a link. The accumulation here runs on an exponential average of each pair's
  distance (``smoothing``) through a play operator whose half-width is a per-pair dead-band of
  ``deadband_sigmas`` standard deviations of the averaged distance's change: the reference distance
  follows the averaged one only when it leaves the band, and only that excess accumulates. The same
  static scene then accumulates a mean of 0.4 mm over 300 frames, while a link moving 1 mm a frame
  (a fifth of the per-frame noise at 1.5 m) still accumulates its motion less one band width.
- Noise growing with depth. The band of each pair is modelled from both points' noise projected
  on the pair's direction (lateral noise in x, y, depth noise 1.5e-3 z^2 along the ray), and
  widened online when the measured distance noise exceeds the model (``adapt_noise``).
  With a uniform band set for the near table, the wall at 2.6 m split off the static base; with
  the per-pair band the static scene stays one segment (test_static_scene_is_one_segment).
- A new pair's first averaged distance carries the full single-frame noise; its pairs only start to
  accumulate after ``warmup_frames`` frames (the reference follows the average until then).
- gamma collapsing in a static scene: e^-2 mean(D~) is then the residual noise and every residual
  difference becomes a cut; gamma is floored at ``gamma_floor_m``.
- l limiting the segment count: l dimensions separate at most l + 1 segments, so the folded rank is
  l = max(rank, segments + 1), growing as segments appear, and the solver computes l + 1 pairs.
- The cost of full eigendecompositions: eigsh (k = l + 1) on B and k = 2 on each label's sub-graph,
  and label spreading by conjugate gradients (I - mu L is symmetric positive definite, condition
  number at most (1 + mu) / (1 - mu) = 7) instead of an N x N inverse.
- The cut of a label's sub-graph uses its own gamma (the paper's formula over the sub-graph):
  with the global gamma a link that moved 3 cm next to one that moved 30 cm was never cut off.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.sparse.linalg import ArpackNoConvergence, eigsh

from omip_py.config import AvpedConfig
from omip_py.levels.segmentation import avped_kernels
from omip_py.levels.segmentation.base import Segmentation, checked_points
from omip_py.models.small_arrays import median

__all__ = ["AvpedSegmenter", "pairwise_distances"]

_NOISE_POINTS = 48
"""Points whose pairwise distances measure the noise scale, each frame."""

_DENSE_EIG_MAX = 64
"""Sub-graphs up to this size are solved densely (cheaper than ARPACK set-up)."""


def pairwise_distances(X: np.ndarray) -> np.ndarray:
    """Euclidean distance matrix of points.

    Args:
        X: (N, 3) points.

    Returns:
        (N, N) distances, exact zeros on the diagonal.
    """
    Xc = X - X.mean(axis=0)
    sq = np.einsum("ij,ij->i", Xc, Xc)
    D2 = Xc @ Xc.T
    D2 *= -2.0
    D2 += sq[:, None]
    D2 += sq[None, :]
    np.maximum(D2, 0.0, out=D2)
    np.sqrt(D2, out=D2)
    np.fill_diagonal(D2, 0.0)
    return D2


def _positions_of(ids: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Indices into ``ids`` of the ``wanted`` ids (all present)."""
    order = np.argsort(ids)
    return order[np.searchsorted(ids, wanted, sorter=order)]


def _inverse(order: np.ndarray) -> np.ndarray:
    """The inverse of a permutation."""
    inv = np.empty_like(order)
    inv[order] = np.arange(order.size)
    return inv


@functools.lru_cache(maxsize=4)
def _upper_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(n, 1)``, read-only, kept per n (the noise scale asks for the same n
    every frame)."""
    rows, cols = np.triu_indices(n, 1)
    rows.flags.writeable = False
    cols.flags.writeable = False
    return rows, cols


def _squared_distances(Z: np.ndarray) -> np.ndarray:
    sq = np.einsum("ij,ij->i", Z, Z)
    S = Z @ Z.T
    S *= -2.0
    S += sq[:, None]
    S += sq[None, :]
    np.maximum(S, 0.0, out=S)
    return S


def _start_vector(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal(n)


def _leading_eigenpairs(M: np.ndarray, k: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The k algebraically largest eigenpairs of a symmetric matrix, in descending order."""
    n = M.shape[0]
    k = max(1, min(k, n - 1))
    if not np.any(M):
        return np.zeros(k), np.eye(n, k)
    if n <= _DENSE_EIG_MAX:
        vals, vecs = np.linalg.eigh(M)
        return vals[::-1][:k], vecs[:, ::-1][:, :k]
    try:
        vals, vecs = eigsh(M, k=k, which="LA", v0=_start_vector(n, seed), tol=1e-6)
    except ArpackNoConvergence as err:
        vals, vecs = err.eigenvalues, err.eigenvectors
    order = np.argsort(vals)[::-1]
    return vals[order], vecs[:, order]


def _spread_labels(W: np.ndarray, Y0: np.ndarray, mu: float, iters: int = 60) -> np.ndarray:
    """Label spreading Y = (1 - mu)(I - mu L)^-1 Y0 by block conjugate gradients.

    Args:
        W: (N, N) similarity, non-negative, zero or positive diagonal.
        Y0: (N, C) previous label indicators.
        mu: spreading weight in [0, 1).
        iters: most CG iterations.

    Returns:
        (N, C) spread label scores.
    """
    d = W.sum(axis=1)
    s = 1.0 / np.sqrt(np.maximum(d, 1e-300))
    L = W * s[:, None]
    L *= s[None, :]

    def apply(Y: np.ndarray) -> np.ndarray:
        return Y - mu * (L @ Y)

    B = (1.0 - mu) * Y0
    Y = B.copy()
    R = B - apply(Y)
    P = R.copy()
    rs = np.einsum("ij,ij->j", R, R)
    stop = 1e-10 * np.maximum(np.einsum("ij,ij->j", B, B), 1e-30)
    for _ in range(iters):
        if np.all(rs <= stop):
            break
        AP = apply(P)
        denom = np.einsum("ij,ij->j", P, AP)
        a = np.where(denom > 0, rs / np.where(denom > 0, denom, 1.0), 0.0)
        Y += P * a
        R -= AP * a
        rs_new = np.einsum("ij,ij->j", R, R)
        b = np.where(rs > 0, rs_new / np.where(rs > 0, rs, 1.0), 0.0)
        P = R + P * b
        rs = rs_new
    return Y


def _best_threshold(W: np.ndarray, d: np.ndarray, y: np.ndarray, min_size: int) -> np.ndarray:
    """The split of the nodes sorted by y (a prefix) with the least normalised-cut cost, both
    sides keeping at least ``min_size`` nodes (a few outliers are always cheapest to cut off)."""
    order = np.argsort(y)
    Ws = W[np.ix_(order, order)]
    ds = d[order]
    inner = np.cumsum(2.0 * np.tril(Ws, -1).sum(axis=1) + np.diag(Ws))[:-1]
    vol = np.cumsum(ds)[:-1]
    total = ds.sum()
    cut = vol - inner
    cost = cut / np.maximum(vol, 1e-300) + cut / np.maximum(total - vol, 1e-300)
    lo, hi = max(min_size - 1, 0), max(y.size - min_size, 1)
    k = lo + int(np.argmin(cost[lo:hi])) if hi > lo else int(np.argmin(cost))
    side = np.zeros(y.size, dtype=bool)
    side[order[: k + 1]] = True
    return side


def _normalised_cut(
    W: np.ndarray, seed: int, search: bool, min_size: int = 1
) -> tuple[np.ndarray, float]:
    """Two-way normalised cut of a graph (Shi-Malik) by its second eigenvector.

    Args:
        W: (n, n) similarity of the sub-graph.
        seed: seed of the eigen-solver's start vector.
        search: split the eigenvector where the cut costs least (Shi-Malik's search) instead of at
            its mean (the AVPED paper).
        min_size: least nodes on either side of a searched split.

    Returns:
        (n,) bool side of each node and the normalised-cut cost.
    """
    d = W.sum(axis=1)
    s = 1.0 / np.sqrt(np.maximum(d, 1e-300))
    L = W * s[:, None]
    L *= s[None, :]
    _, vecs = _leading_eigenpairs(L, 2, seed)
    if vecs.shape[1] < 2:
        return np.zeros(W.shape[0], dtype=bool), np.inf
    y = vecs[:, 1] * s
    side = _best_threshold(W, d, y, min_size) if search else y > y.mean()
    if side.all() or not side.any():
        return side, np.inf
    cut = W[np.ix_(side, ~side)].sum()
    cost = cut / max(d[side].sum(), 1e-300) + cut / max(d[~side].sum(), 1e-300)
    return side, float(cost)


def _biharmonic_embedding(X: np.ndarray, n_neighbours: int, n_modes: int) -> np.ndarray:
    """Embedding whose Euclidean distances are biharmonic distances on a k-NN graph of points.

    The biharmonic distance (Lipman et al.) is d_B(i, j)^2 = (e_i - e_j)^T (L^+)^2 (e_i - e_j),
    L^+ the pseudo-inverse of the graph Laplacian. Here L = Delta - W is the Laplacian of the
    symmetric k-NN graph of the points (Gaussian weights, width the median neighbour distance), made
    connected by adding the Euclidean minimum spanning tree of the points, and L^+ is restricted to
    its ``n_modes`` lowest non-zero eigenpairs (phi_k, lambda_k), which carry the large-scale shape:
    the embedding of point i is (phi_k(i) / lambda_k)_k.

    Args:
        X: (N, 3) points.
        n_neighbours: neighbours per point of the graph.
        n_modes: eigenpairs kept.

    Returns:
        (N, m) embedding, m <= n_modes.
    """
    n = X.shape[0]
    if n < 3:
        return np.zeros((n, 1))
    D = pairwise_distances(X)
    k = min(n_neighbours, n - 1)
    nbr = np.argpartition(D + np.diag(np.full(n, np.inf)), k - 1, axis=1)[:, :k]
    rows = np.repeat(np.arange(n), k)
    cols = nbr.ravel()
    dist = D[rows, cols]
    mst = minimum_spanning_tree(csr_matrix(D + 1e-12 * (1 - np.eye(n)))).tocoo()
    rows = np.r_[rows, mst.row]
    cols = np.r_[cols, mst.col]
    dist = np.r_[dist, mst.data]
    h = max(float(np.median(dist)), 1e-6)
    w = np.exp(-((dist / h) ** 2))
    W = coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
    W = W.maximum(W.T)
    deg = np.asarray(W.sum(axis=1)).ravel()
    m = min(n_modes + 1, n - 1)
    if n <= 4 * _DENSE_EIG_MAX:
        Lap = np.diag(deg) - W.toarray()
        vals, vecs = np.linalg.eigh(Lap)
        vals, vecs = vals[:m], vecs[:, :m]
    else:
        Lap = csr_matrix((-W).tolil())
        Lap.setdiag(deg)
        vals, vecs = eigsh(Lap.tocsc(), k=m, sigma=-1e-3 * float(deg.mean()), which="LM",
                           v0=_start_vector(n, 0))
        order = np.argsort(vals)
        vals, vecs = vals[order], vecs[:, order]
    keep = vals > 1e-9 * max(float(vals.max()), 1e-300)
    return vecs[:, keep] / vals[keep]


class _PairSlots:
    """The pair matrices of the AVPED state, one slot a point, fixed capacity.

    Four (C, C) matrices, of which the upper triangle (slot a < slot b) holds pair {a, b}: the
    accumulated variation A, the inherited rows, the averaged distance and the play operator's
    reference. A point keeps its slot while it is tracked, so a frame that loses and gains a few
    points rewrites only their rows (the matrices are never re-indexed); the capacity grows by
    half when the free slots run out and is compacted when under a quarter of it is used.

    Args:
        capacity: slots.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.A = np.zeros((capacity, capacity))
        self.inh = np.zeros((capacity, capacity))
        self.avg = np.zeros((capacity, capacity))
        self.ref = np.zeros((capacity, capacity))
        self.X = np.zeros((3, capacity))
        self.lat2 = np.zeros(capacity)
        self.extra = np.zeros(capacity)
        self.young = np.zeros(capacity)

    def _resize(self, kept: np.ndarray, capacity: int) -> np.ndarray:
        """Move the kept slots, in ascending order (upper triangles stay upper), to slots 0.. of
        matrices of the new capacity; returns their new slots."""
        order = np.argsort(kept)
        new = np.empty_like(kept)
        new[order] = np.arange(kept.size)
        src = kept[order]
        m = src.size
        for name in ("A", "inh", "avg", "ref"):
            M = np.zeros((capacity, capacity))
            M[:m, :m] = getattr(self, name)[np.ix_(src, src)]
            setattr(self, name, M)
        self.X = np.zeros((3, capacity))
        self.lat2, self.extra, self.young = (np.zeros(capacity) for _ in range(3))
        self.capacity = capacity
        return new

    def make_room(self, kept: np.ndarray, n_new: int) -> np.ndarray:
        """Make room for ``n_new`` points besides the ``kept`` slots (K,); returns the kept
        points' slots after it (moved only when the capacity changes)."""
        need = kept.size + n_new
        if need > self.capacity:
            return self._resize(kept, max(need, self.capacity + self.capacity // 2, 16))
        if self.capacity > 64 and 4 * need < self.capacity:
            return self._resize(kept, max(2 * need, 16))
        return kept

    def free_slots(self, kept: np.ndarray, n_new: int) -> np.ndarray:
        """The ``n_new`` lowest slots not among ``kept``."""
        used = np.zeros(self.capacity, dtype=bool)
        used[kept] = True
        return np.flatnonzero(~used)[:n_new]

    def set_rows(self, rows: np.ndarray, cols: np.ndarray, D: np.ndarray) -> None:
        """New points' pairs: averaged distance and reference D (R, len(cols)), nothing
        accumulated or inherited."""
        zero = np.zeros_like(D)
        avped_kernels.scatter(self.avg, rows, cols, D)
        avped_kernels.scatter(self.ref, rows, cols, D)
        avped_kernels.scatter(self.A, rows, cols, zero)
        avped_kernels.scatter(self.inh, rows, cols, zero)

    def set_inherited(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray) -> None:
        """Inherited entries (len(rows), len(cols)) of the given slots."""
        avped_kernels.scatter(self.inh, rows, cols, values)

    def replace(self, slots: np.ndarray, A: np.ndarray) -> None:
        """Replace the accumulation of the given slots by A (N, N) and drop their inheritance."""
        avped_kernels.scatter(self.A, slots, slots, A)
        avped_kernels.scatter(self.inh, slots, slots, np.zeros_like(A))

    def effective_rows(
        self, rows: np.ndarray, cols: np.ndarray, fade: np.ndarray | None
    ) -> np.ndarray:
        """Effective AVPED A + w inh (len(rows), len(cols)) between the given slots, w the
        smaller fade (N,) of the two, fade given for ``cols`` (weight one when None); ``rows``
        among ``cols``."""
        weight = np.zeros(self.capacity)
        if fade is not None:
            weight[cols] = fade
        by_row, by_col = np.argsort(rows), np.argsort(cols)
        G = avped_kernels.gather(self.A, self.inh, rows[by_row], cols[by_col], weight,
                                 fade is not None)
        return G.take(_inverse(by_row), axis=0).take(_inverse(by_col), axis=1)

    def dense(self, slots: np.ndarray, fade: np.ndarray | None) -> np.ndarray:
        """Effective AVPED (N, N) of the given slots, in their order."""
        weight = np.zeros(self.capacity)
        if fade is not None:
            weight[slots] = fade
        return avped_kernels.dense(self.A, self.inh, slots, weight, fade is not None)

    def accumulate(
        self, slots: np.ndarray, X: np.ndarray, lat2: np.ndarray, extra: np.ndarray,
        young: np.ndarray, scale: float, lam: float, period: float,
    ) -> None:
        """One frame of the points at the given slots (see ``avped_kernels.accumulate``)."""
        self.X[:, slots] = X.T
        self.lat2[slots] = lat2
        self.extra[slots] = extra
        self.young[slots] = young
        avped_kernels.accumulate(self.avg, self.ref, self.A, np.sort(slots), self.X, self.lat2,
                                 self.extra, self.young, scale, lam, period)


class AvpedSegmenter:
    """Online AVPED segmenter of 3D point tracks (implements ``Segmenter``).

    Args:
        config: settings; the paper's defaults when None.
    """

    def __init__(self, config: AvpedConfig | None = None) -> None:
        self.config = config or AvpedConfig()
        avped_kernels.warm_up()
        self._ids = np.zeros(0, dtype=np.int64)
        self._slots = np.zeros(0, dtype=np.int64)
        self._X = np.zeros((0, 3))
        self._age = np.zeros(0, dtype=np.int64)
        self._labels = np.zeros(0, dtype=np.int64)
        self._pairs = _PairSlots(0)
        self._next_label = 0
        self._version = 0
        self._segmented_version = -1
        self._segmentation: Segmentation | None = None
        self.noise_scale = 1.0
        """Measured over modelled distance noise (averaged over frames); the dead-band is widened
        by it when above 1."""
        self._noise_frames = 0
        self._history: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self.last_gamma = float("nan")
        """RBF width gamma of the last clustering."""
        self.last_rank = 0
        """Rank l folded back at the last clustering."""

    # ------------------------------------------------------------------ accumulation
    @property
    def avped(self) -> np.ndarray:
        """The AVPED matrix (N, N) of the points of the last update, in their order (young
        points' inherited rows included)."""
        return self._pairs.dense(self._slots, self._fade(self._age))

    @property
    def ids(self) -> np.ndarray:
        """Ids (N,) of the points of the last update."""
        return self._ids

    def update(
        self, ids: np.ndarray, points: np.ndarray, noise_std: np.ndarray | None = None
    ) -> None:
        """Fold in one frame.

        Args:
            ids: (N,) int ids of the points seen, unique; ids not seen before are new points, ids
                seen before but missing now are dropped.
            points: (N, 3) positions in one frame per call (pairwise distances are used, so the
                frame may move); the third coordinate is taken as depth by the noise model.
            noise_std: optional (N,) standard deviation (m) of each point's position along its
                noisiest axis, replacing the depth model.

        Raises:
            ValueError: shapes do not match, ids repeat, or positions are not finite.
        """
        ids, X = checked_points(ids, points)
        sxy, sz = self._point_sigma(X, noise_std)
        self._reindex(ids, X)
        self._version += 1
        if ids.size < 2:
            self._X = X
            return
        cfg = self.config
        if cfg.adapt_noise:
            self._adapt_noise_scale(ids, X, sxy, sz)
        lat2 = sxy**2
        depth_model = not np.array_equal(sxy, sz)
        self._pairs.accumulate(
            self._slots, X, lat2, sz**2 - lat2 if depth_model else np.zeros_like(lat2),
            self._age < cfg.warmup_frames, self._band_scale(), cfg.smoothing,
            cfg.sample_period_s,
        )
        self._X = X
        self._age += 1

    def _adapt_noise_scale(self, ids: np.ndarray, X: np.ndarray, sxy: np.ndarray,
                           sz: np.ndarray) -> None:
        """Track the ratio of the measured to the modelled distance noise.

        On pairs among a subset of points seen in the last three frames, the second difference of
        the distance, d_t - 2 d_(t-1) + d_(t-2), is white noise of variance 6 sigma_ij^2 (smooth
        motion adds its small acceleration only); divided by the modelled sqrt(6) sigma_ij it is
        |N(0, s^2)| when the model is off by s, and its median (0.6745 s) gives s. Averaged over
        frames.
        """
        hist = self._history
        hist.append((ids, X, sxy, sz))
        if len(hist) > 3:
            hist.pop(0)
        if len(hist) < 3:
            return
        (i0, X0, _, _), (i1, X1, _, _), (i2, X2, sxy2, sz2) = hist
        common = np.intersect1d(np.intersect1d(i0, i1, assume_unique=True), i2,
                                assume_unique=True)
        if common.size < 8:
            return
        common = common[:: max(1, common.size // _NOISE_POINTS)][:_NOISE_POINTS]
        pts = []
        for ii, XX in ((i0, X0), (i1, X1), (i2, X2)):
            pts.append(XX[_positions_of(ii, common)])
        d = [pairwise_distances(P) for P in pts]
        second = np.abs(d[2] - 2.0 * d[1] + d[0])
        rows = _positions_of(i2, common)
        sigma = self._band_sigma(pts[2], d[2], sxy2[rows], sz2[rows])
        iu = _upper_pairs(common.size)
        ratio = second[iu] / (np.sqrt(6.0) * sigma[iu])
        s = float(median(ratio)) / 0.6745
        self.noise_scale = s if self._noise_frames == 0 else 0.9 * self.noise_scale + 0.1 * s
        self._noise_frames += 1

    def _point_sigma(
        self, X: np.ndarray, noise_std: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Lateral and depth standard deviations (N,) of each point's position."""
        if noise_std is not None:
            sigma = np.asarray(noise_std, dtype=np.float64).ravel()
            if sigma.shape != (X.shape[0],):
                raise ValueError(f"noise_std must have shape ({X.shape[0]},), got {sigma.shape}")
            return sigma, sigma
        cfg = self.config
        z = np.abs(X[:, 2])
        floor2 = cfg.noise_floor_m**2
        sxy = np.sqrt((cfg.lateral_noise * z) ** 2 + floor2)
        sz = np.sqrt((cfg.depth_noise * z**2) ** 2 + floor2)
        return sxy, sz

    def _band_sigma(
        self, X: np.ndarray, D: np.ndarray, sxy: np.ndarray, sz: np.ndarray
    ) -> np.ndarray:
        """Modelled standard deviation (N, N) of each pair's distance in one frame.

        The noise of d_ij is the noise of both points projected on the pair's direction u:
        var = sum over i, j of sxy^2 (1 - u_z^2) + sz^2 u_z^2.
        """
        lat2 = sxy**2
        var = np.add.outer(lat2, lat2)
        if not np.array_equal(sxy, sz):
            extra = sz**2 - lat2
            uz2 = np.subtract.outer(X[:, 2], X[:, 2])
            uz2 *= uz2
            d2 = D * D
            d2 += 1e-12
            uz2 /= d2
            uz2 *= np.add.outer(extra, extra)
            var += uz2
        np.sqrt(var, out=var)
        return var

    def _band_scale(self) -> float:
        """Dead-band half-width per standard deviation of a pair's distance in one frame:
        ``deadband_sigmas`` standard deviations of the change of the averaged distance, widened by
        the measured noise scale when above 1."""
        cfg = self.config
        lam = cfg.smoothing
        scale = cfg.deadband_sigmas * np.sqrt(2.0 * lam / (2.0 - lam))
        if cfg.adapt_noise:
            scale *= max(1.0, self.noise_scale)
        return float(scale)

    def _reindex(self, ids: np.ndarray, X: np.ndarray) -> None:
        """Follow the points of ``ids``: lost points free their slots, new ones take free slots,
        their pairs initialised (O(N) a new point, nothing moved for the points kept)."""
        if np.array_equal(ids, self._ids):
            return
        _, new_pos, old_pos = np.intersect1d(ids, self._ids, assume_unique=True,
                                             return_indices=True)
        n = ids.size
        age = np.zeros(n, dtype=np.int64)
        labels = np.full(n, -1, dtype=np.int64)
        age[new_pos] = self._age[old_pos]
        labels[new_pos] = self._labels[old_pos]
        fresh = np.setdiff1d(np.arange(n), new_pos, assume_unique=True)
        slots = np.full(n, -1, dtype=np.int64)
        slots[new_pos] = self._slots[old_pos]
        slots[new_pos] = self._pairs.make_room(slots[new_pos], fresh.size)
        slots[fresh] = self._pairs.free_slots(slots[new_pos], fresh.size)
        if fresh.size:
            pairs = self._pairs
            fs = slots[fresh]
            D = np.linalg.norm(X[fresh, None, :] - X[None, :, :], axis=-1)
            pairs.set_rows(fs, slots, D)
            if new_pos.size:
                self._init_new_rows(slots, age, labels, fresh, new_pos, D[:, new_pos])
        self._ids = ids.copy()
        self._slots = slots
        self._age, self._labels = age, labels

    def _fade(self, age: np.ndarray) -> np.ndarray | None:
        """Weight (N,) of each point's inherited row: fading linearly over its first
        ``inherit_frames`` frames, or None (weight one for good) when that is not positive; a
        pair's weight is the smaller of its points'."""
        K = self.config.inherit_frames
        if K <= 0:
            return None
        return np.clip(1.0 - age / max(K, 1), 0.0, 1.0)

    def _init_new_rows(
        self,
        slots: np.ndarray,
        age: np.ndarray,
        labels: np.ndarray,
        fresh: np.ndarray,
        kept: np.ndarray,
        dist: np.ndarray,
    ) -> None:
        """Eq. 13: a new point's inherited AVPED row and label from its nearest kept neighbours'
        rows in the effective AVPED.

        Args:
            slots: (N,) slot of each point (new ones' rows cleared).
            age: (N,) age of each point.
            labels: (N,) label of each point (-1 for new ones), set in place for new ones.
            fresh: (F,) positions of the new points.
            kept: (K,) positions of the points kept.
            dist: (F, K) distances from the new points to the kept ones.
        """
        cfg = self.config
        k = min(cfg.init_neighbours, kept.size)
        nbr = np.argpartition(dist, k - 1, axis=1)[:, :k] if k < kept.size else \
            np.broadcast_to(np.arange(k), dist.shape).copy()
        nd = np.take_along_axis(dist, nbr, axis=1)
        order = np.argsort(nd, axis=1)
        nbr = np.take_along_axis(nbr, order, axis=1)
        nd = np.take_along_axis(nd, order, axis=1)
        rows = kept[nbr]
        used, inv = np.unique(rows, return_inverse=True)
        inv = inv.reshape(rows.shape)
        G = self._pairs.effective_rows(slots[used], slots, self._fade(age))
        # Only neighbours rigid with the nearest one: a point lies on one part, and averaging in
        # a row of another part would give it AVPED to its own part that never goes away.
        rigid = G[inv[:, :1], rows] <= cfg.gamma_floor_m / cfg.sample_period_s
        w = np.exp(-cfg.alpha * (nd - nd[:, :1])) * rigid
        w /= w.sum(axis=1, keepdims=True)
        # The weighted sum of each new point's neighbour rows (M is sparse: k entries a row).
        new_rows = np.zeros((fresh.size, slots.size))
        for c in range(k):
            new_rows += w[:, c, None] * G[inv[:, c]]
        M = np.zeros((fresh.size, used.size))
        np.put_along_axis(M, inv, w, axis=1)
        fs = slots[fresh]
        self._pairs.set_inherited(fs, slots, new_rows)
        self._pairs.set_inherited(fs, fs, new_rows[:, used] @ M.T)
        nbr_labels = labels[rows]
        for r, i in enumerate(fresh):
            valid = nbr_labels[r] >= 0
            if valid.any():
                votes = np.bincount(nbr_labels[r][valid], weights=w[r][valid])
                labels[i] = int(np.argmax(votes))

    # ------------------------------------------------------------------ clustering
    def segment(self) -> Segmentation:
        """Segment the points of the last update (clustering on demand).

        Returns:
            Labels per point, stable across calls: a part keeps its label.
        """
        if self._segmented_version == self._version and self._segmentation is not None:
            return self._segmentation
        n = self._ids.size
        cfg = self.config
        if n < 2 * cfg.min_segment_points:
            labels = np.where(self._labels >= 0, self._labels, self._first_label())
        else:
            labels = self._cluster()
        self._labels = labels
        self._segmentation = Segmentation(
            ids=self._ids.copy(), labels=labels.copy(), n_segments=int(np.unique(labels).size)
        )
        self._segmented_version = self._version
        return self._segmentation

    def _first_label(self) -> int:
        if self._next_label == 0:
            self._next_label = 1
        return 0

    def _cluster(self) -> np.ndarray:
        cfg = self.config
        A = self.avped
        n = A.shape[0]
        prior = self._labels
        present = np.unique(prior[prior >= 0])
        rank = min(max(cfg.rank, present.size + 1), n - 2)
        vals, vecs = _leading_eigenpairs(self._double_centred(A), rank + 1, cfg.seed)
        pos = vals > 1e-9 * max(float(np.abs(vals).max()), 1e-300)
        Z = vecs[:, pos] * np.sqrt(vals[pos])
        floor = cfg.gamma_floor_m / cfg.sample_period_s
        gamma = self._gamma(A, floor)
        self.last_gamma = gamma
        W = self._similarity(Z, A, gamma)
        if cfg.fold_back:
            lead = np.flatnonzero(pos)[:rank]
            self.last_rank = lead.size
            self._pairs.replace(self._slots, self._fold_back(vecs[:, lead], vals[lead]))

        if present.size == 0:
            labels = np.full(n, self._first_label(), dtype=np.int64)
        else:
            labels = self._spread(W, prior)
        labels = self._split(labels, Z, A, floor)
        for _ in range(cfg.respread):
            labels = self._spread(W, labels)
        return self._merge(labels, A)

    def _spread(self, W: np.ndarray, prior: np.ndarray) -> np.ndarray:
        """Labels after label spreading (eq. 10) from ``prior`` (N,), -1 for unlabelled."""
        present = np.unique(prior[prior >= 0])
        Y0 = (prior[:, None] == present[None, :]).astype(np.float64)
        Y = _spread_labels(W, Y0, self.config.mu)
        labels = present[np.argmax(Y, axis=1)]
        keep = (Y.max(axis=1) <= 0.0) & (prior >= 0)
        labels[keep] = prior[keep]
        return labels

    def _gamma(self, A: np.ndarray, floor: float) -> float:
        """gamma = gamma_scale mean(A) (eq. 8's default), floored and capped."""
        cfg = self.config
        cap = cfg.gamma_max_m / cfg.sample_period_s if cfg.gamma_max_m > 0 else np.inf
        return float(min(max(cfg.gamma_scale * float(A.mean()), floor), max(cap, floor)))

    def _similarity(self, Z: np.ndarray, A: np.ndarray, gamma: float) -> np.ndarray:
        """RBF similarity (N, N) of the embedding (eq. 8) or of the AVPED itself."""
        if self.config.similarity == "embedding":
            return np.exp(-_squared_distances(Z) / gamma**2)
        return np.exp(-((A / gamma) ** 2))

    def _merge(self, labels: np.ndarray, A: np.ndarray) -> np.ndarray:
        """Merge segments that did not move relative to each other (mean cross AVPED small)."""
        limit = self.config.merge_avped_m / self.config.sample_period_s
        if limit <= 0.0:
            return labels
        while True:
            groups, inverse = np.unique(labels, return_inverse=True)
            if groups.size < 2:
                return labels
            member = np.zeros((labels.size, groups.size))
            member[np.arange(labels.size), inverse] = 1.0
            count = member.sum(axis=0)
            cross = (member.T @ A @ member) / np.outer(count, count)
            np.fill_diagonal(cross, np.inf)
            a, b = np.unravel_index(np.argmin(cross), cross.shape)
            if cross[a, b] >= limit:
                return labels
            # The larger segment keeps its label, so that a part keeps its label.
            keep, drop = (a, b) if count[a] >= count[b] else (b, a)
            labels = np.where(labels == groups[drop], groups[keep], labels)

    @staticmethod
    def _double_centred(A: np.ndarray) -> np.ndarray:
        """B = -1/2 J (A o A) J (eq. 5)."""
        S = A * A
        r = S.mean(axis=1)
        S -= r[:, None]
        S -= r[None, :]
        S += r.mean()
        S *= -0.5
        return S

    @staticmethod
    def _fold_back(V: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """D~_l from B_l = V_l Lambda_l V_l^T by eq. 14."""
        Zl = V * np.sqrt(lam)
        D = _squared_distances(Zl)
        np.sqrt(D, out=D)
        np.fill_diagonal(D, 0.0)
        return D

    def _reused_label(self, labels: np.ndarray, members: np.ndarray, parent: int) -> int:
        """Label of a segment cut off ``parent``: the label most of its points had at the last
        call when that was another one (spreading had drawn them away from it; the part keeps its
        label), else a fresh one.
        """
        before = self._labels[members]
        before = before[before >= 0]
        if before.size:
            values, counts = np.unique(before, return_counts=True)
            best = int(values[np.argmax(counts)])
            if counts.max() * 2 > members.size and best != parent:
                return best
        new = self._next_label = max(self._next_label, int(labels.max()) + 1)
        self._next_label += 1
        return new

    def _split(self, labels: np.ndarray, Z: np.ndarray, A: np.ndarray, floor: float) -> np.ndarray:
        """New segments by normalised cuts of each label's sub-graph (cost below tau)."""
        cfg = self.config
        queue = [int(g) for g in np.unique(labels)]
        n_segments = len(queue)
        while queue and n_segments < cfg.max_segments:
            g = queue.pop(0)
            idx = np.flatnonzero(labels == g)
            if idx.size < 2 * cfg.min_segment_points:
                continue
            Ag = A[np.ix_(idx, idx)]
            gamma = self._gamma(Ag, floor)
            Wg = self._similarity(Z[idx], Ag, gamma)
            side, cost = _normalised_cut(Wg, cfg.seed, cfg.cut_search,
                                         cfg.min_segment_points)
            small = side if side.sum() <= (~side).sum() else ~side
            if cost >= cfg.tau or small.sum() < cfg.min_segment_points:
                continue
            new = self._reused_label(labels, idx[small], g)
            labels[idx[small]] = new
            n_segments += 1
            queue += [g, new]
        return labels

    # ------------------------------------------------------------------ structure
    def structure(self) -> list[tuple[int, int]]:
        """Kinematic structure: the MST over segments with E = beta AVPED + (1 - beta) biharmonic.

        Both terms are divided by their mean over segment pairs, so that beta weighs quantities of
        comparable size (the paper leaves their units open). A segment's AVPED to another is the
        mean over their point pairs; its biharmonic position is the mean embedding of its points.

        Returns:
            Edges (label_a, label_b), label_a < label_b, of the spanning tree; empty for one
            segment.
        """
        seg = self.segment()
        groups = np.unique(seg.labels)
        if groups.size < 2:
            return []
        cfg = self.config
        member = (seg.labels[:, None] == groups[None, :]).astype(np.float64)
        count = member.sum(axis=0)
        avped = (member.T @ self.avped @ member) / np.outer(count, count)
        emb = _biharmonic_embedding(self._X, cfg.biharmonic_neighbours, cfg.biharmonic_modes)
        centres = (member.T @ emb) / count[:, None]
        bih = np.sqrt(_squared_distances(centres))
        off = ~np.eye(groups.size, dtype=bool)
        E = (cfg.beta * avped / max(float(avped[off].mean()), 1e-300)
             + (1.0 - cfg.beta) * bih / max(float(bih[off].mean()), 1e-300))
        E = np.where(off, E + 1e-12, 0.0)
        tree = minimum_spanning_tree(csr_matrix(E)).tocoo()
        edges = []
        for a, b in zip(tree.row.tolist(), tree.col.tolist(), strict=True):
            ga, gb = int(groups[a]), int(groups[b])
            edges.append((min(ga, gb), max(ga, gb)))
        return sorted(edges)
