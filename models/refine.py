"""Batch refinement of a prismatic or revolute joint over all its relative poses, with gtsam.

Nonlinear least squares (Levenberg-Marquardt) over one factor per measurement, each a gtsam
``CustomFactor`` under a Huber loss, so that outliers pull linearly rather than quadratically.

Variables:
    - ``A``: the axis, a 2-D perturbation ``delta`` of the initial axis ``a0`` in its tangent basis
      ``B`` (``a = normalise(a0 + B delta)``);
    - ``P`` (revolute): the axis point, a 2-D offset ``eta`` in the plane orthogonal to ``a0``
      (``p = p0 + B eta``; the position along the axis is not observable);
    - ``R``: the reference, ``T_p_c(t_ref)`` (Pose3) with relative poses or the reference position
      (3-vector) with positions, under a prior of its own covariance (tight when the reference is
      exact by convention, the track noise when it is a measurement);
    - ``Q_i``: the joint value at each measurement.

Factors, for measurement i:
    - relative pose ``T_i``: ``e = Log((Exp(xi(a, p, q_i)) T_ref)^-1 T_i)`` (6,), covariance of T_i;
    - position ``x_i``: ``e = x_i - Exp(xi(a, p, q_i)) x_ref`` (3,).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gtsam
import numpy as np

from omip_py.models import se3
from omip_py.models.joint_models import cross, nearest_point_on_line, tangent_basis

__all__ = ["RefineResult", "refine_joint"]

_A, _P, _R = 0, 1, 2
_Q0 = 10
_OFFSET_FREE_VAR = 1.0
"""Variance (rad^2, m^2) of a segment's offset off the joint: free against any real error."""
_OFFSET_HELD_VAR = 1e-8
"""Variance of a segment's offset along the joint: none (the value is the joint's)."""


@dataclass(frozen=True)
class RefineResult:
    """A refined joint.

    Attributes:
        axis: unit axis (3,) in the parent frame.
        point: axis point (3,) nearest the reference child position (revolute; zeros otherwise).
        values: joint value at every measurement (N,).
        reference: the refined reference (4, 4) pose, or (3,) position.
        axis_std: 1-sigma axis direction uncertainty (rad) from the marginal covariance.
        point_std: 1-sigma axis point uncertainty (m) (revolute; nan otherwise).
        error_initial, error_final: the graph's robust error before and after.
        iterations: optimiser iterations.
        seconds: wall-clock time of the refinement.
    """

    axis: np.ndarray
    point: np.ndarray
    values: np.ndarray
    reference: np.ndarray
    axis_std: float
    point_std: float
    error_initial: float
    error_final: float
    iterations: int
    seconds: float


