"""Joint models: the relative motion each joint type allows, with Jacobians and parameter counts.

A joint between a parent p and a child c constrains the relative motion since a reference time,
``D = T_p_c(t) @ inv(T_p_c(t_ref))`` (parent coordinates), to a one-parameter family:

- rigid: ``D = I``;
- prismatic, unit axis ``a``, displacement ``q``: ``D = Exp([0; q a])``;
- revolute, unit axis ``a`` through the point ``p``, angle ``theta``:
  ``D = Exp(theta [a; p x a])`` (a zero-pitch screw; ``-a x p == p x a``);
- disconnected: any D (a free motion).

Axes are kept as a unit vector plus a 2-D tangent perturbation ``delta`` in the basis
``B = tangent_basis(a)`` (``a' = normalise(a + B delta)``); a revolute axis point is kept as a point
plus a 2-D perturbation ``eta`` in the plane orthogonal to the axis (``p' = p + B eta``), since the
point's position along its own axis is not observable.

Measurements come in two kinds: a full relative pose ``T_p_c(t) = D T_p_c(t_ref)`` (6-DoF tracks
and bodies), whose residual is taken in the right-perturbation frame, and a position (3-DoF
tracks), the image ``D x_ref`` of the tracked point's reference position, whose residual is the
difference of the positions. Both take a twist ``xi`` and its Jacobian ``Xi = d xi / d state``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.stats import chi2

from omip_py.models import se3

__all__ = [
    "JointGeometry",
    "RIGID",
    "PRISMATIC",
    "REVOLUTE",
    "DISCONNECTED",
    "cross",
    "tangent_basis",
    "transport_basis",
    "perturb_axis",
    "prismatic_twist",
    "prismatic_twist_jacobian",
    "revolute_twist",
    "revolute_twist_jacobian",
    "pose_residual",
    "position_residual",
    "path_spikes",
    "fit_line",
    "fit_circle",
    "circle_gain",
    "chi2_threshold",
    "nearest_point_on_line",
]


@dataclass(frozen=True)
class JointGeometry:
    """What a joint type is, for model selection.

    Attributes:
        name: one of ``omip_py.estimator.JOINT_TYPES``.
        n_params: number of static geometric parameters (axis 2, axis point 2); the Occam
            penalty of model selection is proportional to it.
        n_dof: degrees of freedom of the relative motion it allows (0, 1, 1, 6).
    """

    name: str
    n_params: int
    n_dof: int


RIGID = JointGeometry("rigid", 0, 0)
PRISMATIC = JointGeometry("prismatic", 2, 1)
REVOLUTE = JointGeometry("revolute", 4, 1)
DISCONNECTED = JointGeometry("disconnected", 0, 6)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (numpy's general ``cross`` is slow for one pair)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def tangent_basis(a: np.ndarray) -> np.ndarray:
    """An orthonormal basis (3, 2) of the plane orthogonal to the unit vector ``a`` (3,)."""
    a = np.asarray(a, dtype=float)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = cross(a, helper)
    b1 /= np.linalg.norm(b1)
    b2 = cross(a, b1)
    return np.stack([b1, b2], axis=1)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking the unit vector a to the unit vector b."""
    v = cross(a, b)
    s = np.linalg.norm(v)
    c = float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # Antiparallel: half a turn about any orthogonal axis.
        u = tangent_basis(a)[:, 0]
        return 2.0 * np.outer(u, u) - np.eye(3)
    K = se3.hat3(v / s)
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def transport_basis(B: np.ndarray, a_old: np.ndarray, a_new: np.ndarray) -> np.ndarray:
    """Carry a tangent basis (3, 2) of ``a_old`` to ``a_new`` by the smallest rotation.

    Keeping the basis continuous keeps the filter's axis covariance meaningful across updates.
    """
    return _rotation_between(a_old, a_new) @ B


