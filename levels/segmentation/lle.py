"""LLE k-wise spectral segmentation with centroid propagation, online.

The method of "Robust spectral 3D-bodypart segmentation along time" (seed "lle-spectral"), fed
frame by frame with point tracks; every ``segment`` call is one time step t of its section 4:

1. The points (and, for t > 0, the previous segments' centroids, eq. 2) are mapped by locally
   linear embedding (Roweis and Saul: reconstruction weights from ``neighbours`` nearest points,
   regularised local Gram matrices; the bottom eigenvectors of M = (I - W)^T (I - W), the
   constant one dropped) to d dimensions, d = max(``dimensions``, segments so far) (section 5.2),
   giving the embedded points Y(t) and the embedded old centroids c'_j(t) (eq. 3).
2. Branch terminations of Y(t) (section 3.2): a point is one when the projections of its
   neighbours on their principal line all lie on one side of its own; terminations that are
   neighbours are one branch; the number of clusters n(t) is the number of branches plus one.
3. Seeds (section 3.4): at t = 0 the branch terminations (and the point farthest from them, for
   the "torso"); at t > 0, k-means of Y(t) from the terminations partitions it into branches, old
   seeds in one branch are merged (the first kept), and a branch without an old seed gets its
   termination as a new seed.
4. 3-wise clustering (section 3.1, Agarwal et al.): the hyperedges are triads of embedded
   points, with affinity h = exp(-area / median area) (collinear triads: high affinity); the
   graph G approximating the hypergraph by clique averaging is g_ij = mean over
   ``triads_per_pair`` sampled third points of h(i, j, k); spectral clustering of G (leading
   eigenvectors of its normalised affinity, unit rows) by k-means from the seeds.
5. The labels of the points are those of their clusters; the clusters' centroids are carried to
   the next call (section 3.3).

What the paper leaves open or does not meet, chosen here and tested on ``articulated_chain``:

- The input. The paper embeds one frame's body shape (voxels); the parts of a scene of rigid
  bodies are told apart by motion, not shape. Each point's LLE input is its newest position and
  ``motion_weight`` times its displacements to ``samples`` frames of the last ``window_frames``
  (``window_frames`` = 1 is the paper's input).
- The centroids carried over are the mean inputs of each previous segment's points at the new
  time (the paper adds the old 3D centroids to the new cloud; a window input has no old
  coordinates to add).
- The clusters follow the embedded shape, and the static scene (a table, a wall and a floor)
  has several branches: clusters that one rigid motion explains over the window are merged, and
  every point then takes the cluster whose motion explains its track best (``WindowSegmenter``,
  shared with the subspace segmenter; ``merge_sigmas``).
- The hyperedge size is 3 whatever d (the paper's triads for d = 3), and the neighbours of the
  termination test are the ``neighbours`` nearest in the embedding (the paper learns a radius).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from omip_py.config import LleConfig
from omip_py.levels.segmentation.trajectories import (
    WindowSegmenter,
    farthest_points,
    kmeans,
    spectral_embedding,
)

__all__ = ["LleSegmenter", "locally_linear_embedding", "branch_terminations", "triad_graph"]


def locally_linear_embedding(
    F: np.ndarray, neighbours: int, dimensions: int, regularisation: float
) -> np.ndarray:
    """Locally linear embedding (Roweis and Saul).

    Args:
        F: (N, D) input points.
        neighbours: k nearest neighbours reconstructing each point.
        dimensions: d, the embedding dimension.
        regularisation: Tikhonov term of each local Gram matrix, relative to its trace.

    Returns:
        (N, d) embedding, the bottom eigenvectors of (I - W)^T (I - W) after the constant one.
    """
    N = F.shape[0]
    k = min(neighbours, N - 1)
    _, nbr = cKDTree(F).query(F, k=k + 1)
    nbr = nbr[:, 1:]
    Z = F[nbr] - F[:, None, :]
    C = np.einsum("nkd,nld->nkl", Z, Z)
    tr = np.trace(C, axis1=1, axis2=2)
    C += (regularisation * np.maximum(tr, 1e-12))[:, None, None] * np.eye(k)[None]
    w = np.linalg.solve(C, np.ones((N, k, 1)))[:, :, 0]
    w /= w.sum(axis=1, keepdims=True)
    IW = np.eye(N)
    np.add.at(IW, (np.repeat(np.arange(N), k), nbr.ravel()), -w.ravel())
    M = IW.T @ IW
    _, vecs = np.linalg.eigh(M)
    d = min(dimensions, N - 2)
    return vecs[:, 1 : d + 1] * np.sqrt(N)


def branch_terminations(Y: np.ndarray, neighbours: int) -> list[int]:
    """Branch terminations of an embedded cloud (section 3.2), one per branch.

    Args:
        Y: (N, d) embedded points.
        neighbours: neighbours of the test.

    Returns:
        One termination index per branch (terminations that are neighbours form one branch; the
        one farthest from the cloud's centre represents it).
    """
    N = Y.shape[0]
    k = min(neighbours, N - 1)
    if k < 2:
        return []
    _, nbr = cKDTree(Y).query(Y, k=k + 1)
    P = Y[nbr]
    centred = P - P.mean(axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    line = vt[:, 0, :]
    proj = np.einsum("nkd,nd->nk", centred, line)
    own, others = proj[:, 0], proj[:, 1:]
    term = (own <= others.min(axis=1)) | (own >= others.max(axis=1))
    idx = np.flatnonzero(term)
    if idx.size == 0:
        return []
    # Connected groups of terminations in the neighbour graph.
    parent = {int(i): int(i) for i in idx}

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    is_term = np.zeros(N, dtype=bool)
    is_term[idx] = True
    for i in idx.tolist():
        for j in nbr[i, 1:].tolist():
            if is_term[j]:
                parent[find(i)] = find(j)
    centre = Y.mean(axis=0)
    far = np.sum((Y - centre) ** 2, axis=1)
    best: dict[int, int] = {}
    for i in idx.tolist():
        r = find(i)
        if r not in best or far[i] > far[best[r]]:
            best[r] = i
    return sorted(best.values())


def triad_graph(Y: np.ndarray, triads_per_pair: int, rng: np.random.Generator) -> np.ndarray:
    """Graph (N, N) approximating the 3-wise collinearity hypergraph by clique averaging.

    The hyperedge affinity of a triad is exp(-area / median area); g_ij is its mean over sampled
    third points k (Heron's formula on squared distances).
    """
    N = Y.shape[0]
    sq = np.einsum("ij,ij->i", Y, Y)
    D2 = np.maximum(sq[:, None] + sq[None, :] - 2.0 * Y @ Y.T, 0.0).astype(np.float32)
    ks = rng.integers(0, N, size=(N, N, triads_per_pair))
    a2 = D2[:, :, None]
    b2 = np.take_along_axis(D2[:, None, :], ks, axis=2)
    c2 = D2[np.arange(N)[None, :, None], ks]
    # Heron: 16 area^2 = 4 a^2 b^2 - (a^2 + b^2 - c^2)^2
    area2 = 4.0 * a2 * b2 - (a2 + b2 - c2) ** 2
    area = np.sqrt(np.maximum(area2, 0.0, out=area2), out=area2)
    scale = max(float(np.median(area.ravel()[::7])), 1e-12)
    area /= -scale
    G = np.exp(area, out=area).mean(axis=2, dtype=np.float64)
    G = 0.5 * (G + G.T)
    np.fill_diagonal(G, 0.0)
    return G


class LleSegmenter(WindowSegmenter):
    """Online LLE k-wise spectral segmenter of 3D point tracks (implements ``Segmenter``).

    Args:
        config: settings; the paper's defaults when None.
    """

    def __init__(self, config: LleConfig | None = None) -> None:
        self.config = config or LleConfig()
        c = self.config
        super().__init__(c.window_frames, c.samples, c.min_segment_points, c.merge_sigmas,
                         (c.depth_noise, c.lateral_noise, c.noise_floor_m))
        self._rng = np.random.default_rng(c.seed)
        self.last_terminations = 0
        """Branch terminations found at the last clustering."""

    def _inputs(self, traj: np.ndarray) -> np.ndarray:
        S, K, _ = traj.shape
        disp = (traj[:-1] - traj[-1:]) * self.config.motion_weight
        return np.concatenate([traj[-1], np.transpose(disp, (1, 0, 2)).reshape(K, 3 * (S - 1))],
                              axis=1)

    def _cluster(self, traj: np.ndarray, sigma: np.ndarray, ids: np.ndarray) -> np.ndarray:
        c = self.config
        F = self._inputs(traj)
        K = F.shape[0]
        before = np.array([self._prev.get(int(i), -1) for i in ids.tolist()])
        olds = [g for g in np.unique(before[before >= 0]).tolist() if np.any(before == g)]
        centroids = np.array([F[before == g].mean(axis=0) for g in olds]).reshape(-1, F.shape[1])
        Faug = np.concatenate([F, centroids], axis=0)
        d = max(c.dimensions, len(olds))
        Y = locally_linear_embedding(Faug, c.neighbours, d, c.regularisation)
        terms = branch_terminations(Y[:K], c.neighbours)
        self.last_terminations = len(terms)
        n = min(len(terms) + 1, c.max_segments)
        if not olds:
            seeds = list(terms[: n - 1])
            if len(seeds) < n:
                seeds = farthest_points(Y[:K], n, seeds[0] if seeds else 0).tolist()
            seed_nodes = seeds
        else:
            seed_nodes = self._propagated_seeds(Y, K, terms, n)
        if len(seed_nodes) < 2:
            return np.zeros(K, dtype=np.int64)
        G = triad_graph(Y, c.triads_per_pair, self._rng)
        _, vecs = spectral_embedding(G, len(seed_nodes))
        E = vecs / np.maximum(np.linalg.norm(vecs, axis=1), 1e-300)[:, None]
        return kmeans(E, E[np.array(seed_nodes)])[:K]

    @staticmethod
    def _propagated_seeds(Y: np.ndarray, K: int, terms: list[int], n: int) -> list[int]:
        """Section 3.4: branches by k-means from the terminations; old seeds (rows K.. of Y) in
        one branch merged, a branch without one seeded at its termination."""
        old_nodes = list(range(K, Y.shape[0]))
        if not terms:
            return old_nodes
        centres = [Y[t] for t in terms]
        if n > len(terms):
            centres.append(Y[:K].mean(axis=0))
        branch = kmeans(Y, np.array(centres))
        seeds: list[int] = []
        taken: set[int] = set()
        for node in old_nodes:
            if int(branch[node]) not in taken:
                taken.add(int(branch[node]))
                seeds.append(node)
        for b, t in enumerate(terms):
            if b not in taken:
                seeds.append(t)
        return seeds
