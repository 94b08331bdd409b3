"""A bounded history of feature positions in camera0; which body explains a feature's track."""

from __future__ import annotations

import functools

import numpy as np
from scipy.stats import chi2

from omip_py.compiled import compiled

__all__ = [
    "FeatureHistory", "assign_gate", "information", "track_chi2", "window_chi2", "warm_up",
]

_EYE4 = np.eye(4)


class FeatureHistory:
    """The last ``length`` frames of feature positions and covariances in camera0.

    Held in fixed-capacity slots: a ring of ``length`` frames by one slot per feature seen within
    them, so that a frame is written and a set of tracks gathered without re-indexing; a slot is
    reused once its feature has left every held frame, which keeps the memory bounded by the
    features alive within the window.
    """

    def __init__(self, length: int) -> None:
        self._length = max(1, int(length))
        self._count = 0
        self._frame_of = np.full(self._length, -1, np.int64)
        self._pts = np.full((self._length, 0, 3), np.nan)
        self._covs = np.zeros((self._length, 0, 3, 3))
        self._slot_id = np.zeros(0, np.int64)
        self._written = np.zeros(0, np.int64)
        self._held: list[int] = []

    @property
    def capacity(self) -> int:
        """Slots allocated (it grows only with the features alive within the window)."""
        return int(self._slot_id.size)

    def add(self, frame: int, ids: np.ndarray, points: np.ndarray, covs: np.ndarray) -> None:
        """Record a frame: ids (N,), positions (N, 3) and covariances (N, 3, 3) in camera0."""
        ids = np.asarray(ids, np.int64)
        row = self._count % self._length
        # slots whose feature is in no frame that stays held
        stale = np.flatnonzero((self._written <= self._count - self._length) & (self._slot_id >= 0))
        self._slot_id[stale] = -1
        slots = self._slots(ids)
        new = np.flatnonzero(slots < 0)
        free = np.flatnonzero(self._slot_id < 0)
        if new.size > free.size:
            self._grow(new.size - free.size)
            free = np.flatnonzero(self._slot_id < 0)
        # the new features take the free slots in order
        slots[new] = free[: new.size]
        self._slot_id[slots[new]] = ids[new]
        self._pts[row] = np.nan
        self._covs[row] = np.eye(3)
        self._pts[row, slots] = points
        self._covs[row, slots] = covs
        self._written[slots] = self._count
        self._frame_of[row] = frame
        self._count += 1
        self._held = [int(f) for f in self._frame_of[self._rows()].tolist()]

    def _grow(self, at_least: int) -> None:
        extra = max(at_least, self.capacity, 64)
        self._pts = np.concatenate([self._pts, np.full((self._length, extra, 3), np.nan)], 1)
        eye = np.broadcast_to(np.eye(3), (self._length, extra, 3, 3))
        self._covs = np.concatenate([self._covs, eye], axis=1)
        self._slot_id = np.concatenate([self._slot_id, np.full(extra, -1, np.int64)])
        self._written = np.concatenate([self._written, np.full(extra, -(2**62), np.int64)])

    def _rows(self) -> np.ndarray:
        """Ring rows of the held frames, oldest first."""
        held = np.arange(max(0, self._count - self._length), self._count)
        return held % self._length

    @property
    def frames(self) -> list[int]:
        """Frame indices held, oldest first."""
        return list(self._held)

    def _slots(self, ids: np.ndarray) -> np.ndarray:
        """Slot (M,) of each feature id (M,), -1 for a feature held in no slot."""
        if ids.size == 0 or self._slot_id.size == 0:
            return np.full(ids.size, -1, np.int64)
        order = np.argsort(self._slot_id, kind="stable")
        held = self._slot_id[order]
        pos = np.minimum(np.searchsorted(held, ids), held.size - 1)
        return np.where(held[pos] == ids, order[pos], -1)

    def tracks(
        self, ids: np.ndarray, frames: list[int] | None = None, last: int | None = None
    ) -> tuple[list[int], np.ndarray, np.ndarray]:
        """Positions of the given features over the held frames.

        Args:
            ids: feature ids (M,).
            frames: restrict to these frame indices (default: all held).
            last: restrict to the last ``last`` frames held (after ``frames``).

        Returns:
            frame indices (W,), positions (W, M, 3) (NaN where a feature was not seen) and
            covariances (W, M, 3, 3).
        """
        ids = np.asarray(ids, dtype=np.int64)
        rows = self._rows()
        if frames is not None:
            wanted = set(frames)
            rows = rows[[int(f) in wanted for f in self._frame_of[rows].tolist()]]
        if last is not None:
            rows = rows[max(rows.size - last, 0):]
        slots = self._slots(ids)
        known = slots >= 0
        if frames is None and last is None:
            frames_held = list(self._held)
        else:
            frames_held = [int(f) for f in self._frame_of[rows].tolist()]
        if known.all():
            # every feature has a slot (the usual case): one gather each, no fill beforehand
            # the held rows first (contiguous slabs), then the slots: several times cheaper than
            # one open-mesh gather
            return (frames_held, self._pts.take(rows, axis=0).take(slots, axis=1),
                    self._covs.take(rows, axis=0).take(slots, axis=1))
        pts = np.full((rows.size, ids.size, 3), np.nan)
        covs = np.tile(np.eye(3), (rows.size, ids.size, 1, 1))
        if known.any() and rows.size:
            grid = np.ix_(rows, slots[known])
            pts[:, known] = self._pts[grid]
            covs[:, known] = self._covs[grid]
        return frames_held, pts, covs


