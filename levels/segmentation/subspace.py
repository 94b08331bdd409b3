"""Trajectory-subspace segmentation by Local Subspace Affinity (LSA), online.

The motion segmentation of "A multi-view stereo system for articulated motion analysis" (seed
004), which found LSA (Yan and Pollefeys) the best of GPCA, subspace RANSAC and LSA on 3D
trajectories. The trajectories of the points of one rigid body, stacked over S frames,
x_i = [R_1 t_1; ...; R_S t_S] [p_i; 1], span a subspace of rank at most 4 of R^{3S}; LSA:

1. the trajectory matrix W (N x 3S) of the points tracked over the window, written as each
   point's newest position and its displacements to the earlier frames, with one constant
   coordinate appended (``trajectory_rows``, ``SubspaceConfig.homogeneous_m``), is projected on its
   leading r singular vectors, r the count of singular values above the noise bound
   2 sigma (sqrt(N) + sqrt(3S + 1)) (at least ``max_local_rank``);
2. every projected trajectory is normalised to unit length;
3. each point's local subspace is spanned by itself and its ``neighbours`` nearest trajectories
   by angle, its dimension m_i the count of singular values above the same noise bound (at most
   ``max_local_rank``);
4. affinity A_ij = exp(-sum_l sin^2(theta_l)) over the min(m_i, m_j) principal angles of the
   two local subspaces (sum_l sin^2 = min(m_i, m_j) - ||U_i^T U_j||_F^2);
5. spectral clustering of A into ``groups`` groups, k-means on the unit rows of
   its leading eigenvectors from farthest-point seeds.

Around the clustering (``WindowSegmenter``): a sliding window of ``window_frames`` frames makes
the method online (the paper keeps every frame and the points tracked throughout); groups that
one rigid motion explains are merged (planar patches of one body on different planes have
different local subspaces); points tracked over part of the window take the segment whose rigid
motion explains their partial track; labels are carried over from the last call by overlap.

The number of groups: LSA takes it as known. The eigengap of the normalised affinity was tried
and found 2 groups on every 2-5 part chain (the affinity is dense: adjacent links share their
joint's trajectories, A ~ 0.5 between them against 0.6-0.75 within); over-segmenting into
``groups`` groups and merging by motion found the parts (``tests/test_trajectory_segmenters.py``).
"""

from __future__ import annotations

import numpy as np

from omip_py.config import SubspaceConfig
from omip_py.levels.segmentation.trajectories import (
    WindowSegmenter,
    farthest_points,
    kmeans,
    spectral_embedding,
)

__all__ = ["SubspaceSegmenter", "local_subspace_affinity"]


def _noise_rank(s: np.ndarray, bound: float, most: int) -> int:
    return int(min(max(int(np.sum(s > bound)), 1), most))


def local_subspace_affinity(
    W: np.ndarray, sigma: float, neighbours: int, max_local_rank: int
) -> tuple[np.ndarray, np.ndarray]:
    """LSA affinity of trajectories (steps 1-4 of the module docstring).

    Args:
        W: (N, D) trajectories, one per row.
        sigma: noise standard deviation of one coordinate (m).
        neighbours: neighbours spanning each local subspace.
        max_local_rank: largest local subspace dimension.

    Returns:
        Affinity (N, N) and local subspace dimensions (N,).
    """
    N, D = W.shape
    U, s, _ = np.linalg.svd(W, full_matrices=False)
    r = max(_noise_rank(s, 2.0 * sigma * (np.sqrt(N) + np.sqrt(D)), s.size),
            min(max_local_rank, s.size))
    Y = U[:, :r] * s[:r]
    norm = np.linalg.norm(Y, axis=1)
    Yn = Y / np.maximum(norm, 1e-300)[:, None]
    k = min(neighbours, N - 1)
    cos = np.abs(Yn @ Yn.T)
    nbr = np.argsort(-cos, axis=1)[:, : k + 1]
    local = Yn[nbr]
    _, ls, lvt = np.linalg.svd(local, full_matrices=False)
    rel = 2.0 * sigma / np.maximum(norm, 1e-300) * (np.sqrt(k + 1) + np.sqrt(r))
    m_max = min(max_local_rank, ls.shape[1])
    dims = np.array([_noise_rank(ls[i], rel[i], m_max) for i in range(N)])
    basis = np.transpose(lvt[:, :m_max, :], (0, 2, 1)).copy()
    basis *= (np.arange(m_max)[None, None, :] < dims[:, None, None])
    flat = np.transpose(basis, (0, 2, 1)).reshape(N * m_max, r)
    G = (flat @ flat.T).reshape(N, m_max, N, m_max)
    cos2 = np.einsum("imjn,imjn->ij", G, G)
    sin2 = np.minimum.outer(dims, dims) - cos2
    return np.exp(-np.maximum(sin2, 0.0)), dims


def trajectory_rows(traj: np.ndarray, homogeneous_m: float) -> np.ndarray:
    """Rows (K, 3S + 1) of the trajectory matrix: a point's newest position, its displacements
    to the S - 1 earlier sampled frames, and the constant ``homogeneous_m``.

    The rows are an invertible linear map of the stacked positions, so that every rigid body
    still spans rank 4, but the static structure weighs as one frame rather than S: with the
    positions stacked, subspace angles between a body and one turned by 35 degrees were under
    20 degrees (affinity 0.8-0.99 between all the links of a 4-part chain).

    Args:
        traj: (S, K, 3) positions, the newest frame last.
        homogeneous_m: the appended constant (m).
    """
    S, K, _ = traj.shape
    disp = traj[:-1] - traj[-1:]
    return np.concatenate([traj[-1], np.transpose(disp, (1, 0, 2)).reshape(K, 3 * (S - 1)),
                           np.full((K, 1), homogeneous_m)], axis=1)


class SubspaceSegmenter(WindowSegmenter):
    """Online LSA segmenter of 3D point tracks (implements ``Segmenter``).

    Args:
        config: settings; LSA's defaults when None.
    """

    def __init__(self, config: SubspaceConfig | None = None) -> None:
        self.config = config or SubspaceConfig()
        c = self.config
        super().__init__(c.window_frames, c.samples, c.min_segment_points, c.merge_sigmas,
                         (c.depth_noise, c.lateral_noise, c.noise_floor_m))
        self.last_dims = np.zeros(0, dtype=np.int64)
        """Local subspace dimensions of the last clustering."""

    def _cluster(self, traj: np.ndarray, sigma: np.ndarray, ids: np.ndarray) -> np.ndarray:
        c = self.config
        K = traj.shape[1]
        W = trajectory_rows(traj, c.homogeneous_m)
        # Displacement rows carry the noise of two positions.
        noise = np.sqrt(2.0 / 3.0) * float(np.median(sigma))
        A, self.last_dims = local_subspace_affinity(W, noise, c.neighbours, c.max_local_rank)
        vals, vecs = spectral_embedding(A, c.groups)
        n = min(c.groups, vals.size)
        if n < 2:
            return np.zeros(K, dtype=np.int64)
        E = vecs[:, :n]
        E = E / np.maximum(np.linalg.norm(E, axis=1), 1e-300)[:, None]
        init = farthest_points(E, n, int(np.argmax(A.sum(axis=1))))
        return kmeans(E, E[init])
