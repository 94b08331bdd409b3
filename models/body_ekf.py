"""EKF of one rigid body over SE(3): pose and twist, with the error state in the tangent space.

State (12-D, seed 003): a nominal pose ``T = T_c0_b`` (4, 4) and twist ``xi = [omega; v]`` (6,) in
the body frame, with a 12-D error state ``[delta_pose; delta_twist]`` whose covariance ``cov``
(12, 12) is kept in the body frame (right perturbations, ``omip_py.models.se3``):
``T_true = T @ Exp(delta_pose)``, ``xi_true = xi + delta_twist``.

Motion hypotheses (each returns a predicted ``BodyEstimate``):

- constant velocity: ``T' = T Exp(xi dt)``, ``xi' = xi``; the error propagates with
  ``F = [[Ad(Exp(-xi dt)), Jr(xi dt) dt], [0, I]]`` plus white-acceleration process noise;
- sudden stop: ``T' = T``, ``xi' = 0``;
- kinematic: ``T'`` handed down by the joint level, ``xi' = Log(T^-1 T') / dt`` (then propagated
  like constant velocity).

Measurement of a feature i with body-frame coordinates ``p_i``: ``z_i = T p_i + v_i`` (camera0),
so with ``T Exp(d) p ~= T p + R (-[p]x d_omega + d_v)`` the Jacobian with respect to the pose error,
expressed in the body frame, is ``H_i = [-[p_i]x, I]`` for the body-frame residual
``R^T (z_i - T p_i)``.
The update is an iterated EKF in information form (the state is 12-D, the measurement 3N-D), and
the correction is folded into the nominal state after each update.

Features are not independent exact measurements of the pose (their tracking errors correlate,
their body coordinates are themselves estimates), so each feature's noise gets a model term and the
total information is capped at that of ``max_independent`` features.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omip_py.compiled import compiled
from omip_py.models import se3

__all__ = [
    "HYPOTHESES",
    "MotionNoise",
    "BodyEstimate",
    "predict_constant_velocity",
    "predict_stop",
    "predict_to_pose",
    "feature_jacobians",
    "innovations",
    "mahalanobis",
    "log_det",
    "update",
    "centred_covariance",
    "warm_up",
]

HYPOTHESES = ("constant_velocity", "stop", "kinematic")


@dataclass(frozen=True)
class MotionNoise:
    """Process and measurement noise of the body filter.

    Attributes:
        accel_rot: white angular-acceleration density (rad/s^2 per sqrt(Hz)).
        accel_lin: white linear-acceleration density (m/s^2 per sqrt(Hz)).
        model_std_m: per-feature model error (m) added to every feature's covariance.
        max_independent: the information of the features is capped at that of this many.
        huber_sigma: features with a Mahalanobis residual beyond this are down-weighted (Huber);
            0 turns the robust weighting off.
    """

    accel_rot: float = 3.0
    accel_lin: float = 1.0
    model_std_m: float = 0.003
    max_independent: int = 30
    huber_sigma: float = 2.0


@dataclass(frozen=True)
class BodyEstimate:
    """A body's filter state.

    Attributes:
        pose: nominal T_c0_b (4, 4).
        twist: body-frame twist [omega; v] (6,).
        cov: error-state covariance (12, 12), pose block first (body frame).
    """

    pose: np.ndarray
    twist: np.ndarray
    cov: np.ndarray


def centred_covariance(cov_c: np.ndarray, centre_b: np.ndarray | None) -> np.ndarray:
    """A (6, 6) pose covariance given about ``centre_b`` (rotation about that point), moved to the
    body frame: ``T Exp(d_b) = T T_b_c Exp(d_c) T_b_c^-1`` so ``d_b = Ad(T_b_c) d_c``.

    The body frame's origin may lie far from the body (it is camera0's), and a rotation noise
    about that origin would move the features by the lever arm times the angle.
    """
    if centre_b is None:
        return cov_c
    Ad = se3.adjoint(se3.make_pose(t=centre_b))
    return Ad @ cov_c @ Ad.T


def _process_noise(dt: float, noise: MotionNoise, centre_b: np.ndarray | None) -> np.ndarray:
    q = np.array([noise.accel_rot] * 3 + [noise.accel_lin] * 3) ** 2
    Q = np.zeros((12, 12))
    Q[:6, :6] = np.diag(q * dt**3 / 3.0)
    Q[:6, 6:] = Q[6:, :6] = np.diag(q * dt**2 / 2.0)
    Q[6:, 6:] = np.diag(q * dt)
    if centre_b is not None:
        A = se3.adjoint(se3.make_pose(t=centre_b))
        Ad = np.zeros((12, 12))
        Ad[:6, :6] = Ad[6:, 6:] = A
        Q = Ad @ Q @ Ad.T
    return Q


def _propagate(
    est: BodyEstimate,
    twist: np.ndarray,
    dt: float,
    noise: MotionNoise,
    centre_b: np.ndarray | None,
) -> np.ndarray:
    step = twist * dt
    F = np.eye(12)
    F[:6, :6] = se3.adjoint(se3.exp(-step))
    F[:6, 6:] = se3.right_jacobian(step) * dt
    return F @ est.cov @ F.T + _process_noise(dt, noise, centre_b)


def predict_constant_velocity(
    est: BodyEstimate, dt: float, noise: MotionNoise, centre_b: np.ndarray | None = None
) -> BodyEstimate:
    """Constant-velocity prediction ``dt`` seconds ahead; the acceleration noise acts about
    ``centre_b`` (3,), the body's centre in its frame (default: the frame's origin)."""
    pose = est.pose @ se3.exp(est.twist * dt)
    return BodyEstimate(pose, est.twist.copy(), _propagate(est, est.twist, dt, noise, centre_b))


def predict_stop(
    est: BodyEstimate, dt: float, noise: MotionNoise, centre_b: np.ndarray | None = None
) -> BodyEstimate:
    """Sudden-stop prediction: the body stays where it is and its twist drops to zero.

    The twist keeps its uncertainty, widened by the velocity given up, and is propagated like a
    constant velocity of zero, so that a body that did not stop can regain its twist from the
    features (a stop with a certain zero twist would never move again).
    """
    stopped = est.cov.copy()
    stopped[6:, 6:] += np.diag(est.twist**2)
    zero = np.zeros(6)
    cov = _propagate(BodyEstimate(est.pose, zero, stopped), zero, dt, noise, centre_b)
    return BodyEstimate(est.pose.copy(), zero, cov)


def predict_to_pose(
    est: BodyEstimate,
    pose: np.ndarray,
    dt: float,
    noise: MotionNoise,
    pose_cov: np.ndarray | None = None,
    centre_b: np.ndarray | None = None,
) -> BodyEstimate:
    """Prediction to a pose given from outside (the joint level's kinematic prediction).

    Args:
        est: the current state.
        pose: predicted T_c0_b (4, 4) at the next frame.
        dt: time step (s), > 0.
        noise: process noise.
        pose_cov: optional (6, 6) covariance of ``pose`` (body frame), added to the propagated one.
        centre_b: the body's centre (3,) in its frame, about which the process noise acts.

    Returns:
        The predicted state, its twist the one that carries ``est.pose`` to ``pose`` in ``dt``.
    """
    twist = se3.log(se3.inverse(est.pose) @ pose) / dt
    cov = _propagate(est, twist, dt, noise, centre_b)
    if pose_cov is not None:
        cov[:6, :6] += pose_cov
    return BodyEstimate(np.array(pose, dtype=float), twist, cov)


def feature_jacobians(points_b: np.ndarray) -> np.ndarray:
    """Jacobians (N, 3, 6) of body-frame residuals w.r.t. the pose error: ``[-[p]x, I]``.

    Args:
        points_b: body-frame feature coordinates (N, 3).
    """
    p = np.asarray(points_b, dtype=float)
    n = len(p)
    H = np.zeros((n, 3, 6))
    H[:, 0, 1], H[:, 0, 2] = p[:, 2], -p[:, 1]
    H[:, 1, 0], H[:, 1, 2] = -p[:, 2], p[:, 0]
    H[:, 2, 0], H[:, 2, 1] = p[:, 1], -p[:, 0]
    H[:, 0, 3] = H[:, 1, 4] = H[:, 2, 5] = 1.0
    return H


def innovations(
    est: BodyEstimate,
    points_b: np.ndarray,
    z_c0: np.ndarray,
    cov_c0: np.ndarray,
    noise: MotionNoise,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals of measured features against a (predicted) state.

    Args:
        est: the state that predicts the features.
        points_b: body-frame coordinates (N, 3).
        z_c0: measured positions (N, 3) in camera0.
        cov_c0: their covariances (N, 3, 3) in camera0.
        noise: the filter noise (model term).

    Returns:
        residuals (N, 3) in camera0, squared Mahalanobis distances (N,), and the innovation
        covariances (N, 3, 3) in camera0.
    """
    n = len(points_b)
    r, d2, S = np.empty((n, 3)), np.empty(n), np.empty((n, 3, 3))
    _innovations(
        np.ascontiguousarray(est.pose, dtype=float),
        np.ascontiguousarray(est.cov[:6, :6], dtype=float),
        np.ascontiguousarray(points_b, dtype=float).reshape(-1, 3),
        np.ascontiguousarray(z_c0, dtype=float).reshape(-1, 3),
        np.ascontiguousarray(cov_c0, dtype=float).reshape(-1, 3, 3),
        noise.model_std_m**2,
        r, d2, S,
    )
    return r, d2, S


@compiled()
def _jacobian(p: np.ndarray, H: np.ndarray) -> None:
    """H (3, 6) = [-[p]x, I] (``feature_jacobians`` of one feature)."""
    H[:, :] = 0.0
    H[0, 1], H[0, 2] = p[2], -p[1]
    H[1, 0], H[1, 2] = -p[2], p[0]
    H[2, 0], H[2, 1] = p[1], -p[0]
    H[0, 3] = H[1, 4] = H[2, 5] = 1.0


@compiled()
def _body_frame_residual(
    T: np.ndarray, p: np.ndarray, z: np.ndarray, r: np.ndarray, r_b: np.ndarray
) -> None:
    """r (3,) = z - T p (camera0) and r_b (3,) = R^T r (body frame)."""
    for i in range(3):
        r[i] = z[i] - (p[0] * T[i, 0] + p[1] * T[i, 1] + p[2] * T[i, 2] + T[i, 3])
    for j in range(3):
        r_b[j] = r[0] * T[0, j] + r[1] * T[1, j] + r[2] * T[2, j]


@compiled()
def _body_frame_noise3(T: np.ndarray, C: np.ndarray, model_var: float, out: np.ndarray) -> None:
    """out (3, 3) = R^T C R + model_var I: a feature's noise in the body frame, the model term
    added."""
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += T[k, i] * (C[k, 0] * T[0, j] + C[k, 1] * T[1, j] + C[k, 2] * T[2, j])
            out[i, j] = acc
        out[i, i] += model_var


@compiled()
def _inverse3(S: np.ndarray, out: np.ndarray) -> None:
    """out = S^-1 (3, 3) by cofactors."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 0], S[1, 1], S[1, 2]
    g, h, i = S[2, 0], S[2, 1], S[2, 2]
    c00, c01, c02 = e * i - f * h, c * h - b * i, b * f - c * e
    c10, c11, c12 = f * g - d * i, a * i - c * g, c * d - a * f
    c20, c21, c22 = d * h - e * g, b * g - a * h, a * e - b * d
    det = a * c00 + b * c10 + c * c20
    out[0, 0], out[0, 1], out[0, 2] = c00 / det, c01 / det, c02 / det
    out[1, 0], out[1, 1], out[1, 2] = c10 / det, c11 / det, c12 / det
    out[2, 0], out[2, 1], out[2, 2] = c20 / det, c21 / det, c22 / det


@compiled()
def _quadratic3(A: np.ndarray, x: np.ndarray) -> float:
    """x^T A x for A (3, 3) and x (3,)."""
    acc = 0.0
    for i in range(3):
        acc += x[i] * (A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2])
    return acc


@compiled()
def _innovations(
    T: np.ndarray, P: np.ndarray, points_b: np.ndarray, z: np.ndarray, C: np.ndarray,
    model_var: float, r: np.ndarray, d2: np.ndarray, S: np.ndarray,
) -> None:
    """``innovations`` into r (N, 3), d2 (N,) and S (N, 3, 3); T the pose (4, 4), P its (6, 6)
    covariance."""
    H = np.empty((3, 6))
    HP = np.empty((3, 6))
    S_b = np.empty((3, 3))
    W = np.empty((3, 3))
    r_b = np.empty(3)
    for n in range(points_b.shape[0]):
        _jacobian(points_b[n], H)
        _body_frame_residual(T, points_b[n], z[n], r[n], r_b)
        _body_frame_noise3(T, C[n], model_var, S_b)
        for i in range(3):
            for j in range(6):
                acc = 0.0
                for k in range(6):
                    acc += H[i, k] * P[k, j]
                HP[i, j] = acc
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(6):
                    acc += HP[i, k] * H[j, k]
                S_b[i, j] += acc
        _inverse3(S_b, W)
        d2[n] = _quadratic3(W, r_b)
        # S = R S_b R^T
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += T[i, k] * (S_b[k, 0] * T[j, 0] + S_b[k, 1] * T[j, 1]
                                      + S_b[k, 2] * T[j, 2])
                S[n, i, j] = acc


def mahalanobis(r: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distances (N,) of residuals r (N, 3) with covariances S (N, 3, 3)."""
    out = np.empty(len(r))
    _mahalanobis(np.ascontiguousarray(r, dtype=float), np.ascontiguousarray(S, dtype=float), out)
    return out


@compiled()
def _mahalanobis(r: np.ndarray, S: np.ndarray, out: np.ndarray) -> None:
    W = np.empty((3, 3))
    for n in range(r.shape[0]):
        _inverse3(S[n], W)
        out[n] = _quadratic3(W, r[n])


def log_det(S: np.ndarray) -> float:
    """Sum of log det over a stack S (N, 3, 3) of covariances."""
    return float(_log_det(np.ascontiguousarray(S, dtype=float)))


@compiled()
def _log_det(S: np.ndarray) -> float:
    acc = 0.0
    for n in range(S.shape[0]):
        a, b, c = S[n, 0, 0], S[n, 0, 1], S[n, 0, 2]
        d, e, f = S[n, 1, 0], S[n, 1, 1], S[n, 1, 2]
        g, h, i = S[n, 2, 0], S[n, 2, 1], S[n, 2, 2]
        acc += np.log(a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g))
    return acc


