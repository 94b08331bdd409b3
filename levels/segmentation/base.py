"""The interface every online segmenter of 3D point tracks implements (AVPED and the baselines)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["Segmentation", "Segmenter", "checked_points"]


@dataclass(frozen=True)
class Segmentation:
    """Labels of the points alive at the last update.

    Attributes:
        ids: point ids (N,) int64, in the order of the last ``update``.
        labels: segment label per point (N,) int64; -1 for a point not (yet) assigned.
        n_segments: number of distinct labels >= 0.
    """

    ids: np.ndarray
    labels: np.ndarray
    n_segments: int

    def label_of(self) -> dict[int, int]:
        """Mapping point id -> label."""
        return dict(zip(self.ids.tolist(), self.labels.tolist(), strict=True))


class Segmenter(Protocol):
    """An online segmenter: fed every frame, asked for a segmentation on demand.

    ``update`` must be cheap enough to run every frame; ``segment`` may be expensive and is called
    every few frames. Labels must stay stable between calls: a part keeps its label.
    """

    def update(self, ids: np.ndarray, points: np.ndarray) -> None:
        """Fold in one frame: ids (N,) int64 of the points seen, their 3D positions (N, 3) in any
        frame that is rigid over time for the static scene or not (pairwise distances are used)."""
        ...

    def segment(self) -> Segmentation:
        """Segment the points of the last update."""
        ...

    def structure(self) -> list[tuple[int, int]]:
        """Kinematic structure: edges (label_a, label_b) of the spanning tree over segments."""
        ...


def checked_points(ids: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ids (N,) int64 and positions (N, 3) float64 of one ``update``, validated.

    Raises:
        ValueError: shapes do not match, ids repeat, or positions are not finite.
    """
    ids = np.asarray(ids, dtype=np.int64).ravel()
    X = np.asarray(points, dtype=np.float64)
    if X.shape != (ids.size, 3):
        raise ValueError(f"points must have shape ({ids.size}, 3), got {X.shape}")
    if np.unique(ids).size != ids.size:
        raise ValueError("ids must be unique within a frame")
    if not np.all(np.isfinite(X)):
        raise ValueError("points must be finite (drop invalid depths before update)")
    return ids, X
