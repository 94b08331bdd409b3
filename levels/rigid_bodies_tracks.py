"""A bounded history of feature positions in camera0; which body explains a feature's track."""

from __future__ import annotations

import functools
from collections import deque

import numpy as np
from scipy.stats import chi2

__all__ = ["FeatureHistory", "track_chi2", "assign_gate"]


class FeatureHistory:
    """The last ``length`` frames of feature positions and covariances in camera0."""

    def __init__(self, length: int) -> None:
        self._frames: deque[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=length)

    def add(self, frame: int, ids: np.ndarray, points: np.ndarray, covs: np.ndarray) -> None:
        """Record a frame: ids (N,), positions (N, 3) and covariances (N, 3, 3) in camera0."""
        order = np.argsort(ids)
        self._frames.append((frame, ids[order], points[order], covs[order]))

    @property
    def frames(self) -> list[int]:
        """Frame indices held, oldest first."""
        return [f[0] for f in self._frames]

    def tracks(
        self, ids: np.ndarray, frames: list[int] | None = None
    ) -> tuple[list[int], np.ndarray, np.ndarray]:
        """Positions of the given features over the held frames.

        Args:
            ids: feature ids (M,).
            frames: restrict to these frame indices (default: all held).

        Returns:
            frame indices (W,), positions (W, M, 3) (NaN where a feature was not seen) and
            covariances (W, M, 3, 3).
        """
        ids = np.asarray(ids, dtype=np.int64)
        sel = [f for f in self._frames if frames is None or f[0] in frames]
        pts = np.full((len(sel), len(ids), 3), np.nan)
        covs = np.tile(np.eye(3), (len(sel), len(ids), 1, 1))
        for w, (_, fid, fp, fc) in enumerate(sel):
            if len(fid) == 0:
                continue
            j = np.clip(np.searchsorted(fid, ids), 0, len(fid) - 1)
            hit = fid[j] == ids
            pts[w, hit] = fp[j[hit]]
            covs[w, hit] = fc[j[hit]]
        return [f[0] for f in sel], pts, covs


@functools.lru_cache(maxsize=256)
def assign_gate(window: int, confidence: float) -> float:
    """Chi-square gate of a track of ``window`` frames explained by a rigid body (3(W-1) dof)."""
    return float(chi2.ppf(confidence, 3 * (window - 1)))


def track_chi2(
    poses: np.ndarray, points: np.ndarray, covs: np.ndarray, model_std_m: float
) -> np.ndarray:
    """How well a body's motion explains feature tracks.

    Each track is mapped into the body frame with the body's poses; a feature of the body keeps
    the same body coordinates, so the spread of those coordinates (Mahalanobis, mapped back to
    camera0) measures the misfit.

    Args:
        poses: the body's T_c0_b (W, 4, 4) over the window.
        points: tracks (W, M, 3) in camera0, no NaN.
        covs: their covariances (W, M, 3, 3).
        model_std_m: model error added to every covariance.

    Returns:
        chi-square (M,) with 3(W-1) degrees of freedom for a feature of that body.
    """
    R = poses[:, :3, :3]
    t = poses[:, :3, 3]
    q = np.einsum("wji,wmj->wmi", R, points - t[:, None, :])
    q_mean = q.mean(axis=0)
    pred = np.einsum("wij,mj->wmi", R, q_mean) + t[:, None, :]
    e = points - pred
    S = covs + np.eye(3) * model_std_m**2
    return np.einsum("wmi,wmi->m", e, np.linalg.solve(S, e[..., None])[..., 0])