def update(
    est: BodyEstimate,
    points_b: np.ndarray,
    z_c0: np.ndarray,
    cov_c0: np.ndarray,
    noise: MotionNoise,
    iterations: int = 3,
) -> BodyEstimate:
    """Iterated EKF update with the features' measured positions.

    Args:
        est: the predicted state.
        points_b: body-frame coordinates (N, 3) of the features used (inliers).
        z_c0: their measured positions (N, 3) in camera0.
        cov_c0: their covariances (N, 3, 3) in camera0.
        noise: measurement model term and information cap.
        iterations: Gauss-Newton iterations of the iterated EKF.

    Returns:
        The corrected state, the correction folded into the nominal pose.
    """
    n = len(points_b)
    if n == 0:
        return est
    scale = min(1.0, noise.max_independent / n)
    info_prior = np.linalg.inv(est.cov)
    p_b = np.ascontiguousarray(points_b, dtype=float).reshape(-1, 3)
    z = np.ascontiguousarray(z_c0, dtype=float).reshape(-1, 3)
    C = np.ascontiguousarray(cov_c0, dtype=float).reshape(-1, 3, 3)
    J, g = np.empty((6, 6)), np.empty(6)
    delta: np.ndarray = np.zeros(12)
    for _ in range(iterations):
        pose = est.pose @ se3.exp(delta[:6])
        # Huber weights (huber_sigma > 0): a feature that drifts off the body (a neighbouring
        # part moving almost alike, a slipping track) pulls with a bounded force until the gate
        # drops it.
        _normal_equations(
            np.ascontiguousarray(pose), p_b, z, C, noise.model_std_m**2, noise.huber_sigma,
            scale, J, g,
        )
        info = info_prior.copy()
        info[:6, :6] += J
        rhs = np.zeros(12)
        rhs[:6] = g + J @ delta[:6]
        delta = np.linalg.solve(info, rhs)
    cov = np.linalg.inv(info)
    cov = 0.5 * (cov + cov.T)
    pose = est.pose @ se3.exp(delta[:6])
    return BodyEstimate(pose, est.twist + delta[6:], cov)


