"""SE(3) helpers: the one pose convention of omip-py, on top of gtsam.

Conventions (the whole code base follows them):

- A pose ``T_a_b`` is a 4x4 homogeneous matrix, the pose of frame b in frame a: it maps
  b-coordinates to a-coordinates, ``p_a = T_a_b @ p_b``.
- Tangent vectors follow gtsam: ``xi = [omega; v]`` (rotation first), shape ``(6,)``.
- Perturbations are on the right: ``T (+) delta = T @ Exp(delta)``, so a pose covariance ``(6, 6)``
  lives in the body frame b of ``T_a_b``. ``adjoint(T)`` moves a tangent vector from the body frame
  to the frame a: ``T @ Exp(xi) = Exp(Ad_T xi) @ T``.
- The relative motion of a child c in its parent p since t0, in the parent's frame, is
  ``D_t = T_p_c(t) @ inv(T_p_c(t0))``.

Every function takes and returns numpy arrays; gtsam is used for the exact Exp/Log/adjoint maps.
"""

from __future__ import annotations

import gtsam
import numpy as np

from omip_py.compiled import compiled

__all__ = [
    "exp",
    "log",
    "adjoint",
    "inverse",
    "hat3",
    "make_pose",
    "rotation_angle",
    "relative_pose",
    "relative_pose_covariance",
    "transform_points",
    "pose_error",
    "right_jacobian",
    "warm_up",
]


_EYE4 = np.eye(4)
_EYE4.flags.writeable = False


def hat3(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix of a 3-vector: ``hat3(a) @ b == cross(a, b)``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def exp(xi: np.ndarray) -> np.ndarray:
    """Exponential map of a twist ``[omega; v]`` (6,) to a 4x4 pose."""
    return gtsam.Pose3.Expmap(np.asarray(xi, dtype=float)).matrix()


def log(T: np.ndarray) -> np.ndarray:
    """Logarithm of a 4x4 pose to a twist ``[omega; v]`` (6,)."""
    return gtsam.Pose3.Logmap(gtsam.Pose3(_orthonormal(T)))


def adjoint(T: np.ndarray) -> np.ndarray:
    """Adjoint (6, 6) of a 4x4 pose, for ``[omega; v]`` twists: ``T Exp(x) T^-1 = Exp(Ad x)``.

    In closed form, ``[[R, 0], [hat(t) R, R]]`` (gtsam's ``AdjointMap``), the rotation
    re-orthonormalised first."""
    T = _orthonormal(T)
    R = T[:3, :3]
    out = np.zeros((6, 6))
    out[:3, :3] = R
    out[3:, 3:] = R
    out[3:, :3] = hat3(T[:3, 3]) @ R
    return out


def inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform, computed in closed form."""
    R = T[:3, :3]
    out = _EYE4.copy()
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def make_pose(R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """4x4 pose from a rotation (3, 3) and a translation (3,); identity parts where omitted."""
    T = _EYE4.copy()
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def rotation_angle(T_or_R: np.ndarray) -> float:
    """Rotation angle (rad, in [0, pi]) of a pose or a rotation matrix."""
    R = T_or_R[:3, :3]
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(min(max(c, -1.0), 1.0)))  # np.clip's value, a NaN kept


def transform_points(T_a_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Map points (N, 3) from frame b to frame a."""
    p_b = np.asarray(p_b, dtype=float)
    return p_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation (rad) error between two poses of the same frame."""
    dT = inverse(T_true) @ T_est
    return float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])), rotation_angle(dT)


def right_jacobian(xi: np.ndarray) -> np.ndarray:
    """Right Jacobian (6, 6) of Exp at xi: ``Exp(xi + d) ~= Exp(xi) Exp(Jr d)``."""
    H = np.zeros((6, 6), order="F")
    gtsam.Pose3.Expmap(np.asarray(xi, dtype=float), H)
    return np.array(H)


def relative_pose(T_w_p: np.ndarray, T_w_c: np.ndarray) -> np.ndarray:
    """Pose of c in p from two poses in a common frame w: ``T_p_c = T_w_p^-1 T_w_c``."""
    return inverse(T_w_p) @ T_w_c


def relative_pose_covariance(
    T_w_p: np.ndarray, cov_p: np.ndarray, T_w_c: np.ndarray, cov_c: np.ndarray
) -> np.ndarray:
    """Covariance (6, 6) of ``T_p_c = T_w_p^-1 T_w_c`` in the frame c, the two poses independent.

    With right perturbations ``T_w_p Exp(dp)`` and ``T_w_c Exp(dc)``:
    ``T_p_c Exp(d) = Exp(-dp) T_p_c Exp(dc)`` so ``d = dc - Ad(T_c_p) dp``.
    """
    Ad = adjoint(inverse(relative_pose(T_w_p, T_w_c)))
    return cov_c + Ad @ cov_p @ Ad.T


_ORTHONORMAL_TOL = 1e-12
"""Largest deviation of R^T R from the identity taken as orthonormal."""


def _orthonormal(T: np.ndarray) -> np.ndarray:
    """Re-orthonormalise the rotation of a pose so gtsam accepts it (guards round-off drift)."""
    T = np.asarray(T, dtype=float)
    R = T[:3, :3]
    # most poses are orthonormal to round-off already: the SVD only where they have drifted
    if _is_rotation(R, _ORTHONORMAL_TOL):
        return T
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = T[:3, 3]
    return out


@compiled()
def _is_rotation(R: np.ndarray, tol: float) -> bool:
    """Whether R (3, 3) is orthonormal (every entry of R^T R within ``tol`` of the identity's)
    and proper (positive determinant)."""
    for i in range(3):
        for j in range(3):
            d = R[0, i] * R[0, j] + R[1, i] * R[1, j] + R[2, i] * R[2, j]
            if i == j:
                d -= 1.0
            if not abs(d) < tol:
                return False
    det = (R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1])
           - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
           + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0]))
    return det > 0


def warm_up() -> None:
    """Load (or compile) the compiled check now rather than on the first pose."""
    _orthonormal(np.eye(4))