def perturb_axis(a: np.ndarray, B: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """The unit axis ``normalise(a + B delta)`` (3,)."""
    v = a + B @ delta
    return v / np.linalg.norm(v)


def prismatic_twist(a: np.ndarray, q: float) -> np.ndarray:
    """Twist (6,) of a prismatic displacement q along the unit axis a."""
    return np.concatenate([np.zeros(3), q * a])


def prismatic_twist_jacobian(a: np.ndarray, B: np.ndarray, q: float) -> np.ndarray:
    """Jacobian (6, 3) of the prismatic twist with respect to (delta (2), q)."""
    J = np.zeros((6, 3))
    J[3:, :2] = q * B
    J[3:, 2] = a
    return J


def revolute_twist(a: np.ndarray, p: np.ndarray, theta: float) -> np.ndarray:
    """Twist (6,) of a rotation by theta about the unit axis a through the point p."""
    return theta * np.concatenate([a, cross(p, a)])


def revolute_twist_jacobian(
    a: np.ndarray, B: np.ndarray, p: np.ndarray, theta: float
) -> np.ndarray:
    """Jacobian (6, 5) of the revolute twist with respect to (delta (2), eta (2), theta).

    ``d(p x a) = dp x a + p x da``; the axis moves by ``B delta`` and the point by ``B eta``.
    """
    J = np.zeros((6, 5))
    J[:3, :2] = theta * B
    J[3:, :2] = theta * (se3.hat3(p) @ B)
    J[3:, 2:4] = -theta * (se3.hat3(a) @ B)
    J[:3, 4] = a
    J[3:, 4] = cross(p, a)
    return J


def pose_residual(
    xi: np.ndarray, Xi: np.ndarray, T_ref: np.ndarray, T_meas: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Residual of a measured relative pose against the model ``Exp(xi) T_ref``, and its Jacobian.

    The reference is uncertain too (a pose track's first pose is a measurement): its right
    perturbation ``T_ref Exp(d_ref)`` is part of the state, after the model's own states.

    Args:
        xi: model twist (6,).
        Xi: its Jacobian (6, n) with respect to the model's states.
        T_ref: reference relative pose ``T_p_c(t_ref)`` (4, 4).
        T_meas: measured relative pose ``T_p_c(t)`` (4, 4).

    Returns:
        ``y = Log((Exp(xi) T_ref)^-1 T_meas)`` (6,) and ``H`` (6, n + 6) with
        ``y ~= H dx + noise`` for a state error dx (the residual's own left Jacobian is taken as
        the identity: y is small when the model fits).
    """
    T_pred = se3.exp(xi) @ T_ref
    y = se3.log(se3.inverse(T_pred) @ T_meas)
    # Exp(xi + d) T_ref = Exp(xi) T_ref Exp(Ad(T_ref^-1) Jr(xi) d).
    H_model = se3.adjoint(se3.inverse(T_ref)) @ se3.right_jacobian(xi) @ Xi
    return y, np.hstack([H_model, np.eye(6)])


def position_residual(
    xi: np.ndarray, Xi: np.ndarray, x_ref: np.ndarray, x_meas: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Residual of a measured position against the model's image ``Exp(xi) x_ref``.

    Args:
        xi: model twist (6,); Xi: its Jacobian (6, n).
        x_ref: the tracked point's reference position (3,), itself uncertain (a state).
        x_meas: measured position (3,).

    Returns:
        ``y = x_meas - Exp(xi) x_ref`` (3,) and ``H`` (3, n + 3), the Jacobian of the prediction
        with respect to the model's states and the reference position.
    """
    D = se3.exp(xi)
    R = D[:3, :3]
    y = x_meas - (R @ x_ref + D[:3, 3])
    # Exp(xi + d) x = D Exp(Jr d) x ~= D (x + w x x + v) for [w; v] = Jr d.
    G = np.hstack([-se3.hat3(x_ref), np.eye(3)])
    return y, np.hstack([R @ G @ se3.right_jacobian(xi) @ Xi, R])


def _trimmed(points: np.ndarray, residuals: np.ndarray) -> np.ndarray:
    """The points whose residual is within 3 robust sigmas (all when that leaves too few)."""
    scale = 1.4826 * float(np.median(residuals)) + 1e-9
    keep = residuals < 3.0 * scale
    return points[keep] if keep.sum() >= max(3, len(points) // 2) else points


def path_spikes(points: np.ndarray) -> np.ndarray:
    """Which points (N, 3) of a sampled path are isolated spikes (N,) bool.

    A point is compared with the coordinate-wise median of the five samples around it: along a
    path that moves monotonically in a coordinate the median is the point itself, whatever the
    speed or the sampling, so only a sample that leaves the path for one or two samples (a gross
    outlier) stands out (the first and the last point are never spikes). Spikes are residuals
    beyond three robust sigmas of the residuals and beyond 5 mm (about the residual of a turning
    point); at most a quarter of the points.

    Least-squares fits of a short path are otherwise led by one gross pose: a 12 cm outlier
    among the first 5 cm of a slide turns the line's direction towards itself.
    """
    n = len(points)
    if n < 5:
        return np.zeros(n, bool)
    pad = np.concatenate([points[:1], points[:1], points, points[-1:], points[-1:]])
    windows = np.stack([pad[k : k + n] for k in range(5)])
    # The end points are repeated, so the two points at each end are judged on half a window:
    # the first and the last are never spikes (the first is the reference of every track, the
    # last is judged by the filters' gates as it comes).
    med = np.median(windows, axis=0)
    r = np.linalg.norm(points - med, axis=1)
    threshold = max(3.0 * 1.4826 * float(np.median(r)), _SPIKE_FLOOR_M)
    spikes = r > threshold
    if spikes.sum() > n // 4:
        spikes = r > np.sort(r)[-(n // 4) - 1]
    return spikes


_SPIKE_FLOOR_M = 0.005


def _unspiked(points: np.ndarray) -> np.ndarray:
    return points[~path_spikes(points)]


def fit_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares line through points (N, 3) without the path's spikes (``path_spikes``),
    refitted once without outlying points.

    Returns:
        (unit direction (3,) pointing from the first point towards the last, centroid (3,),
        RMS distance of the kept points from the line in metres).
    """
    clean = _unspiked(points)
    _, _, d = _line(clean)
    a, c, d_kept = _line(_trimmed(clean, d))
    if np.dot(points[-1] - points[0], a) < 0:
        a = -a
    return a, c, float(np.sqrt(np.mean(d_kept**2)))


def _line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c = points.mean(axis=0)
    _, _, Vt = np.linalg.svd(points - c, full_matrices=False)
    a = Vt[0]
    return a, c, _line_distances(points, a, c)


def _line_distances(points: np.ndarray, a: np.ndarray, c: np.ndarray) -> np.ndarray:
    X = points - c
    return np.linalg.norm(X - np.outer(X @ a, a), axis=1)


def fit_circle(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, float]:
    """Least-squares circle arc through points (N, 3), N >= 3, without the path's spikes
    (``path_spikes``), refitted once without outliers.

    The plane comes from an SVD, the circle in it from a Kasa fit.

    Returns:
        (unit normal (3,) oriented so that the arc turns positively about it from the first
        point to the last, centre (3,), radius (m), angles (N,) of all the points about the
        normal measured from the first point, unwrapped, and the RMS distance of the kept points
        from the circle (m)).
    """
    clean = _unspiked(points)
    fit = _circle(clean, points)
    d = _circle_distances(clean, *fit[:3])
    kept = _trimmed(clean, d)
    fit = _circle(kept, points)
    n, centre, r, ang = fit
    dk = _circle_distances(kept, n, centre, r)
    return n, centre, r, ang, float(np.sqrt(np.mean(dk**2)))


def _circle(
    points: np.ndarray, all_points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """(normal, centre, radius, angles of all_points) of a circle fitted to points."""
    m = points.mean(axis=0)
    X = points - m
    _, _, Vt = np.linalg.svd(X, full_matrices=False)
    e1, e2 = Vt[0], Vt[1]
    n = cross(e1, e2)  # right-handed, so angles in (e1, e2) turn positively about n
    u, v = X @ e1, X @ e2
    A = np.stack([2.0 * u, 2.0 * v, np.ones_like(u)], axis=1)
    sol, *_ = np.linalg.lstsq(A, u**2 + v**2, rcond=None)
    cu, cv, k = sol
    r = float(np.sqrt(max(k + cu**2 + cv**2, 1e-12)))
    # The algebraic (Kasa) fit shrinks short noisy arcs; a few Gauss-Newton steps on the
    # geometric distances remove that bias.
    for _ in range(5):
        du, dv = u - cu, v - cv
        rho = np.hypot(du, dv) + 1e-12
        J = np.stack([-du / rho, -dv / rho, -np.ones_like(u)], axis=1)
        step, *_ = np.linalg.lstsq(J, -(rho - r), rcond=None)
        cu, cv, r = cu + step[0], cv + step[1], abs(r + step[2])
    centre = m + cu * e1 + cv * e2
    Y = all_points - m
    ang = np.unwrap(np.arctan2(Y @ e2 - cv, Y @ e1 - cu))
    ang = ang - ang[0]
    if ang[-1] < 0:
        n, ang = -n, -ang
    return n, centre, r, ang


def _circle_distances(
    points: np.ndarray, n: np.ndarray, centre: np.ndarray, r: float
) -> np.ndarray:
    X = points - centre
    h = X @ n
    radial = np.linalg.norm(X - np.outer(h, n), axis=1)
    return np.sqrt((radial - r) ** 2 + h**2)


def circle_gain(
    points: np.ndarray, variance: float
) -> tuple[float, tuple[np.ndarray, np.ndarray, float, np.ndarray, float]]:
    """How much better a circle fits points (N, 3) than a line, in units of a per-axis noise
    ``variance`` (m^2): ``N (line_rms^2 - circle_rms^2) / variance``, with the circle's fit
    (``fit_circle``). Significant past ``chi2_threshold(sigmas, 2)``."""
    _, _, line_rms = fit_line(points)
    fit = fit_circle(points)
    return len(points) * (line_rms**2 - fit[4] ** 2) / variance, fit


@lru_cache(maxsize=64)
def chi2_threshold(sigmas: float, dof: int) -> float:
    """The chi-square value with ``dof`` degrees of freedom that is exceeded as rarely as a normal
    deviate exceeds ``sigmas`` (two-sided): a test at the confidence of ``sigmas`` sigmas on a
    statistic of ``dof`` dimensions.

    Comparing a norm of several dimensions with ``sigmas`` per-dimension sigmas, or a likelihood
    gain of several parameters with ``sigmas^2``, fails far more often than intended: a circle's
    gain over a line on a straight path (two parameters, the curvature and its plane) passes
    ``2^2 = 4`` in 13.5 % of paths in theory, the chi-square threshold at 2 sigmas (6.18) in
    4.6 % (measured on 2,000 straight paths of 20-60 points: 8.4 % and 2.8 %, the fits' trimming
    of outlying points taking some of the gain).
    """
    return float(chi2.isf(math.erfc(sigmas / math.sqrt(2.0)), dof))


def nearest_point_on_line(p: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The point (3,) of the line through p with unit direction a nearest to x (3,)."""
    return p + np.dot(x - p, a) * a
