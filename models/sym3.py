"""The largest eigenvalue of each of a stack of symmetric 3x3 matrices (feature covariances).

Level 2 takes a feature's largest standard deviation as its noise scale, for a few hundred
features a frame. ``np.linalg.eigvalsh`` calls LAPACK once a matrix (about a microsecond each);
cyclic Jacobi rotations in one compiled pass give the same eigenvalue, to within a few units in
the last place, in a tenth of that.
"""

from __future__ import annotations

import numpy as np

from omip_py.compiled import compiled

__all__ = ["largest_eigenvalues", "warm_up"]

_SWEEPS = 30
"""Jacobi sweeps at most (a 3x3 matrix converges in four or five)."""


def largest_eigenvalues(S: np.ndarray) -> np.ndarray:
    """``np.linalg.eigvalsh(S)[:, -1]``: the largest eigenvalue (N,) of each symmetric S (N, 3, 3)
    (the lower triangle is read, as eigvalsh's default)."""
    S = np.ascontiguousarray(S, dtype=np.float64)
    if S.ndim != 3 or S.shape[1:] != (3, 3):
        raise ValueError(f"expected (N, 3, 3) matrices, got {S.shape}")
    out = np.empty(S.shape[0])
    _largest(S, out)
    return out


@compiled()
def _rotate(
    app: float, aqq: float, apq: float, g: float, h: float
) -> tuple[float, float, float, float]:
    """One Jacobi rotation zeroing ``apq``: the new diagonal entries ``app``, ``aqq`` and the
    rotated pair (g, h) = (a_pr, a_qr) of the third row r."""
    theta = (aqq - app) / (2.0 * apq)
    t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0)) if abs(theta) < 1e150 \
        else 0.5 / abs(theta)
    t = -t if theta < 0.0 else t
    c = 1.0 / np.sqrt(t * t + 1.0)
    s = t * c
    return app - t * apq, aqq + t * apq, c * g - s * h, s * g + c * h


@compiled()
def _largest(S: np.ndarray, out: np.ndarray) -> None:
    """``largest_eigenvalues`` into ``out`` (N,) by cyclic Jacobi rotations (Golub and Van Loan,
    section 8.5), until the off-diagonal part is below round-off of the diagonal."""
    eps = 2.220446049250313e-16
    for n in range(S.shape[0]):
        # the lower triangle: a[i][j] = S[max(i, j), min(i, j)]
        a00, a11, a22 = S[n, 0, 0], S[n, 1, 1], S[n, 2, 2]
        a01, a02, a12 = S[n, 1, 0], S[n, 2, 0], S[n, 2, 1]
        for _ in range(_SWEEPS):
            off = a01 * a01 + a02 * a02 + a12 * a12
            diag = a00 * a00 + a11 * a11 + a22 * a22
            if not off > eps * eps * diag:
                break
            # the rotations (p, q) = (0, 1), (0, 2), (1, 2); the other two entries of row r
            if a01 != 0.0:
                a00, a11, a02, a12 = _rotate(a00, a11, a01, a02, a12)
                a01 = 0.0
            if a02 != 0.0:
                a00, a22, a01, a12 = _rotate(a00, a22, a02, a01, a12)
                a02 = 0.0
            if a12 != 0.0:
                a11, a22, a01, a02 = _rotate(a11, a22, a12, a01, a02)
                a12 = 0.0
        out[n] = max(a00, a11, a22)


def warm_up() -> None:
    """Load (or compile) the compiled pass now rather than on the first frame."""
    largest_eigenvalues(np.eye(3)[None])
