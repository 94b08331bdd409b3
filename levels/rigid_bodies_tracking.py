"""Tracking one moving body: its three motion hypotheses, the EKF update, the RANSAC fallback,
and the pose it predicts for the next frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from omip_py.config import RigidBodiesConfig
from omip_py.estimator import BodyPrediction
from omip_py.levels.depth_faces import (
    FaceTrack,
    FrontView,
    face_covariance,
    least_motion,
    measure_faces,
    observed_twist,
)
from omip_py.levels.rigid_bodies_membership import Members
from omip_py.models import body_ekf, se3
from omip_py.models.body_ekf import BodyEstimate, MotionNoise
from omip_py.models.rigid_fit import ransac_rigid, rotation_std_deg
from omip_py.models.small_arrays import median, row_norms

__all__ = [
    "Body",
    "correct_body",
    "correct_face",
    "predicted_pose",
    "reset_covariance",
    "select_hypothesis",
]

SURFACE_POINTS = 400
"""Body-frame points kept per body to recognise it when it comes back."""


@dataclass
class Body:
    """One moving body: its filter, its members and its pose per held frame."""

    id: int
    first_frame: int
    est: BodyEstimate
    members: Members
    poses: dict[int, np.ndarray]
    winner: str = "constant_velocity"
    low_frames: int = 0
    fallbacks: int = 0
    articulated: bool = False
    """Whether level 3 gave a prismatic or revolute joint with the static body at the last frame
    (``BodyPrediction.generators``)."""
    joint_twist: np.ndarray | None = None
    """The unit twist (6,) in camera0 of its joint with the static body, as level 3 last gave it:
    where to look for the part when it comes back."""

    seen: tuple[int, np.ndarray] | None = None
    """The last frame at which features supported the body, and its pose then."""
    segment: int = 0
    """How many times features were placed on it by poses not measured freely (coasted, or
    measured along its joint only: features that joined it out of view, a retired body back in
    view): each such registration carries the pose error of that moment into every later pose,
    a constant offset that the joint level's refinement frees per segment."""
    last_free_frame: int = -1
    """The last frame whose pose its features measured freely (six degrees of freedom)."""
    supported: bool = True
    """Whether its last free correction held the inliers it needs (all of ``min_features``, or a
    majority of fewer members and at least ``keep_features``), by its filter or by RANSAC."""
    along_joint: bool = False
    """Whether its last correction measured it along its joint only, from features in view too
    few to fix its pose (``keep_features``)."""
    measured: bool = True
    """Whether its last correction measured it at all (freely or along its joint; a newborn is,
    by its trajectory): False while it is coasted, or while none of its features in view fits its
    joint's motion."""
    tracked_from: int = -1
    """The first frame of its tracked trajectory when that is later than ``first_frame``: a body
    founded after its part moved starts at rest at ``first_frame`` (its pose the identity), and
    its pose between the two is unknown; it is taken at rest there too."""
    surface: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """Body-frame coordinates of features it has held (the latest ``SURFACE_POINTS``): where to
    recognise the part when it comes back after its retirement."""
    face: FaceTrack | None = None
    """Its faces, for a body founded on its depth (``levels/depth_faces.py``): measured by them
    alone while it holds fewer than ``min_features``, by its features (its footprint kept) once
    it holds more."""
    face_measured: bool = False
    """Whether its faces measured its pose at the last frame."""
    lost: bool = False
    """Whether it was retired with a known joint to the static body: it stays in the model, at
    the pose it was last seen (``seen``), while it is out of view (``report_lost``)."""

    def add_members(self, ids: np.ndarray, points_b: np.ndarray) -> None:
        """Add members: ids (K,) at body-frame coordinates (K, 3)."""
        self.members.add(ids, points_b)
        self.surface = np.concatenate([self.surface, points_b])[-SURFACE_POINTS:]

    def seen_pose_at(self, frame: int) -> np.ndarray:
        """The pose at a frame, held at the last one seen after it (no coasting)."""
        if self.seen is not None and frame >= self.seen[0]:
            return self.seen[1]
        return self.pose_at(frame)

    def pose_at(self, frame: int) -> np.ndarray:
        """The pose T_c0_b (4, 4) at a frame: the identity before the body's tracked trajectory
        (its rest pose), the current estimate where no pose is held."""
        if frame < self.first_frame or frame < self.tracked_from:
            return np.eye(4)
        return self.poses.get(frame, self.est.pose)


