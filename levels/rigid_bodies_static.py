"""The camera and the static body: the camera pose in camera0 from the static body's features,
and the features that leave the static body."""

from __future__ import annotations

import numpy as np

from omip_py.config import RigidBodiesConfig
from omip_py.estimator import DepthView
from omip_py.levels.camera_motion import (
    coverage_weights,
    estimate_camera_pose,
    extrapolate_pose,
)
from omip_py.levels.rigid_bodies_membership import Members

__all__ = ["correct_static", "extrapolated_camera", "fit_camera_pose"]


def fit_camera_pose(
    static: Members,
    points_ck: np.ndarray,
    covs_ck: np.ndarray,
    prior: np.ndarray,
    rng: np.random.Generator,
    config: RigidBodiesConfig,
    view: DepthView | None = None,
) -> tuple[np.ndarray, bool, np.ndarray, np.ndarray]:
    """The camera pose ``T_c0_ck`` (4, 4) by RANSAC over the static body's features, whether
    they determined it (else the pose is ``prior``), its inliers (K,) bool and each feature's
    weight in it (K,): its share of the view (``camera_coverage_cell``), or 1.

    Args:
        static: the static body's members (coordinates in camera0).
        points_ck, covs_ck: the same features measured (K, 3) in camera k and their
            covariances (K, 3, 3), in the members' order.
        prior: the pose to keep when the fit fails (the extrapolated one).
        rng: seeded generator.
        config: the level's settings.
        view: the frame's depth, which the share of the view is measured with (or None).
    """
    c = config
    depth = view if c.camera_coverage_depth else None
    weights = (coverage_weights(points_ck, c.camera_coverage_cell, depth)
               if c.camera_coverage_cell > 0 and len(points_ck) else np.ones(len(points_ck)))
    fit = estimate_camera_pose(
        static.points_b,
        points_ck,
        covs_ck,
        c.camera_threshold_m,
        c.ransac_iterations,
        rng,
        c.camera_min_features,
        c.gate_chi2,
        c.feature_model_std_m,
        c.camera_coverage_cell,
        predicted=prior,
        predicted_share=c.camera_predicted_share,
        view=depth,
        weights=weights if c.camera_coverage_cell > 0 else None,
    )
    if fit is None:
        return prior, False, np.zeros(len(points_ck), bool), weights
    return fit.T, True, np.asarray(fit.inliers, bool), weights


def extrapolated_camera(cameras: list[tuple[float, np.ndarray]], dt: float) -> np.ndarray:
    """The camera pose ``dt`` after the last of ``cameras`` ((stamp, T_c0_ck), at most two, oldest
    first), at constant velocity; the identity when there is none."""
    if not cameras:
        return np.eye(4)
    if len(cameras) == 1:
        return cameras[-1][1].copy()
    (s0, T0), (s1, T1) = cameras
    return extrapolate_pose(T1, T0, s1 - s0, dt)


def correct_static(
    static: Members,
    rows: np.ndarray,
    z: np.ndarray,
    C: np.ndarray,
    off: np.ndarray,
    config: RigidBodiesConfig,
) -> np.ndarray:
    """Fold a frame into the static body and free the features that left it.

    Args:
        static: the static body's members, updated in place.
        rows: the rows (K,) of the members in ``z``, ``C`` and ``off``.
        z, C: the frame's features (N, 3) and covariances (N, 3, 3) in camera0.
        off: level 1's off-prediction flags (N,).
        config: the level's settings.

    Returns:
        The ids freed.
    """
    m = static
    if len(m) == 0:
        return np.zeros(0, np.int64)
    r = z[rows] - m.points_b
    S = C[rows] + np.eye(3) * config.feature_model_std_m**2
    d2 = np.einsum("ni,ni->n", r, np.linalg.solve(S, r[..., None])[..., 0])
    inl = d2 < config.gate_chi2
    m.observe(inl, z[rows], config.body_coordinate_memory)
    # Level 1's flag confirms that an outlier left the static body; without it, an outlier is
    # given a few frames (a bad depth reading, a camera pose slightly off).
    left = off[rows] & ~inl
    return m.keep(~left & (m.misses <= config.max_feature_misses))
