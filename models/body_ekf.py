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
    "update",
    "centred_covariance",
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


def _body_frame_noise(pose: np.ndarray, cov_c0: np.ndarray, noise: MotionNoise) -> np.ndarray:
    R = pose[:3, :3]
    Rb = R.T @ cov_c0 @ R
    return Rb + np.eye(3) * noise.model_std_m**2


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
    R = est.pose[:3, :3]
    pred = se3.transform_points(est.pose, points_b)
    r = z_c0 - pred
    H = feature_jacobians(points_b)
    S_b = H @ est.cov[:6, :6] @ H.transpose(0, 2, 1) + _body_frame_noise(est.pose, cov_c0, noise)
    r_b = r @ R
    d2 = np.einsum("ni,ni->n", r_b, np.linalg.solve(S_b, r_b[..., None])[..., 0])
    S = R @ S_b @ R.T
    return r, d2, S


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
    H = feature_jacobians(points_b)
    scale = min(1.0, noise.max_independent / n)
    info_prior = np.linalg.inv(est.cov)
    delta: np.ndarray = np.zeros(12)
    for _ in range(iterations):
        pose = est.pose @ se3.exp(delta[:6])
        W = np.linalg.inv(_body_frame_noise(pose, cov_c0, noise))
        r_b = (z_c0 - se3.transform_points(pose, points_b)) @ pose[:3, :3]
        if noise.huber_sigma > 0:
            # Huber weights: a feature that drifts off the body (a neighbouring part moving almost
            # alike, a slipping track) pulls with a bounded force until the gate drops it.
            d = np.sqrt((r_b[:, None, :] @ W @ r_b[..., None])[:, 0, 0])
            w = np.minimum(1.0, noise.huber_sigma / np.maximum(d, 1e-12))
            W = W * w[:, None, None]
        W = W * scale
        HtW = H.transpose(0, 2, 1) @ W
        J = (HtW @ H).sum(axis=0)
        g = (HtW @ r_b[..., None]).sum(axis=0)[:, 0]
        info = info_prior.copy()
        info[:6, :6] += J
        rhs = np.zeros(12)
        rhs[:6] = g + J @ delta[:6]
        delta = np.linalg.solve(info, rhs)
    cov = np.linalg.inv(info)
    cov = 0.5 * (cov + cov.T)
    pose = est.pose @ se3.exp(delta[:6])
    return BodyEstimate(pose, est.twist + delta[6:], cov)
