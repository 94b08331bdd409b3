"""Baseline segmenter: Delaunay-graph edge-length deviation, a threshold, connected components.

The method of "A simple and practical solution to the rigid body motion segmentation problem using a
RGB-D camera" (Perera and Barnes, seed 002), behind the ``Segmenter`` interface:

- ``update`` (every frame, O(N^2)): running mean and variance (Welford) of the 3D distance of every
  pair of points alive together, so that any pair can become a Delaunay edge later.
- ``segment``: Delaunay triangulation of the points in the image (their 3D positions of the last
  update projected with a pinhole, x/z, y/z: the triangulation does not depend on the focal
  length or the principal point; or the pixels passed to ``update``); an edge whose 3D length has a
  standard deviation over the frames both ends were seen of ``threshold_m`` or more is non-rigid
  and pruned;
  the connected components of what remains are the segments. Labels are carried over from the
  previous call by a Hungarian matching of overlaps, so that a part keeps its label.
- ``structure``: the minimum spanning tree over segment centroids (3D distance); the paper builds no
  structure, this makes the baseline comparable.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
from scipy.spatial import Delaunay, QhullError

from omip_py.levels.segmentation.avped import pairwise_distances
from omip_py.levels.segmentation.base import Segmentation, checked_points

__all__ = ["DelaunaySegmenter"]


class DelaunaySegmenter:
    """Online Delaunay edge-deviation segmenter (implements ``Segmenter``).

    Args:
        threshold_m: standard deviation of an edge's 3D length (m) from which the edge is
            non-rigid (the paper uses 20 mm on Kinect data).
        min_history: frames both ends of an edge must have been seen together for its deviation
            to be judged; younger edges (a replaced track) do not link components, or a new point
            with a std of 0 over one frame would join every part it touches.
    """

    def __init__(self, threshold_m: float = 0.02, min_history: int = 10) -> None:
        if threshold_m <= 0:
            raise ValueError(f"threshold_m must be positive, got {threshold_m}")
        self.threshold_m = threshold_m
        self.min_history = min_history
        self._ids = np.zeros(0, dtype=np.int64)
        self._X = np.zeros((0, 3))
        self._uv: np.ndarray | None = None
        self._mean = np.zeros((0, 0))
        self._m2 = np.zeros((0, 0))
        self._age = np.zeros(0, dtype=np.int64)
        self._labels = np.zeros(0, dtype=np.int64)
        self._next_label = 0

    def update(
        self, ids: np.ndarray, points: np.ndarray, pixels: np.ndarray | None = None
    ) -> None:
        """Fold in one frame.

        Args:
            ids: (N,) unique int ids of the points seen.
            points: (N, 3) positions in the camera frame (z > 0 in front of the camera), or in any
                frame when ``pixels`` is given.
            pixels: optional (N, 2) image positions to triangulate instead of the projection.

        Raises:
            ValueError: shapes do not match, ids repeat, or positions are not finite.
        """
        ids, X = checked_points(ids, points)
        if pixels is not None:
            pixels = np.asarray(pixels, dtype=np.float64)
            if pixels.shape != (ids.size, 2):
                raise ValueError(f"pixels must have shape ({ids.size}, 2), got {pixels.shape}")
        self._reindex(ids)
        D = pairwise_distances(X) if ids.size else np.zeros((0, 0))
        self._age += 1
        n = np.minimum.outer(self._age, self._age).astype(np.float64)
        delta = D - self._mean
        self._mean += delta / n
        delta *= D - self._mean
        self._m2 += delta
        self._X = X
        self._uv = pixels

    def _reindex(self, ids: np.ndarray) -> None:
        if np.array_equal(ids, self._ids):
            return
        _, new_pos, old_pos = np.intersect1d(ids, self._ids, assume_unique=True,
                                             return_indices=True)
        n = ids.size
        mean = np.zeros((n, n))
        m2 = np.zeros((n, n))
        kept, src = np.ix_(new_pos, new_pos), np.ix_(old_pos, old_pos)
        mean[kept] = self._mean[src]
        m2[kept] = self._m2[src]
        age = np.zeros(n, dtype=np.int64)
        age[new_pos] = self._age[old_pos]
        labels = np.full(n, -1, dtype=np.int64)
        labels[new_pos] = self._labels[old_pos]
        self._ids, self._mean, self._m2, self._age, self._labels = ids.copy(), mean, m2, age, labels

    def _edges(self) -> np.ndarray:
        """Delaunay edges (E, 2) of the points in the image."""
        n = self._ids.size
        if self._uv is not None:
            uv = self._uv
        else:
            z = np.where(np.abs(self._X[:, 2]) > 1e-9, self._X[:, 2], 1e-9)
            uv = self._X[:, :2] / z[:, None]
        if n < 3:
            return np.array([[0, 1]]) if n == 2 else np.zeros((0, 2), dtype=np.int64)
        try:
            tri = Delaunay(uv)
        except QhullError:
            # Degenerate (collinear) image positions: chain the points in image order.
            order = np.lexsort(uv.T[::-1])
            return np.c_[order[:-1], order[1:]]
        s = tri.simplices
        e = np.r_[s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]]
        e.sort(axis=1)
        return np.unique(e, axis=0)

    def edge_std(self) -> tuple[np.ndarray, np.ndarray]:
        """The Delaunay edges (E, 2) of the last update and the std (E,) of their 3D lengths."""
        e = self._edges()
        if e.size == 0:
            return e, np.zeros(0)
        n = np.minimum(self._age[e[:, 0]], self._age[e[:, 1]]).astype(np.float64)
        var = self._m2[e[:, 0], e[:, 1]] / np.maximum(n, 1.0)
        return e, np.sqrt(np.maximum(var, 0.0))

    def segment(self) -> Segmentation:
        """Connected components of the rigid Delaunay edges, labels matched to the last call.

        Returns:
            Labels per point of the last update.
        """
        n = self._ids.size
        if n == 0:
            return Segmentation(ids=self._ids.copy(), labels=np.zeros(0, dtype=np.int64),
                                n_segments=0)
        e, std = self.edge_std()
        history = np.minimum(self._age[e[:, 0]], self._age[e[:, 1]])
        known = history >= self.min_history
        rigid = e[known & (std < self.threshold_m)]
        G = coo_matrix((np.ones(len(rigid)), (rigid[:, 0], rigid[:, 1])), shape=(n, n))
        _, comp = connected_components(G, directed=False)
        # A point without any edge old enough to judge joins the neighbour it varies least with.
        judged = np.zeros(n, dtype=bool)
        judged[e[known].ravel()] = True
        for i in np.flatnonzero(~judged).tolist():
            touching = np.flatnonzero((e[:, 0] == i) | (e[:, 1] == i))
            touching = touching[judged[e[touching].sum(axis=1) - i]]
            if touching.size:
                k = touching[np.argmin(std[touching])]
                comp[i] = comp[e[k, 0] + e[k, 1] - i]
        labels = self._match(comp)
        self._labels = labels
        return Segmentation(ids=self._ids.copy(), labels=labels.copy(),
                            n_segments=int(np.unique(labels).size))

    def _match(self, comp: np.ndarray) -> np.ndarray:
        """Give each component the previous label it overlaps most (Hungarian), else a new one."""
        prev = self._labels
        comps = np.unique(comp)
        olds = np.unique(prev[prev >= 0])
        labels = np.full(comp.size, -1, dtype=np.int64)
        assigned: dict[int, int] = {}
        if olds.size:
            overlap = np.array([[np.sum((comp == c) & (prev == o)) for o in olds] for c in comps])
            rows, cols = linear_sum_assignment(overlap, maximize=True)
            for r, c in zip(rows, cols, strict=True):
                if overlap[r, c] > 0:
                    assigned[int(comps[r])] = int(olds[c])
        self._next_label = max(self._next_label, int(olds.max()) + 1 if olds.size else 0)
        for c in comps.tolist():
            if c not in assigned:
                assigned[c] = self._next_label
                self._next_label += 1
            labels[comp == c] = assigned[c]
        return labels

    def structure(self) -> list[tuple[int, int]]:
        """Minimum spanning tree over segment centroids (3D distance).

        Returns:
            Edges (label_a, label_b), label_a < label_b.
        """
        seg = self.segment()
        groups = np.unique(seg.labels)
        if groups.size < 2:
            return []
        centres = np.array([self._X[seg.labels == g].mean(axis=0) for g in groups])
        D = pairwise_distances(centres) + 1e-12
        np.fill_diagonal(D, 0.0)
        tree = minimum_spanning_tree(csr_matrix(D)).tocoo()
        return sorted(
            (min(int(groups[a]), int(groups[b])), max(int(groups[a]), int(groups[b])))
            for a, b in zip(tree.row.tolist(), tree.col.tolist(), strict=True)
        )