def trailing_runs(present: np.ndarray) -> np.ndarray:
    """Consecutive frames (M,) up to the last in which each feature was seen (present (W, M))."""
    return np.argmin(np.vstack([present[::-1], np.zeros((1, present.shape[1]), bool)]), axis=0)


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


def information(covs: np.ndarray, model_std_m: float) -> np.ndarray:
    """Information matrices (..., 3, 3) of positions with covariances ``covs`` (..., 3, 3) and a
    model error ``model_std_m`` added to each: the inverses that ``window_chi2`` weighs with.

    The 3 x 3 inverse in closed form (cofactors over the determinant), in one compiled pass: a
    stack of thousands of them costs a fraction of a millisecond, where a LAPACK call per matrix
    costs tens.
    """
    S = np.ascontiguousarray(covs, dtype=float)
    out = np.empty(S.shape)
    _inverse3(S.reshape(-1, 3, 3), model_std_m**2, out.reshape(-1, 3, 3))
    return out


@compiled()
def _inverse3(covs: np.ndarray, model_var: float, out: np.ndarray) -> None:
    """out[n] = (covs[n] + model_var I)^-1 by cofactors."""
    for n in range(covs.shape[0]):
        S = covs[n]
        a, b, c = S[0, 0] + model_var, S[0, 1] + 0.0, S[0, 2] + 0.0
        d, e, f = S[1, 0] + 0.0, S[1, 1] + model_var, S[1, 2] + 0.0
        g, h, i = S[2, 0] + 0.0, S[2, 1] + 0.0, S[2, 2] + model_var
        c00, c01, c02 = e * i - f * h, c * h - b * i, b * f - c * e
        c10, c11, c12 = f * g - d * i, a * i - c * g, c * d - a * f
        c20, c21, c22 = d * h - e * g, b * g - a * h, a * e - b * d
        det = a * c00 + b * c10 + c * c20
        o = out[n]
        o[0, 0], o[0, 1], o[0, 2] = c00 / det, c01 / det, c02 / det
        o[1, 0], o[1, 1], o[1, 2] = c10 / det, c11 / det, c12 / det
        o[2, 0], o[2, 1], o[2, 2] = c20 / det, c21 / det, c22 / det