def correct_body(
    body: Body,
    k: int,
    rows: np.ndarray,
    z: np.ndarray,
    C: np.ndarray,
    prediction: BodyPrediction | None,
    dt: float,
    noise: MotionNoise,
    rng: np.random.Generator,
    config: RigidBodiesConfig,
) -> np.ndarray:
    """Correct one body with frame k's features.

    Args:
        body: the body, corrected in place.
        k: frame index.
        rows: the rows (K,) of the body's members in ``z`` and ``C``.
        z, C: the frame's features (N, 3) and covariances (N, 3, 3) in camera0.
        prediction: level 3's kinematic prediction of the body poses at this frame, or None.
        dt: time since the last frame (s).
        noise: the motion and measurement noise.
        rng: seeded generator (RANSAC).
        config: the level's settings.

    Returns:
        The ids of the members that left the body (outside the gate too long).
    """
    c, m = config, body.members
    body.articulated = prediction is not None and body.id in prediction.generators
    body.along_joint = body.measured = False
    if prediction is not None and body.articulated:
        body.joint_twist = prediction.generators[body.id]
    if len(m) == 0:
        # Nothing of the body in view: coasted along its joint when level 3 predicts it.
        if prediction is not None and body.id in prediction.poses:
            body.est = body_ekf.predict_to_pose(
                body.est,
                prediction.poses[body.id],
                dt,
                noise,
                prediction.covariances.get(body.id),
            )
            body.winner = "kinematic"
        else:
            body.est = body_ekf.predict_constant_velocity(body.est, dt, noise, None)
        body.poses[k] = body.est.pose
        body.low_frames += 1
        return np.zeros(0, np.int64)
    zb, Cb = z[rows], C[rows]
    if (prediction is not None and body.articulated and body.id in prediction.poses
            and (len(m) < c.keep_features
                 or rotation_std_deg(zb, Cb) > c.birth_max_rotation_std_deg)):
        freed = _correct_along_joint(body, k, zb, Cb, prediction, dt, noise, c)
        if freed is not None:
            return freed
    name, pred, inl = select_hypothesis(body, m.points_b, zb, Cb, prediction, dt, noise, c)
    est = body_ekf.update(pred, m.points_b[inl], zb[inl], Cb[inl], noise)
    r, d2, _ = body_ekf.innovations(est, m.points_b, zb, Cb, noise)
    inl = d2 < c.gate_chi2
    error = float(median(row_norms(r)))
    # A body holding fewer than min_features (its face turning away) needs a majority of them.
    need = c.min_features if len(m) >= c.min_features else max(c.keep_features, len(m) // 2 + 1)
    if (inl.sum() < need or error > c.ransac_error_m) and c.use_ransac_fallback:
        fit = ransac_rigid(m.points_b, zb, c.ransac_threshold_m, c.ransac_iterations, rng)
        if fit.n_inliers >= need:
            centre = m.points_b.mean(axis=0)
            est = BodyEstimate(fit.T, body.est.twist.copy(), reset_covariance(centre, c))
            inl = fit.inliers
            body.fallbacks += 1
    body.supported = int(np.count_nonzero(inl)) >= need
    body.est, body.winner = est, name
    body.seen = (k, est.pose)
    body.last_free_frame = k
    body.measured = True
    return _hold(body, k, inl, zb, c)


def correct_face(
    body: Body,
    k: int,
    view: FrontView | None,
    claimed: np.ndarray | None,
    prediction: BodyPrediction | None,
    dt: float,
    noise: MotionNoise,
    rng: np.random.Generator,
    config: RigidBodiesConfig,
) -> bool:
    """Correct a body founded on its depth with frame k's samples in front (``view``, None when
    the camera was not measured; ``claimed`` (h, w): samples other bodies hold): predicted (by
    level 3 where it predicts the body, else at constant velocity), then laid on the planes of
    its region (``levels/depth_faces.py``). Returns whether the faces measured it; unmeasured,
    it is coasted and counted low."""
    c, face = config, body.face
    assert face is not None
    body.articulated = prediction is not None and body.id in prediction.generators
    body.along_joint = body.measured = body.face_measured = False
    if prediction is not None and body.articulated:
        body.joint_twist = prediction.generators[body.id]
    if prediction is not None and body.id in prediction.poses:
        pred = body_ekf.predict_to_pose(body.est, prediction.poses[body.id], dt, noise,
                                        prediction.covariances.get(body.id))
        body.winner = "kinematic"
    else:
        pred = body_ekf.predict_constant_velocity(body.est, dt, noise, face.centre_b)
        body.winner = "constant_velocity"
    found = None if view is None or claimed is None else measure_faces(
        face, pred.pose, view, claimed, c, rng)
    if found is None:
        body.est = pred
        body.poses[k] = pred.pose
        body.low_frames += 1
        return False
    fit, pairs = found
    T, H = least_motion(face, pred.pose, fit, pairs, c)
    twist = observed_twist(se3.log(se3.inverse(body.est.pose) @ T) / dt, T, face.centre_b, H)
    body.est = BodyEstimate(T, twist, face_covariance(T, face.centre_b, H, c))
    body.poses[k] = T
    for f in [f for f in body.poses if f < k - c.history_frames]:
        del body.poses[f]
    face.footprint = fit.inliers
    body.seen = (k, T)
    body.measured = body.supported = body.face_measured = True
    if not face.confirmed:
        shift = float(np.linalg.norm(se3.transform_points(T, face.centre_b[None])[0]
                                     - face.centre_b))
        face.confirmed = (shift >= c.birth_min_translation_m
                          or np.degrees(se3.rotation_angle(T)) >= c.birth_min_rotation_deg)
    # an unconfirmed body is retired as one below its minimum is
    body.low_frames = 0 if face.confirmed else body.low_frames + 1
    return True


def _hold(body: Body, k: int, inl: np.ndarray, zb: np.ndarray, config: RigidBodiesConfig
          ) -> np.ndarray:
    """After a correction: the body's pose at frame k kept (older ones than the history
    forgotten), its inliers' body-frame coordinates folded in, members outside the gate too long
    freed (their ids returned), and its frames below its minimum counted."""
    c, m = config, body.members
    body.poses[k] = body.est.pose
    for f in [f for f in body.poses if f < k - c.history_frames]:
        del body.poses[f]
    m.observe(inl, se3.transform_points(se3.inverse(body.est.pose), zb), c.body_coordinate_memory)
    freed = m.keep(m.misses <= c.max_feature_misses)
    # A body with a known joint is kept measured while any of its features in view fixes it
    # along its joint: a door at rest after turning away shows a few.
    low = len(m) == 0 if body.articulated else len(m) < c.min_features
    body.low_frames = body.low_frames + 1 if low else 0
    return freed


def _correct_along_joint(
    body: Body,
    k: int,
    zb: np.ndarray,
    Cb: np.ndarray,
    prediction: BodyPrediction,
    dt: float,
    noise: MotionNoise,
    config: RigidBodiesConfig,
) -> np.ndarray | None:
    """Correct a body with a known joint whose features in view cannot fix its pose: along its
    joint only.

    A few features (a door turned nearly edge-on shows some along its hinge or its far edge), or
    features on a line, do not fix six degrees of freedom: a free update from them tilts the body
    by degrees, and the joint level reads the tilt as a shifted axis. They do measure the one
    degree of freedom of the joint. The joint displacement q from level 3's prediction is
    estimated by a one-dimensional Kalman update: the prediction's variance along the joint is
    the prior, each feature's residual is linearised along the joint (Gauss-Newton), a feature
    whose residual the prior and its noise cannot explain (the chi-square gate) is left out, and
    the pose covariance shrinks along the joint only. Off the joint the pose keeps the
    prediction's covariance, not a free body's unmeasured random walk.

    Args:
        body: the body, corrected in place.
        k: frame index.
        zb, Cb: its members' features (K, 3) and covariances (K, 3, 3) in camera0.
        prediction: level 3's prediction, which holds the body's pose, its covariance and the
            joint's unit twist.
        dt: time since the last frame (s).
        noise: the motion and measurement noise.
        config: the level's settings.

    Returns:
        The ids of the members that left the body (outside the gate too long), or None (nothing
        changed) when none of ``keep_features`` or more features fits the joint's motion: the
        body is then left to the free update and its RANSAC fallback. When the features that fit
        do not fix it along a hinge (``along_joint_max_std_m``), the body is coasted on the
        prediction, its features count a miss, and the frame counts towards ``coast_frames``.
    """
    c, m = config, body.members
    g = prediction.generators[body.id]
    T_pred = prediction.poses[body.id]
    P = prediction.covariances.get(body.id)
    if P is None:
        P = body_ekf.predict_to_pose(body.est, T_pred, dt, noise).cov[:6, :6]
    # the prior: q = 0 with the prediction's variance along the joint (in units of q)
    g_b = se3.adjoint(se3.inverse(T_pred)) @ g
    n2 = float(g_b @ g_b)
    var_q = float(g_b @ P @ g_b) / n2**2
    C = Cb + noise.model_std_m**2 * np.eye(3)
    x0 = se3.transform_points(T_pred, m.points_b)
    J = np.cross(g[:3], x0) + g[3:]
    r = zb - x0
    S = C + var_q * np.einsum("ki,kj->kij", J, J)
    inl = np.einsum("ki,kij,kj->k", r, np.linalg.inv(S), r) < c.gate_chi2
    if not inl.any() and len(m) >= c.keep_features:
        # none fits the joint's motion: enough to be measured freely, and refound by RANSAC
        return None
    W = np.linalg.inv(C)
    # features are correlated: together they carry at most max_independent_features' information
    scale = min(1.0, c.max_independent_features / max(int(inl.sum()), 1))
    q, info = 0.0, 0.0
    if var_q > 0.0 and inl.any():
        for _ in range(3):
            x = se3.transform_points(se3.exp(g * q), x0)
            J = np.cross(g[:3], x) + g[3:]
            WJ = scale * np.einsum("kij,kj->ki", W[inl], J[inl])
            info = float(np.einsum("ki,ki->", J[inl], WJ))
            grad = float(np.einsum("ki,ki->", zb[inl] - x[inl], WJ)) - q / var_q
            q += grad / (info + 1.0 / var_q)
    pose = se3.exp(g * q) @ T_pred
    if info <= 0.0 or not _fixes_joint(body, g, pose, info, c):
        # Where along its joint it is, these features do not tell: coasted, as with none in
        # view, and they count as misses (a door's hinge, a straggler of the static scene).
        low = body.low_frames
        body.est = body_ekf.predict_to_pose(body.est, T_pred, dt, noise, P)
        body.winner = "kinematic"
        freed = _hold(body, k, np.zeros(len(m), bool), zb, c)
        body.low_frames = low + 1
        return freed
    est = body_ekf.predict_to_pose(body.est, pose, dt, noise)
    cov = est.cov.copy()
    cov[:6, :6] = P
    cov[:6, 6:] = cov[6:, :6] = 0.0
    if info > 0.0:
        # the coordinate of the pose along the joint, u' delta with u = g_b / |g_b|, measured with
        # the variance |g_b|^2 / info
        H = np.zeros(len(cov))
        H[:6] = g_b / np.sqrt(n2)
        PH = cov @ H
        cov = cov - np.outer(PH, PH) / (float(H @ PH) + n2 / info)
    body.est, body.winner = BodyEstimate(pose, est.twist, 0.5 * (cov + cov.T)), "kinematic"
    body.seen = (k, pose)
    body.along_joint = body.measured = True
    return _hold(body, k, inl, zb, c)


def _fixes_joint(body: Body, g: np.ndarray, pose: np.ndarray, info: float,
                 config: RigidBodiesConfig) -> bool:
    """Whether features that measure a body along its joint (information ``info`` on the joint
    displacement) fix where its centre is along the joint to ``along_joint_max_std_m``, for a
    hinge: features by a door's hinge barely move as it turns, and leave its angle open. A slide
    moves every point alike, and any feature of the body measures it."""
    if not np.any(g[:3]):
        return True
    centre = se3.transform_points(pose, body.surface.mean(axis=0)[None])[0]
    speed = float(np.linalg.norm(np.cross(g[:3], centre) + g[3:]))
    return speed / np.sqrt(info) <= config.along_joint_max_std_m


def select_hypothesis(
    body: Body,
    points_b: np.ndarray,
    z: np.ndarray,
    C: np.ndarray,
    prediction: BodyPrediction | None,
    dt: float,
    noise: MotionNoise,
    config: RigidBodiesConfig,
) -> tuple[str, BodyEstimate, np.ndarray]:
    """The motion hypothesis the features support best: inlier count, then likelihood.

    Every hypothesis's support is counted with the constant-velocity innovation covariance: a
    hypothesis that widens the body's uncertainty (the stop gives up the velocity) would
    otherwise win by the features its wider gate lets in -- a neighbouring part's, moving
    almost alike -- while it predicts the body's own features worse.

    Returns:
        The hypothesis's name, its predicted estimate and its inlier mask (K,).
    """
    c = config
    centre = points_b.mean(axis=0)
    hyps = {
        "constant_velocity": body_ekf.predict_constant_velocity(body.est, dt, noise, centre),
        "stop": body_ekf.predict_stop(body.est, dt, noise, centre),
    }
    if prediction is not None and body.id in prediction.poses:
        hyps["kinematic"] = body_ekf.predict_to_pose(
            body.est,
            prediction.poses[body.id],
            dt,
            noise,
            prediction.covariances.get(body.id),
            centre,
        )
    scored = []
    S_ref = None
    for name, h in hyps.items():
        r, d2, S = body_ekf.innovations(h, points_b, z, C, noise)
        if S_ref is None:
            S_ref = S
        # under its own covariance (S = R S_b R^T) a hypothesis's distances are its d2
        d2_ref = d2 if S is S_ref else body_ekf.mahalanobis(r, S_ref)
        inl = d2_ref < c.gate_chi2
        loglik = -0.5 * float(np.minimum(d2, c.gate_chi2).sum() + body_ekf.log_det(S))
        scored.append((int(inl.sum()), loglik, name, h, inl))
    best_count = max(s[0] for s in scored)
    tie = c.hypothesis_tie_fraction * len(points_b)
    close = [s for s in scored if s[0] >= best_count - tie]
    _, _, name, h, inl = max(close, key=lambda s: s[1])
    return name, h, inl


def reset_covariance(centre_b: np.ndarray, config: RigidBodiesConfig) -> np.ndarray:
    """Inflated covariance (12, 12) after birth or a RANSAC reset, the rotation about the body
    centre ``centre_b`` (3,)."""
    c = config
    rot = np.radians(c.reset_pose_std_deg)
    pose = np.diag(np.square([rot] * 3 + [c.reset_pose_std_m] * 3))
    twist = np.diag(np.square([c.reset_twist_std_rot] * 3 + [c.reset_twist_std_lin] * 3))
    cov = np.zeros((12, 12))
    cov[:6, :6] = body_ekf.centred_covariance(pose, centre_b)
    cov[6:, 6:] = body_ekf.centred_covariance(twist, centre_b)
    return cov


def predicted_pose(
    body: Body, dt: float, prediction: BodyPrediction | None, noise: MotionNoise
) -> tuple[np.ndarray, np.ndarray]:
    """The body's pose (4, 4) and pose covariance (6, 6) ``dt`` ahead, by its winning hypothesis
    (the kinematic one only where level 3 predicts the body)."""
    m = body.members
    centre = m.points_b.mean(axis=0) if len(m) else None
    if body.winner == "kinematic" and prediction is not None and body.id in prediction.poses:
        est = body_ekf.predict_to_pose(
            body.est, prediction.poses[body.id], dt, noise, centre_b=centre
        )
    elif body.winner == "stop":
        est = body_ekf.predict_stop(body.est, dt, noise, centre)
    else:
        est = body_ekf.predict_constant_velocity(body.est, dt, noise, centre)
    return est.pose, est.cov[:6, :6]