@compiled()
def _normal_equations(
    T: np.ndarray, points_b: np.ndarray, z: np.ndarray, C: np.ndarray, model_var: float,
    huber_sigma: float, scale: float, J: np.ndarray, g: np.ndarray,
) -> None:
    """The update's Gauss-Newton system at pose T (4, 4): J (6, 6) = sum H^T W H and g (6,) =
    sum H^T W r_b over the features, W the inverse body-frame noise, Huber-weighted."""
    H = np.empty((3, 6))
    HtW = np.empty((6, 3))
    S_b = np.empty((3, 3))
    W = np.empty((3, 3))
    r = np.empty(3)
    r_b = np.empty(3)
    J[:, :] = 0.0
    g[:] = 0.0
    for n in range(points_b.shape[0]):
        _jacobian(points_b[n], H)
        _body_frame_residual(T, points_b[n], z[n], r, r_b)
        _body_frame_noise3(T, C[n], model_var, S_b)
        _inverse3(S_b, W)
        w = scale
        if huber_sigma > 0:
            d = np.sqrt(_quadratic3(W, r_b))
            w = min(1.0, huber_sigma / max(d, 1e-12)) * scale
        for i in range(6):
            for j in range(3):
                HtW[i, j] = w * (H[0, i] * W[0, j] + H[1, i] * W[1, j] + H[2, i] * W[2, j])
        for i in range(6):
            for j in range(6):
                J[i, j] += HtW[i, 0] * H[0, j] + HtW[i, 1] * H[1, j] + HtW[i, 2] * H[2, j]
            g[i] += HtW[i, 0] * r_b[0] + HtW[i, 1] * r_b[1] + HtW[i, 2] * r_b[2]


def warm_up() -> None:
    """Load (or compile) the compiled passes now rather than on a body's first frames."""
    est = BodyEstimate(np.eye(4), np.zeros(6), np.eye(12))
    p = np.eye(3)
    noise = MotionNoise(1.0, 1.0, 1e-3, 100, 1.0)
    r, _, S = innovations(est, p, p + 0.01, np.tile(np.eye(3), (3, 1, 1)), noise)
    mahalanobis(r, S)
    log_det(S)
    update(est, p, p + 0.01, np.tile(np.eye(3), (3, 1, 1)), noise, iterations=1)