def window_chi2(
    poses: np.ndarray, points: np.ndarray, info: np.ndarray, lengths: np.ndarray
) -> np.ndarray:
    """``track_chi2`` of every track over its own window, the last ``lengths[m]`` frames, in one
    pass.

    With q_w the track mapped into the body frame and A_w = R_w^T S_w^-1 R_w, the chi-square of a
    window is sum (q_w - mean q)^T A_w (q_w - mean q); its three sums (of A_w, A_w q_w and
    q_w^T A_w q_w) and the sum of q_w are accumulated over each track's own window, from the last
    frame back (one compiled pass over the tracks). The body coordinates are taken relative to
    the last frame's, which keeps the expanded sum free of cancellation.

    Args:
        poses: the body's T_c0_b (W, 4, 4) over the longest window.
        points: tracks (W, M, 3) in camera0, no NaN within each track's window.
        info: their information matrices (W, M, 3, 3) (``information``).
        lengths: window (M,) of each track, 1 <= lengths <= W.

    Returns:
        chi-square (M,) with 3(L-1) degrees of freedom for a feature of that body.
    """
    poses = np.ascontiguousarray(poses, dtype=float)
    static = bool(np.array_equal(poses, np.broadcast_to(_EYE4, poses.shape)))
    out = np.empty(points.shape[1])
    _window_chi2(
        np.ascontiguousarray(poses[:, :3, :3]),
        np.ascontiguousarray(poses[:, :3, 3]),
        static,
        np.ascontiguousarray(points, dtype=float),
        np.ascontiguousarray(info, dtype=float),
        np.ascontiguousarray(lengths, dtype=np.int64),
        out,
    )
    return out


@compiled()
def _window_chi2(
    R: np.ndarray, t: np.ndarray, static: bool, points: np.ndarray, info: np.ndarray,
    lengths: np.ndarray, out: np.ndarray,
) -> None:
    """``window_chi2`` into ``out`` (M,); ``static``: every pose is the identity (the body frame
    is camera0)."""
    W, M = points.shape[0], points.shape[1]
    q = np.empty(3)
    last = np.empty(3)
    d = np.empty(3)
    A = np.empty((3, 3))
    B = np.empty((3, 3))
    Aq = np.empty(3)
    sq = np.empty(3)
    sA = np.empty((3, 3))
    sAq = np.empty(3)
    for m in range(M):
        n = lengths[m]
        sq[:] = 0.0
        sA[:, :] = 0.0
        sAq[:] = 0.0
        sqAq = 0.0
        for k in range(n):
            w = W - 1 - k
            # the body coordinates R^T (p - t), relative to the last frame's
            for i in range(3):
                d[i] = points[w, m, i] - t[w, i] if not static else points[w, m, i]
            for i in range(3):
                q[i] = d[i] if static else d[0] * R[w, 0, i] + d[1] * R[w, 1, i] + d[2] * R[w, 2, i]
            if k == 0:
                last[:] = q
            for i in range(3):
                q[i] -= last[i]
            if static:
                A[:, :] = info[w, m]
            else:
                for i in range(3):
                    for j in range(3):
                        B[i, j] = (info[w, m, i, 0] * R[w, 0, j] + info[w, m, i, 1] * R[w, 1, j]
                                   + info[w, m, i, 2] * R[w, 2, j])
                for i in range(3):
                    for j in range(3):
                        A[i, j] = R[w, 0, i] * B[0, j] + R[w, 1, i] * B[1, j] + R[w, 2, i] * B[2, j]
            qAq = 0.0
            for i in range(3):
                Aq[i] = A[i, 0] * q[0] + A[i, 1] * q[1] + A[i, 2] * q[2]
                qAq += q[i] * Aq[i]
            for i in range(3):
                sq[i] += q[i]
                sAq[i] += Aq[i]
                for j in range(3):
                    sA[i, j] += A[i, j]
            sqAq += qAq
        chi = sqAq
        for i in range(3):
            mi = sq[i] / n
            chi -= 2.0 * mi * sAq[i]
            for j in range(3):
                chi += mi * sA[i, j] * (sq[j] / n)
        out[m] = chi


def warm_up() -> None:
    """Load (or compile) the compiled passes now rather than on the first reviews."""
    pts = np.zeros((2, 1, 3))
    info = information(np.tile(np.eye(3), (2, 1, 1, 1)), 1e-3)
    poses = np.tile(np.eye(4), (2, 1, 1))
    window_chi2(poses, pts, info, np.array([2]))
    poses[0, :3, 3] = 1.0
    window_chi2(poses, pts, info, np.array([2]))