def _axis_of(a0: np.ndarray, B: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis and its Jacobian (3, 2) with respect to delta."""
    v = a0 + B @ delta
    n = np.linalg.norm(v)
    a = v / n
    return a, (np.eye(3) - np.outer(a, a)) @ B / n


def _twist(
    joint_type: str, a: np.ndarray, p: np.ndarray, q: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Twist (6,) and its Jacobians w.r.t. the axis (6, 3), point (6, 3) and value (6,)."""
    if joint_type == "revolute":
        xi = q * np.concatenate([a, cross(p, a)])
        d_a = q * np.vstack([np.eye(3), se3.hat3(p)])
        d_p = q * np.vstack([np.zeros((3, 3)), -se3.hat3(a)])
        d_q = np.concatenate([a, cross(p, a)])
    else:
        xi = np.concatenate([np.zeros(3), q * a])
        d_a = np.vstack([np.zeros((3, 3)), q * np.eye(3)])
        d_p = np.zeros((6, 3))
        d_q = np.concatenate([np.zeros(3), a])
    return xi, d_a, d_p, d_q


def refine_joint(
    joint_type: str,
    measurements: np.ndarray,
    covariances: np.ndarray,
    reference: np.ndarray,
    ref_cov: np.ndarray,
    axis0: np.ndarray,
    point0: np.ndarray,
    values0: np.ndarray,
    huber_k: float = 1.345,
    max_iterations: int = 50,
    segments: np.ndarray | None = None,
) -> RefineResult:
    """Refine a joint by robust nonlinear least squares over all its measurements.

    Args:
        joint_type: ``"prismatic"`` or ``"revolute"``.
        measurements: relative poses ``T_p_c`` (N, 4, 4) or positions (N, 3).
        covariances: their covariances (N, 6, 6) right perturbation, or (N, 3, 3).
        reference: initial reference ``T_p_c(t_ref)`` (4, 4), or reference position (3,).
        ref_cov: covariance of the reference's prior (6, 6) or (3, 3); zero means exact.
        axis0: initial unit axis (3,); point0: initial axis point (3,) (revolute).
        values0: initial joint values (N,).
        huber_k: Huber threshold in sigmas per residual component (the whitened residual's
            norm is compared with ``huber_k * sqrt(d)``).
        max_iterations: Levenberg-Marquardt iteration limit.
        segments: relative poses only: the registration segment (N,) of every measurement, 0
            for the reference's. The poses of a segment s > 0 are taken against a reference of
            their own, ``T_ref C_s``: an offset ``C_s`` that is free off the joint (a body whose
            features were placed by its pose along a joint known only roughly carries that
            pose's error ever after) and held to none along it (the joint value is not
            re-estimated by the offset).

    Returns:
        The RefineResult.
    """
    t0 = time.perf_counter()
    measurements = np.asarray(measurements, dtype=float)
    poses = measurements.ndim == 3
    revolute = joint_type == "revolute"
    a0 = np.asarray(axis0, dtype=float) / np.linalg.norm(axis0)
    B = tangent_basis(a0)
    p0 = np.asarray(point0, dtype=float)
    p0 = p0 - np.dot(p0, a0) * a0  # any point of the axis; keep it near the origin
    # gtsam applies the m-estimator to the norm of the whitened residual, which is about sqrt(d)
    # for an inlier of dimension d: the threshold in sigmas per component scales with it, else
    # nearly every inlier of a pose (d = 6) would be down-weighted as if it were an outlier.
    huber = gtsam.noiseModel.mEstimator.Huber.Create(
        huber_k * np.sqrt(6.0 if poses else 3.0)
    )

    def unpack(v: gtsam.Values) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        a, da = _axis_of(a0, B, v.atVector(_A))
        p = p0 + B @ v.atVector(_P) if revolute else p0
        return a, da, p, B

    def pose_error(this: gtsam.CustomFactor, v: gtsam.Values, H: list[np.ndarray] | None
                   ) -> np.ndarray:
        keys = this.keys()
        i = keys[-1] - _Q0
        a, da, p, dp = unpack(v)
        q = float(v.atVector(keys[-1])[0])
        T_ref = v.atPose3(keys[-2]).matrix()
        xi, d_a, d_p, d_q = _twist(joint_type, a, p, q)
        E = se3.inverse(se3.exp(xi) @ T_ref) @ measurements[i]
        e = se3.log(E)
        if H is not None:
            Jinv = np.linalg.inv(se3.right_jacobian(-e))
            G = -Jinv @ se3.adjoint(se3.inverse(T_ref)) @ se3.right_jacobian(xi)
            blocks = [G @ d_a @ da]
            if revolute:
                blocks.append(G @ d_p @ dp)
            blocks += [-Jinv, (G @ d_q)[:, None]]
            for k, blk in enumerate(blocks):
                H[k] = blk
        return e

    def position_error(this: gtsam.CustomFactor, v: gtsam.Values, H: list[np.ndarray] | None
                   ) -> np.ndarray:
        keys = this.keys()
        i = keys[-1] - _Q0
        a, da, p, dp = unpack(v)
        q = float(v.atVector(keys[-1])[0])
        c = v.atVector(_R)
        xi, d_a, d_p, d_q = _twist(joint_type, a, p, q)
        D = se3.exp(xi)
        e = measurements[i] - (D[:3, :3] @ c + D[:3, 3])
        if H is not None:
            G = -D[:3, :3] @ np.hstack([-se3.hat3(c), np.eye(3)]) @ se3.right_jacobian(xi)
            blocks = [G @ d_a @ da]
            if revolute:
                blocks.append(G @ d_p @ dp)
            blocks += [-D[:3, :3], (G @ d_q)[:, None]]
            for k, blk in enumerate(blocks):
                H[k] = blk
        return e

    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    values.insert(_A, np.zeros(2))
    if revolute:
        values.insert(_P, np.zeros(2))
    n_ref = 6 if poses else 3
    ref_cov = np.asarray(ref_cov, dtype=float) + np.eye(n_ref) * 1e-10
    if poses:
        values.insert(_R, gtsam.Pose3(np.asarray(reference, dtype=float)))
        graph.add(
            gtsam.PriorFactorPose3(
                _R,
                gtsam.Pose3(np.asarray(reference, dtype=float)),
                gtsam.noiseModel.Gaussian.Covariance(ref_cov),
            )
        )
    else:
        values.insert(_R, np.asarray(reference, dtype=float))
        graph.add(
            gtsam.PriorFactorVector(
                _R,
                np.asarray(reference, dtype=float),
                gtsam.noiseModel.Gaussian.Covariance(ref_cov),
            )
        )
    error_fn = pose_error if poses else position_error
    keys_common = [_A, _P] if revolute else [_A]
    seg = np.zeros(len(measurements), dtype=int) if segments is None or not poses \
        else np.asarray(segments, dtype=int)
    ref_key = {0: _R}
    later = sorted(set(seg.tolist()) - {0})
    if later:
        # a segment's reference is held to the first along the joint (the unit twist in the
        # first reference's frame) and free off it
        u = se3.adjoint(se3.inverse(np.asarray(reference, dtype=float))) @ _twist(
            joint_type, a0, p0, 0.0)[3]
        uu = np.outer(u, u) / float(u @ u)
        offset_cov = _OFFSET_FREE_VAR * (np.eye(6) - uu) + _OFFSET_HELD_VAR * uu
    for s_id in later:
        # the segment's own reference, started where its first pose and value put it
        ref_key[s_id] = _Q0 + len(measurements) + len(ref_key)
        i0 = int(np.flatnonzero(seg == s_id)[0])
        xi0 = _twist(joint_type, a0, p0, float(values0[i0]))[0]
        R_s = se3.exp(-xi0) @ measurements[i0]
        values.insert(ref_key[s_id], gtsam.Pose3(R_s))
        graph.add(gtsam.BetweenFactorPose3(
            _R, ref_key[s_id], gtsam.Pose3(), gtsam.noiseModel.Gaussian.Covariance(offset_cov)))
    for i in range(len(measurements)):
        values.insert(_Q0 + i, np.array([float(values0[i])]))
        cov = 0.5 * (covariances[i] + covariances[i].T)
        noise = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Gaussian.Covariance(cov))
        keys = [*keys_common, ref_key[int(seg[i])] if poses else _R, _Q0 + i]
        graph.add(gtsam.CustomFactor(noise, keys, error_fn))

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    error_initial = float(graph.error(values))
    result = optimizer.optimize()
    a, _, p, _ = unpack(result)
    vals = np.array([float(result.atVector(_Q0 + i)[0]) for i in range(len(measurements))])
    ref_out = result.atPose3(_R).matrix() if poses else np.asarray(result.atVector(_R))
    x_ref = ref_out[:3, 3] if poses else ref_out
    axis_std, point_std = float("nan"), float("nan")
    try:
        marginals = gtsam.Marginals(graph, result)
        axis_std = float(np.sqrt(np.linalg.eigvalsh(marginals.marginalCovariance(_A)).max()))
        if revolute:
            point_std = float(
                np.sqrt(np.linalg.eigvalsh(marginals.marginalCovariance(_P)).max())
            )
    except RuntimeError:
        pass
    point = nearest_point_on_line(p, a, x_ref) if revolute else np.zeros(3)
    return RefineResult(
        axis=a,
        point=point,
        values=vals,
        reference=ref_out,
        axis_std=axis_std,
        point_std=point_std,
        error_initial=error_initial,
        error_final=float(graph.error(result)),
        iterations=int(optimizer.iterations()),
        seconds=time.perf_counter() - t0,
    )
