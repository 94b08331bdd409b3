"""Level 2: rigid bodies — static environment, an SE(3) EKF per moving body, RANSAC, birth.

Every frame (``correct``):

1. The camera pose ``T_c0_ck``: given (TF), the identity (static camera), or estimated by RANSAC
   over the static body's features; the features are carried into camera0 with it.
2. The static body (body 0, fixed in camera0) frees the features that left it: flagged
   ``off_prediction`` by level 1, or outside its gate for a few frames.
3. Every moving body predicts three motion hypotheses (constant velocity, sudden stop, the joint
   level's kinematic prediction); the one with most features inside the Mahalanobis gate (then the
   highest likelihood) is corrected by an iterated EKF. When the corrected error exceeds
   ``ransac_error_m`` or too few inliers remain, RANSAC over 3-point fits re-estimates the pose and
   the filter is reset with inflated covariance. The supporting set is re-derived. A body is born
   with ``min_features``; once level 3 knows its joint (prismatic or revolute), features in view
   that cannot fix its pose (fewer than ``keep_features``, or on a line) correct it along its
   joint only. With none in view it is coasted -- along its joint when level 3 predicts it, else
   at constant velocity. A body of unknown joint below ``min_features`` is retired after
   ``retire_after_frames`` frames (reported meanwhile while ``keep_features`` of its features
   fit it), a body with a known joint after ``coast_frames`` frames without features.
4. Free features whose recent track a body's motion explains (Mahalanobis) join that body.
   A body founded on its depth (``levels/depth_faces.py``) is measured by its faces instead of
   its features while it holds fewer than ``min_features``.
5. The free and static features feed the segmenter (AVPED); every ``segment_every`` frames its
   segments that moved rigidly above noise become new bodies, initialised from their RANSAC pose
   trajectory. On the same frames the regions of depth samples in front of the
   first surface that lie on planes and that no body holds found bodies on their depth.

``predict`` then gives level 1 the position of every assigned feature at the next frame, from the
winning hypothesis of each body, in the camera frame predicted for that frame.

This module wires the steps together and founds the bodies; the steps live beside it: the camera
and the static body in ``rigid_bodies_static``, a moving body's filter in ``rigid_bodies_tracking``,
the members and their assignment in ``rigid_bodies_membership``, the search for new bodies in
``rigid_bodies_birth`` and the feature history in ``rigid_bodies_tracks``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from omip_py.config import AvpedConfig, RigidBodiesConfig
from omip_py.errors import ConfigError
from omip_py.estimator import (
    BodyPrediction,
    BodySet,
    BodyState,
    DepthView,
    FeaturePrediction,
    FeatureSet,
)
from omip_py.levels.camera_depth import DepthReference, make_reference, refine_camera
from omip_py.levels.camera_depth import warm_up as warm_up_depth
from omip_py.levels.camera_motion import warm_up as warm_up_camera
from omip_py.levels.depth_faces import (
    Face,
    FaceFit,
    FaceTrack,
    FrontView,
    dilate,
    find_faces,
    front_view,
    measure_faces,
    plane_of,
    rest_motion,
    turn_between,
)
from omip_py.levels.free_space import FreeSpace
from omip_py.levels.free_space import warm_up as warm_up_free_space
from omip_py.levels.ids import isin_ids
from omip_py.levels.rigid_bodies_birth import Birth, find_births, link_distance
from omip_py.levels.rigid_bodies_membership import (
    STATIC_BODY,
    Members,
    assign_free,
    join_along_joint,
    near_members,
    register_along_joint,
    review_members,
)
from omip_py.levels.rigid_bodies_static import (
    correct_static,
    extrapolated_camera,
    fit_camera_pose,
)
from omip_py.levels.rigid_bodies_tracking import (
    SURFACE_POINTS,
    Body,
    correct_body,
    correct_face,
    predicted_pose,
    reset_covariance,
)
from omip_py.levels.rigid_bodies_tracks import FeatureHistory
from omip_py.levels.rigid_bodies_tracks import warm_up as warm_up_tracks
from omip_py.levels.segmentation.avped import AvpedSegmenter
from omip_py.levels.segmentation.base import Segmenter
from omip_py.levels.segmentation.factory import make_segmenter
from omip_py.models import body_ekf, se3
from omip_py.models.body_ekf import BodyEstimate, MotionNoise
from omip_py.models.rigid_fit import kabsch, rotation_std_deg, trimmed_kabsch
from omip_py.models.sym3 import largest_eigenvalues

__all__ = ["RigidBodyLevel", "STATIC_BODY"]

_DEFAULT_DT = 1.0 / 30.0
_HELD_FACE_RMS_M = 0.01
"""A returning body's held surface is one face when it lies within this RMS of its plane."""


def _stream(seed: int, *key: int) -> np.random.SeedSequence:
    """The random stream ``key`` of the level, independent of every other key for one seed."""
    return np.random.SeedSequence(seed, spawn_key=key)


def _face_track(fit: FaceFit, T_c0_b: np.ndarray) -> FaceTrack:
    """The faces (body frame, the body at ``T_c0_b``) of the planes of a region."""
    T_inv = se3.inverse(T_c0_b)
    faces = []
    for n, m in zip(fit.normals, fit.centres, strict=True):
        n_b = T_inv[:3, :3] @ n
        m_b = se3.transform_points(T_inv, m[None])[0]
        faces.append(Face(n_b, float(n_b @ m_b)))
    sample = fit.points[::max(1, len(fit.points) // SURFACE_POINTS)][:SURFACE_POINTS]
    sample = se3.transform_points(T_inv, sample)
    centre = se3.transform_points(T_inv, fit.points.mean(axis=0)[None])[0]
    return FaceTrack(faces, fit.inliers, centre, sample)


def _check_depth_config(c: RigidBodiesConfig) -> None:
    problems = []
    if c.camera_depth_step < 1:
        problems.append("camera_depth_step must be >= 1")
    if c.camera_depth_samples <= 0 or c.camera_depth_gate_sigmas <= 0:
        problems.append("camera_depth_samples and camera_depth_gate_sigmas must be > 0")
    if not 0.0 <= c.camera_depth_keyframe_share <= 1.0:
        problems.append("camera_depth_keyframe_share must be in [0, 1]")
    if c.free_space_window_px < 0 or c.free_space_margin_m < 0 or c.free_space_sigmas < 0:
        problems.append("free_space_window_px, free_space_margin_m and free_space_sigmas must be "
                        ">= 0")
    if (c.face_step_px < 1 or c.face_min_samples < 1 or c.face_keep_samples < 3
            or c.face_max_features < 0):
        problems.append("face_step_px and face_min_samples must be >= 1, face_keep_samples >= 3, "
                        "face_max_features >= 0")
    if not 0.0 < c.face_plane_share <= 1.0 or not 0.0 <= c.face_curved_ratio <= 1.0:
        problems.append("face_plane_share must be in (0, 1], face_curved_ratio in [0, 1]")
    if min(c.face_plane_sigmas, c.face_fit_sigmas, c.face_match_deg, c.face_match_m,
           c.face_birth_normal_deg, c.face_rest_max_deg, c.face_rest_max_m) <= 0:
        problems.append("face_plane_sigmas, face_fit_sigmas, face_match_deg, face_match_m, "
                        "face_birth_normal_deg, face_rest_max_deg and face_rest_max_m must be > 0")
    if not c.along_joint_max_std_m > 0:
        problems.append("along_joint_max_std_m must be > 0")
    if problems:
        raise ConfigError("[rigid_bodies] " + "; ".join(problems))


class _FrameRows:
    """The rows of a frame's features (ids (N,), unique) by id."""

    def __init__(self, ids: np.ndarray) -> None:
        self._order = np.argsort(ids, kind="stable")
        self._sorted = ids[self._order]

    def of(self, wanted: np.ndarray) -> np.ndarray:
        """Rows (M,) of the features ``wanted`` (M,), every one in the frame."""
        pos = np.searchsorted(self._sorted, np.asarray(wanted, np.int64))
        return self._order[pos] if pos.size else np.zeros(0, np.int64)


class RigidBodyLevel:
    """Level 2 of the estimator (see the module docstring).

    Args:
        config: the level's settings (defaults when None).
        segmentation: settings of the segmenter that seeds new bodies (a
            ``SegmentationConfig`` picks the method; a plain ``AvpedConfig`` is AVPED).
        static_camera: take the camera pose as the identity when no ``T_c0_ck`` is given.
        segmenter: an online segmenter to use instead of AVPED (any ``Segmenter``).
    """

    def __init__(
        self,
        config: RigidBodiesConfig | None = None,
        segmentation: AvpedConfig | None = None,
        static_camera: bool = False,
        *,
        segmenter: Segmenter | None = None,
    ) -> None:
        self.config = config or RigidBodiesConfig()
        _check_depth_config(self.config)
        self.static_camera = static_camera
        if segmenter is None:
            segmenter = make_segmenter(segmentation)
        self._segmenter: Segmenter = segmenter
        c = self.config
        self._noise = MotionNoise(
            c.accel_noise_rot,
            c.accel_noise_lin,
            c.feature_model_std_m,
            c.max_independent_features,
            c.huber_sigma,
        )
        # One random stream per consumer, all spawned from ``seed``: the camera's RANSAC, each
        # body's RANSAC fallback and the births' fits do not move one another's draws (a birth
        # would otherwise depend on how many samples the camera happened to draw before it).
        self._camera_rng = np.random.default_rng(_stream(c.seed, 0))
        self._birth_rng = np.random.default_rng(_stream(c.seed, 1))
        self._face_rng = np.random.default_rng(_stream(c.seed, 3))
        self._body_rngs: dict[int, np.random.Generator] = {}
        self._history = FeatureHistory(c.history_frames)
        self._stamps: dict[int, float] = {}
        self._static = Members()
        self._bodies: list[Body] = []
        self._dormant: list[Body] = []
        self._next_id = 1
        self._frame: int | None = None
        self._stamp: float | None = None
        self._cameras: list[tuple[float, np.ndarray]] = []
        self._cam_known = False
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._freed_from: dict[int, tuple[int, int]] = {}
        # Where the features that left the static body were at rest (camera0), and the frame
        # they left it: a body founded after its part moved starts from its rest pose.
        self._rest: dict[int, tuple[np.ndarray, int]] = {}
        self._static_before = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64))
        self._depth_ref: DepthReference | None = None
        self._free_space: FreeSpace | None = None
        se3.warm_up()
        body_ekf.warm_up()
        warm_up_tracks()
        warm_up_camera()
        warm_up_depth()
        warm_up_free_space()

    # -----------------------------------------------------------------------------------------
    # correct
    # -----------------------------------------------------------------------------------------
    def correct(
        self,
        features: FeatureSet,
        prediction: BodyPrediction | None,
        T_c0_ck: np.ndarray | None = None,
        view: DepthView | None = None,
    ) -> BodySet:
        """Fold one frame of features into the bodies.

        Args:
            features: level 1's features in the current camera frame k.
            prediction: level 3's kinematic prediction of the body poses at this frame, or None.
            T_c0_ck: the camera pose (4, 4) in camera0 when known (TF), else None.
            view: the frame's depth image, which the estimated camera's consensus weighs the
                view's surfaces by (``camera_coverage_depth``), or None.

        Returns:
            The bodies in camera0 (static first), the camera pose and the feature-body map.
        """
        k, stamp = int(features.frame_index), float(features.stamp)
        dt = stamp - self._stamp if self._stamp is not None else 0.0
        if dt <= 0:
            dt = _DEFAULT_DT
        ids = np.asarray(features.ids, np.int64)
        row = _FrameRows(ids)
        self._drop_lost(ids)

        T_cam, measured = self._camera_pose(features, row, T_c0_ck, dt, view)
        if (self._free_space is None and self.config.free_space and view is not None and measured
                and np.isfinite(view.depth).any()):
            # the first frame with depth (and its camera known) is the first surface
            c = self.config
            self._free_space = FreeSpace(view.depth, view.intrinsics, T_cam,
                                         c.free_space_window_px, c.free_space_margin_m,
                                         c.free_space_sigmas, c.camera_depth_noise_coeff)
        front = None
        births = k % self.config.segment_every == 0
        if (self.config.depth_faces and self._free_space is not None and measured
                and view is not None and self._frame is not None
                and (births or any(b.face is not None for b in self._bodies))):
            front = front_view(view, T_cam, self._free_space, self.config)
        R_cam = T_cam[:3, :3]
        z = se3.transform_points(T_cam, features.points)
        C = R_cam @ np.asarray(features.covariances, dtype=float) @ R_cam.T
        self._history.add(k, ids, z, C)
        self._stamps[k] = stamp
        held = set(self._history.frames)
        for f in list(self._stamps):
            if f not in held:
                del self._stamps[f]

        if self._frame is None:
            self._static.add(ids, z)
        else:
            self._correct_static(row, z, C, np.asarray(features.off_prediction, bool))
            for body in self._bodies:
                if body.face is not None and len(body.members) < self.config.min_features:
                    self._correct_face(body, k, front, prediction, dt)
                else:
                    self._correct_body(body, k, row, z, C, prediction, dt)
                    self._refresh_face(body, front)
            self._review_members()
            self._retire()
            self._assign_free(k, ids, prediction, measured)
            if births:
                self._return_in_place(k, ids, z, C)
            self._segment_and_birth(k, ids, z, C)
            if front is not None and births and view is not None:
                self._face_births(k, front, features, row, z, view, T_cam)

        self._note_rest(k)
        self._frame, self._stamp = k, stamp
        self._cameras = (self._cameras + [(stamp, T_cam)])[-2:]
        self._last = (ids, z, C)
        return self._body_set(k, stamp, T_cam, row, z, measured)

    def _drop_lost(self, ids: np.ndarray) -> None:
        self._static.keep(isin_ids(self._static.ids, ids))
        for body in self._bodies:
            body.members.keep(isin_ids(body.members.ids, ids))
        # ids are never reused: a lost feature's record is of no use any more
        if len(self._freed_from) > len(ids):
            alive = set(ids.tolist())
            self._freed_from = {i: v for i, v in self._freed_from.items() if i in alive}
        if len(self._rest) > len(ids):
            alive = set(ids.tolist())
            self._rest = {i: v for i, v in self._rest.items() if i in alive}

    def _camera_pose(
        self,
        features: FeatureSet,
        row: _FrameRows,
        T_c0_ck: np.ndarray | None,
        dt: float,
        view: DepthView | None,
    ) -> tuple[np.ndarray, bool]:
        """The camera pose ``T_c0_ck`` (4, 4) at this frame and whether it was measured (given,
        taken as static, or determined by the static body's features)."""
        if T_c0_ck is not None:
            self._cam_known = True
            return np.asarray(T_c0_ck, dtype=float), True
        if self.static_camera:
            return np.eye(4), True
        c = self.config
        depth = view if c.camera_depth else None
        if self._frame is None:
            if depth is not None:
                self._depth_ref = make_reference(depth, np.eye(4), c)
            return np.eye(4), True
        rows = row.of(self._static.ids)
        points = np.asarray(features.points, dtype=float)[rows]
        covs = np.asarray(features.covariances, dtype=float)[rows]
        T, measured, inliers, weights = fit_camera_pose(
            self._static, points, covs, extrapolated_camera(self._cameras, dt),
            self._camera_rng, c, view,
        )
        # Without the features' fit the camera is extrapolated: the depth alone would follow a
        # large part that moves towards the camera.
        if depth is None or not measured:
            return T, measured
        if self._depth_ref is None:  # the first frame carried TF, or no depth
            self._depth_ref = make_reference(depth, T, c)
            return T, measured
        static = (points[inliers], self._static.points_b[inliers], covs[inliers],
                  weights[inliers])
        T, fits, lands = refine_camera(self._depth_ref, depth, T, c, static)
        if fits > 0 and lands < c.camera_depth_keyframe_share:
            # the camera moved on: this frame, its pose measured, becomes the reference
            self._depth_ref = make_reference(depth, T, c)
        return T, measured

    def _correct_static(
        self, row: _FrameRows, z: np.ndarray, C: np.ndarray, off: np.ndarray
    ) -> None:
        rows = row.of(self._static.ids)
        self._note_freed(correct_static(self._static, rows, z, C, off, self.config), STATIC_BODY)

    def _correct_body(
        self,
        body: Body,
        k: int,
        row: _FrameRows,
        z: np.ndarray,
        C: np.ndarray,
        prediction: BodyPrediction | None,
        dt: float,
    ) -> None:
        rows = row.of(body.members.ids)
        freed = correct_body(
            body, k, rows, z, C, prediction, dt, self._noise, self._body_rng(body.id), self.config
        )
        self._note_freed(freed, body.id)

    def _correct_face(
        self,
        body: Body,
        k: int,
        front: FrontView | None,
        prediction: BodyPrediction | None,
        dt: float,
    ) -> None:
        claimed = None if front is None else np.zeros(front.front.shape, bool)
        correct_face(body, k, front, claimed, prediction, dt, self._noise,
                     self._body_rng(body.id), self.config)

    def _refresh_face(self, body: Body, front: FrontView | None) -> None:
        """Keep the footprint of a body founded on its depth while its features measure it,
        so that its faces are found again when they no longer can."""
        if body.face is None or front is None:
            return
        body.face_measured = False
        found = measure_faces(body.face, body.est.pose, front, np.zeros(front.front.shape, bool),
                              self.config, self._body_rng(body.id))
        if found is not None:
            body.face.footprint = found[0].inliers

    def _body_rng(self, body_id: int) -> np.random.Generator:
        rng = self._body_rngs.get(body_id)
        if rng is None:
            rng = self._body_rngs[body_id] = np.random.default_rng(
                _stream(self.config.seed, 2, body_id)
            )
        return rng

    def _reset_cov(self, centre_b: np.ndarray) -> np.ndarray:
        return reset_covariance(centre_b, self.config)

    def _note_freed(self, ids: np.ndarray, body_id: int) -> None:
        frame = -1 if self._frame is None else self._frame + 1
        for i in ids.tolist():
            self._freed_from[int(i)] = (body_id, frame)

    def _note_rest(self, k: int) -> None:
        """Remember where the features that left the static body in this frame were at rest:
        their static-body coordinates, once fixed (``body_coordinate_memory`` observations)."""
        ids, points, nobs = self._static_before
        s = self._static
        gone = ~isin_ids(ids, s.ids) & (nobs >= self.config.body_coordinate_memory)
        for i, p in zip(ids[gone].tolist(), points[gone], strict=True):
            self._rest[int(i)] = (p, k)
        self._static_before = (s.ids, s.points_b, s.nobs)

    def _rest_points(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rest positions (K, 3) in camera0 of features that left the static body, the frame each
        left it, and whether it did (K,).

        A feature still in the static body has not shown that it moved from its coordinates
        there: they may have been fixed after its part began to move (a feature detected on a
        slowly moving part joins the static body while its track stays within the noise; taking
        them for rest positions left a sliding pane's joint value 2.5 cm off)."""
        pts, left = np.zeros((len(ids), 3)), np.zeros(len(ids), int)
        known = np.zeros(len(ids), bool)
        for n, i in enumerate(ids.tolist()):
            rec = self._rest.get(int(i))
            if rec is not None:
                pts[n], left[n] = rec
                known[n] = True
        return pts, left, known

    def _rest_anchor(
        self, ids: np.ndarray, points_b: np.ndarray, first: int
    ) -> tuple[np.ndarray, int] | None:
        """The motion A (4, 4) from a newborn's rest pose to its pose at its first frame
        (``first``), and the frame at which it is taken at rest; None when the rest positions of
        its features ``ids`` (``_rest_points``) do not tell it.

        The features of a segment were, before they moved, members of the static body, whose
        coordinates are where they were at rest. When enough of them agree on one rigid motion
        from there to their body coordinates (``points_b`` (K, 3), camera0 at ``first``), and
        that motion is above the fit's noise, the part had moved before the birth's window
        began (a segmentation that took its time, a history that did not reach back to the
        onset): the body then starts at rest, and its joint value counts that motion.
        """
        c = self.config
        if first <= 0:
            return None
        at_rest, left, known = self._rest_points(ids)
        need = max(c.keep_features, 3)
        if known.sum() < need:
            return None
        P, Q, left = at_rest[known], points_b[known], left[known]
        limit = np.full(len(P), c.ransac_threshold_m)
        A = trimmed_kabsch(P, Q, limit)
        inl = np.linalg.norm(Q - se3.transform_points(A, P), axis=1) <= limit
        if inl.sum() < need or inl.mean() < 0.5:
            return None
        A = kabsch(P[inl], Q[inl])
        moved = np.linalg.norm(se3.transform_points(A, P[inl]) - P[inl], axis=1)
        if float(np.median(moved)) <= c.ransac_threshold_m:
            return None
        # Taken at rest until the first of them left the static body (the part had moved less
        # than their gate then), at most a history before the window; its pose between there and
        # the window is not known, and held at rest (``Body.tracked_from``).
        rest_frame = max(int(left[inl].min()) - 1, first - c.history_frames, 0)
        return A, min(rest_frame, first - 1)

    def _retire(self) -> None:
        keep = []
        c = self.config
        for body in self._bodies:
            if body.low_frames >= (c.coast_frames if body.articulated else c.retire_after_frames):
                self._note_freed(body.members.ids, body.id)
                body.members = Members()
                # a depth body that never moved from rest was never a part: not kept to return
                if body.face is None or body.face.confirmed:
                    body.lost = body.articulated and body.seen is not None
                    self._dormant = [b for b in self._dormant if b.id != body.id] + [body]
            else:
                keep.append(body)
        self._bodies = keep

    # -----------------------------------------------------------------------------------------
    # assignment and birth
    # -----------------------------------------------------------------------------------------
    def _assigned_ids(self) -> np.ndarray:
        parts = [self._static.ids] + [b.members.ids for b in self._bodies]
        return np.concatenate(parts) if parts else np.zeros(0, np.int64)

    def _moving_ids(self) -> np.ndarray:
        """The ids of the moving bodies' members."""
        return np.concatenate([b.members.ids for b in self._bodies] or [np.zeros(0, np.int64)])

    def _assign_free(
        self, k: int, ids: np.ndarray, prediction: BodyPrediction | None, measured: bool
    ) -> None:
        free = ids[~isin_ids(ids, self._assigned_ids())]
        # Where the features lie against the first surface is known through the camera's pose:
        # not on a frame whose camera was carried on unmeasured.
        in_front = (self._free_space.in_front
                    if self._free_space is not None and measured else None)
        assign_free(free, self._static, self._bodies, self._history, self._freed_from, self.config,
                    in_front)
        if prediction is None:
            return
        # A body out of view takes back the features that come into view on it along its joint.
        for body in self._bodies:
            g = prediction.generators.get(body.id)
            if g is None or len(body.members) >= self.config.keep_features:
                continue
            free = ids[~isin_ids(ids, self._assigned_ids())]
            join_along_joint(body, free, g, self._history, self._stamps, self.config)

    def _review_members(self) -> None:
        for body_id, freed in review_members(self._bodies, self._history, self.config):
            self._note_freed(freed, body_id)

    def _segment_and_birth(self, k: int, ids: np.ndarray, z: np.ndarray, C: np.ndarray) -> None:
        moving = self._moving_ids()
        cand = ~isin_ids(ids, moving)
        if isinstance(self._segmenter, AvpedSegmenter) and not self.static_camera:
            # camera0 coordinates: the depth axis is not the third one once the camera has moved
            std = np.sqrt(largest_eigenvalues(C[cand]))
            self._segmenter.update(ids[cand], z[cand], noise_std=std)
        else:
            self._segmenter.update(ids[cand], z[cand])
        if k % self.config.segment_every != 0:
            return
        segmentation = self._segmenter.segment()
        births = find_births(
            segmentation,
            ids[cand],
            self._history,
            self._stamps,
            self.config,
            self._birth_rng,
            known=lambda p, f: self._returning(p, f) is not None,
        )
        # The longest trajectory first: a segment of the same part that joins it has moved
        # within its window (the other way round, the motion before the later start is lost).
        for birth in sorted(births, key=lambda b: (b.first_frame, -len(b.ids))):
            self._birth(birth, k)

    def _birth(self, birth: Birth, k: int) -> None:
        """Found a body; a segment that moved like an existing body joins that body instead (its
        features are, say, new ones on a part that turned most of its old ones out of view)."""
        c = self.config
        taken = isin_ids(birth.ids, np.concatenate([[-1]] + [b.members.ids for b in self._bodies]))
        ids, points_b = birth.ids[~taken], birth.points_b[~taken]
        if len(ids) < c.min_features:
            return
        self._static.keep(~isin_ids(self._static.ids, ids))
        # A segment on the faces of a body founded on its depth is that body's features (the
        # body's trajectory begins later than the segment's, at rest before, so their motions
        # over the window differ): they join it where its pose puts them.
        now = se3.transform_points(birth.poses[-1], points_b)
        for existing in self._bodies:
            if (existing.face is not None and existing.face.confirmed
                    and near_members(existing, now, c).mean() >= 0.5):
                existing.add_members(ids, se3.transform_points(se3.inverse(existing.est.pose),
                                                               now))
                return
        for existing in self._bodies:
            if self._same_motion(birth, existing):
                # Through the latest frame, where both have a pose: the segment's trajectory may
                # begin before the body's, whose pose there is the rest pose (the cabinet's
                # drawer, joined by a segment that began six frames and 1.5 cm earlier, took the
                # points 1.5 cm off and tilted by 3 degrees to fit them).
                last = birth.frames[-1]
                T_b_birth = se3.inverse(existing.pose_at(last)) @ birth.poses[-1]
                existing.add_members(ids, se3.transform_points(T_b_birth, points_b))
                if last > existing.last_free_frame:
                    existing.segment += 1
                return
        first, poses = birth.first_frame, dict(zip(birth.frames, birth.poses, strict=True))
        twist = birth.twist
        carrier = self._carrier(ids, birth.first_frame)
        if carrier is not None:
            # The features rode on the carrier until they moved against it (a lid on a sliding
            # box): the body's motion before its trajectory is the carrier's.
            T_carry = carrier.pose_at(birth.first_frame)
            points_b = se3.transform_points(se3.inverse(T_carry), points_b)
            poses = {f: T @ T_carry for f, T in poses.items()}
            twist = se3.adjoint(se3.inverse(T_carry)) @ twist
            poses.update({f: T for f, T in carrier.poses.items() if f < birth.first_frame})
            first = carrier.first_frame
        back = None if carrier is not None else self._returning(points_b, birth.first_frame)
        tracked_from = -1
        if carrier is None and back is None:
            anchor = self._rest_anchor(ids, points_b, birth.first_frame)
            if anchor is not None:
                A, first = anchor
                points_b = se3.transform_points(se3.inverse(A), points_b)
                poses = {f: T @ A for f, T in poses.items()}
                poses[first] = np.eye(4)
                twist = se3.adjoint(se3.inverse(A)) @ twist
                tracked_from = birth.first_frame
        if back is not None:
            # A retired body's part back in view, where the body was last seen (or along its
            # joint from there): it is the same body, and the motion it made before it was lost
            # stays in its pose.
            returning, T_last = back
            points_b = se3.transform_points(se3.inverse(T_last), points_b)
            poses = {f: T @ T_last for f, T in poses.items()}
            twist = se3.adjoint(se3.inverse(T_last)) @ twist
            poses.update(
                {f: returning.seen_pose_at(f) for f in returning.poses if f < birth.first_frame}
            )
            self._dormant = [b for b in self._dormant if b is not returning]
            returning.est = BodyEstimate(
                poses[birth.frames[-1]], twist, self._reset_cov(points_b.mean(axis=0))
            )
            returning.members, returning.poses, returning.low_frames = Members(), poses, 0
            returning.segment += 1
            returning.last_free_frame = int(birth.frames[-1])
            returning.measured = True
            returning.seen = (int(birth.frames[-1]), returning.est.pose)
            returning.add_members(ids, points_b)
            self._bodies.append(returning)
            self._bodies.sort(key=lambda b: b.id)
            return
        body = Body(
            id=self._next_id,
            first_frame=first,
            est=BodyEstimate(
                poses[birth.frames[-1]], twist, self._reset_cov(points_b.mean(axis=0))
            ),
            members=Members(),
            poses=poses,
            last_free_frame=int(birth.frames[-1]),
            tracked_from=tracked_from,
        )
        body.add_members(ids, points_b)
        self._next_id += 1
        self._bodies.append(body)

    def _face_births(
        self, k: int, front: FrontView, features: FeatureSet, row: _FrameRows, z: np.ndarray,
        view: DepthView, T_cam: np.ndarray,
    ) -> None:
        """Found bodies on the regions in front of the first surface that are planes and that
        no body claims (``levels/depth_faces.py``): not a depth body's footprint, and fewer
        than ``face_max_features`` features in all (those the segmenter founds from their
        motion).
        A region on which ``face_claim_features`` of a body's features or held surface points
        lie where its pose puts them is that body's, and founds nothing (a textured part whose
        features dwindle as it turns away, its body coasting along its joint); one on a retired
        body's surface brings that body back (``_returning``). A new body starts at
        rest when the first surface behind it tells its motion from there, and takes the free
        and static features on its planes."""
        c = self.config
        shape = front.front.shape
        claimed = np.zeros(shape, bool)
        for body in self._bodies:
            if body.face is not None:
                claimed |= dilate(body.face.footprint, c.face_search_samples)
        pixels = np.asarray(features.pixels, dtype=float)
        every = np.zeros(shape, np.int64)
        i, j, ok = front.cell(pixels)
        np.add.at(every, (i[ok], j[ok]), 1)
        fits = find_faces(front, claimed, c, self._face_rng, every=every)
        if not fits:
            return
        T_ck_c0 = se3.inverse(T_cam)
        held = []
        for body in self._bodies:
            pts = se3.transform_points(
                T_ck_c0 @ body.est.pose, np.concatenate([body.members.points_b, body.surface]))
            pts = pts[pts[:, 2] > 1e-6]
            grid = np.zeros(shape, np.int64)
            i, j, ok = front.cell(view.intrinsics.project(pts) if len(pts) else np.zeros((0, 2)))
            np.add.at(grid, (i[ok], j[ok]), 1)
            held.append((body, grid))
        ids = np.asarray(features.ids, np.int64)
        for fit in fits:
            near = dilate(fit.inliers, 1)
            owner = max(held, key=lambda bg: int(bg[1][near].sum()), default=None)
            if owner is not None and int(owner[1][near].sum()) >= c.face_claim_features:
                continue
            back = self._returning(fit.points[::max(1, len(fit.points) // SURFACE_POINTS)], k)
            if back is not None:
                self._revive_on_faces(*back, fit, k)
                continue
            moving = self._moving_ids()
            cand = np.flatnonzero(~isin_ids(ids, moving))
            i, j, ok = front.cell(pixels[cand])
            on = ok & dilate(fit.inliers, 1)[i, j]
            P = z[cand]
            gap = np.min(np.abs(P @ fit.normals.T - fit.offsets), axis=1)
            depth = np.asarray(features.points, dtype=float)[cand, 2]
            on &= gap <= c.face_plane_sigmas * (c.camera_depth_noise_coeff * depth**2
                                                + c.feature_model_std_m)
            member_ids = ids[cand[on]]
            self._static.keep(~isin_ids(self._static.ids, member_ids))
            # The body's frame is camera0 at rest when the first surface behind it tells its
            # motion from there (its pose then unknown before this frame, and held at rest),
            # else camera0 at this frame.
            A = rest_motion(fit, self._free_space.surface_points(fit.points), c,
                            self._face_rng) if self._free_space is not None else None
            first, poses, tracked_from = k, {k: np.eye(4)}, -1
            if A is not None:
                first, poses, tracked_from = k - 1, {k - 1: np.eye(4), k: A}, k
            else:
                A = np.eye(4)
            track = _face_track(fit, A)
            body = Body(
                id=self._next_id,
                first_frame=first,
                est=BodyEstimate(A, np.zeros(6), self._reset_cov(track.centre_b)),
                members=Members(),
                poses=poses,
                last_free_frame=k,
                tracked_from=tracked_from,
                face=track,
                face_measured=True,
            )
            body.surface = track.samples_b.copy()
            body.add_members(member_ids, se3.transform_points(se3.inverse(A), P[on]))
            self._next_id += 1
            self._bodies.append(body)

    def _revive_on_faces(self, body: Body, T: np.ndarray, fit: FaceFit, k: int) -> None:
        """A retired body whose surface the region in front lies on, where it was last seen or
        along its joint from there (pose ``T``), is back: measured by the region's planes, as
        its faces, until its features come back (a door that turned edge-on and back)."""
        self._dormant = [b for b in self._dormant if b is not body]
        # its held surface laid on the region's largest plane, turned about their meeting line
        # (it may have turned on while it was lost)
        p = int(np.argmax(fit.counts))
        held = se3.transform_points(T, body.surface)
        if len(held) >= 3:
            n_s, d_s = plane_of(held)
            flat = float(np.sqrt(np.mean((held @ n_s - d_s) ** 2))) <= _HELD_FACE_RMS_M
            if flat and float(n_s @ fit.normals[p]) >= np.cos(
                    np.radians(self.config.face_rest_max_deg)):
                T = turn_between(n_s, d_s, fit.normals[p], float(fit.offsets[p])) @ T
        body.face = _face_track(fit, T)
        body.face.confirmed = True
        body.est = BodyEstimate(T, np.zeros(6), self._reset_cov(body.face.centre_b))
        body.members, body.low_frames = Members(), 0
        body.poses[k] = T
        body.segment += 1
        body.measured = body.face_measured = True
        body.seen = (k, T)
        self._bodies.append(body)
        self._bodies.sort(key=lambda b: b.id)

    def _return_in_place(self, k: int, ids: np.ndarray, z: np.ndarray, C: np.ndarray) -> None:
        """A part lost from view that shows again where it was last seen (a door that stopped
        edge-on and was turned back to that angle, a part behind a hand that did not move):
        free features on its held surface there, as many as a birth needs and fixing its
        rotation, bring it back, still; a part that shows again elsewhere must move to be
        recognised (a segment on its surface, ``_returning``)."""
        c = self.config
        lost = [b for b in self._dormant if b.lost and b.seen is not None and len(b.surface) >= 3]
        if not lost:
            return
        free = ~isin_ids(ids, self._assigned_ids())
        if np.count_nonzero(free) < c.min_features:
            return
        for body in lost:
            assert body.seen is not None
            T = body.seen[1]
            d, _ = cKDTree(se3.transform_points(T, body.surface)).query(z[free], k=1)
            on = np.flatnonzero(free)[d <= link_distance(body.surface, c)]
            if len(on) < c.min_features or rotation_std_deg(z[on], C[on]) > (
                    c.birth_max_rotation_std_deg):
                continue
            points_b = se3.transform_points(se3.inverse(T), z[on])
            self._dormant = [b for b in self._dormant if b is not body]
            body.est = BodyEstimate(T, np.zeros(6), self._reset_cov(points_b.mean(axis=0)))
            body.members, body.low_frames = Members(), 0
            body.poses[k] = T
            body.segment += 1
            body.measured = True
            body.seen = (k, T)
            body.last_free_frame = k
            body.add_members(ids[on], points_b)
            self._bodies.append(body)
            self._bodies.sort(key=lambda b: b.id)
            free[on] = False

    def _returning(self, points: np.ndarray, frame: int) -> tuple[Body, np.ndarray] | None:
        """The retired body on whose surface most of these points (K, 3) lie at ``frame``
        (camera0), and its pose then; or None. The surface is where the body was last seen or,
        for a body with a known joint to the static body, where along the joint it lays best
        over the points (a drawer that moved on behind a hand)."""
        best, best_frac = None, 0.5
        for body in self._dormant:
            if len(body.surface) < 3:
                continue
            T = body.seen_pose_at(frame)
            link = link_distance(body.surface, self.config)
            if body.joint_twist is not None:
                g = body.joint_twist
                q, _ = register_along_joint(
                    g, se3.transform_points(T, body.surface), points, truncate=2.0 * link
                )
                T = se3.exp(g * q) @ T
            d, _ = cKDTree(se3.transform_points(T, body.surface)).query(points, k=1)
            frac = float(np.mean(d <= link))
            if frac > best_frac:
                best, best_frac = (body, T), frac
        return best

    def _carrier(self, ids: np.ndarray, first_frame: int) -> Body | None:
        """The moving body most of these features belonged to at ``first_frame`` (freed from it
        since), or None."""
        votes: dict[int, int] = {}
        for i in ids.tolist():
            body_id, frame = self._freed_from.get(int(i), (STATIC_BODY, -1))
            if body_id != STATIC_BODY and frame > first_frame:
                votes[body_id] = votes.get(body_id, 0) + 1
        alive = {b.id: b for b in self._bodies}
        # a body retired since is no carrier
        counted = [(v, b) for b, v in votes.items() if b in alive]
        if not counted:
            return None
        best = max(counted)
        if best[0] <= len(ids) // 2:
            return None
        return alive[best[1]]

    def _same_motion(self, birth: Birth, body: Body) -> bool:
        """True when an existing body moved like the newborn over its window (at its centroid)."""
        c = self.config
        centre = birth.points_b.mean(axis=0)
        T0 = body.pose_at(birth.first_frame)
        for f, T_birth in zip(birth.frames, birth.poses, strict=True):
            D_body = body.pose_at(f) @ se3.inverse(T0)
            a = se3.transform_points(D_body, centre[None])
            shift = np.linalg.norm(a - se3.transform_points(T_birth, centre[None]))
            angle = np.degrees(se3.rotation_angle(se3.inverse(D_body) @ T_birth))
            if shift >= c.birth_min_translation_m or angle >= c.birth_min_rotation_deg:
                return False
        return True

    # -----------------------------------------------------------------------------------------
    # output and predict
    # -----------------------------------------------------------------------------------------
    def _pose_cov_floor(self) -> np.ndarray:
        c = self.config
        rot = np.radians(c.pose_cov_floor_deg) ** 2
        return np.diag([rot] * 3 + [c.pose_cov_floor_m**2] * 3)

    def _body_set(
        self, k: int, stamp: float, T_cam: np.ndarray, row: _FrameRows, z: np.ndarray,
        camera_measured: bool = True,
    ) -> BodySet:
        floor = self._pose_cov_floor()

        def centroid(member_ids: np.ndarray) -> np.ndarray:
            if len(member_ids) == 0:
                return np.zeros(3)
            return z[row.of(member_ids)].mean(axis=0)

        bodies = [
            BodyState(
                id=STATIC_BODY,
                pose=np.eye(4),
                twist=np.zeros(6),
                # camera0 is the static body's frame: its pose is exact by definition (the
                # camera's error is in the other bodies' poses, measured through it)
                pose_cov=np.zeros((6, 6)),
                twist_cov=np.zeros((6, 6)),
                feature_ids=self._static.ids.copy(),
                centroid=centroid(self._static.ids),
                first_frame=0,
                static=True,
                last_seen=k,
            )
        ]
        # the ids are int64: tolist() gives Python ints
        feature_body = dict.fromkeys(self._static.ids.tolist(), STATIC_BODY)
        for b in self._bodies:
            # Born bodies are reported while they keep their features in view, and while level 3
            # carries them along their joint: it then keeps predicting them. A body measured
            # along its joint is observed (its joint value is measured; off the joint its pose
            # is the prediction's, with the prediction's covariance). A body of unknown joint
            # below min_features is observed too while keep_features measure it and a majority
            # of its members fit its correction, until it is retired (retire_after_frames):
            # level 3 can then learn the joint that keeps it.
            n = len(b.members)
            observed = b.measured and (
                n >= self.config.min_features or b.along_joint
                or (b.face_measured and b.face is not None and b.face.confirmed)
                or (n >= self.config.keep_features and (b.articulated or b.supported)))
            if not observed and not b.articulated:
                continue
            surface = np.concatenate([b.members.points_b, b.surface])
            # The floor is a rotation about the body's centre, not about its frame's origin
            # (camera0's, a metre or more away, where a degree is centimetres at the part).
            centre_b = None if len(surface) == 0 else surface.mean(axis=0)
            bodies.append(
                BodyState(
                    id=b.id,
                    pose=b.est.pose.copy(),
                    twist=b.est.twist.copy(),
                    pose_cov=b.est.cov[:6, :6] + body_ekf.centred_covariance(floor, centre_b),
                    twist_cov=b.est.cov[6:, 6:].copy(),
                    feature_ids=b.members.ids.copy(),
                    centroid=centroid(b.members.ids) if observed or centre_b is None
                    else se3.transform_points(b.est.pose, centre_b[None])[0],
                    first_frame=b.first_frame,
                    observed=observed,
                    along_joint=b.along_joint,
                    segment=b.segment,
                    last_seen=k if b.seen is None else int(b.seen[0]),
                )
            )
            feature_body.update(dict.fromkeys(b.members.ids.tolist(), b.id))
        if self.config.report_lost:
            bodies.extend(self._lost_state(b, floor) for b in self._dormant if b.lost)
            bodies[1:] = sorted(bodies[1:], key=lambda s: s.id)
        return BodySet(k, stamp, T_cam.copy(), tuple(bodies), feature_body, camera_measured)

    @staticmethod
    def _lost_state(b: Body, floor: np.ndarray) -> BodyState:
        """A body lost from view with its joint known, as the model keeps it: still, at the pose
        it was last seen, not a measurement for the joint level."""
        assert b.seen is not None
        frame, pose = b.seen
        centre_b = b.surface.mean(axis=0) if len(b.surface) else np.zeros(3)
        return BodyState(
            id=b.id,
            pose=pose.copy(),
            twist=np.zeros(6),
            pose_cov=b.est.cov[:6, :6] + body_ekf.centred_covariance(floor, centre_b),
            twist_cov=np.zeros((6, 6)),
            feature_ids=np.zeros(0, np.int64),
            centroid=se3.transform_points(pose, centre_b[None])[0],
            first_frame=b.first_frame,
            observed=False,
            segment=b.segment,
            in_view=False,
            last_seen=int(frame),
        )

    def predict(self, stamp: float, prediction: BodyPrediction | None = None) -> FeaturePrediction:
        """Predicted 3D position and covariance of every assigned feature at ``stamp``.

        Args:
            stamp: time (s) of the next frame.
            prediction: level 3's kinematic prediction of the body poses at ``stamp``; used for
                the bodies whose winning hypothesis was the kinematic one.

        Returns:
            Positions (N, 3) and covariances (N, 3, 3) in the camera frame predicted for
            ``stamp`` (constant camera velocity, or the identity for a static camera).
        """
        if self._last is None or self._stamp is None:
            return FeaturePrediction.empty()
        dt = stamp - self._stamp
        if dt <= 0:
            dt = _DEFAULT_DT
        T_ck_c0 = np.eye(4) if self.static_camera and not self._cam_known else se3.inverse(
            extrapolated_camera(self._cameras, dt)
        )
        last_ids, _, last_C = self._last
        order = np.argsort(last_ids)
        out_ids, out_pts, out_cov = [], [], []
        model = np.eye(3) * self.config.feature_model_std_m**2
        groups = [(np.eye(4), np.zeros((6, 6)), self._static)]
        for b in self._bodies:
            groups.append((*self._predicted_pose(b, dt, prediction), b.members))
        for T_c0_b, pose_cov, members in groups:
            if len(members) == 0:
                continue
            j = order[np.searchsorted(last_ids, members.ids, sorter=order)]
            if members is self._static:
                # camera0 is the static body's frame and its pose is certain: no pose term (the
                # products below would add zeros)
                S_c0 = last_C[j] + model
            else:
                H = body_ekf.feature_jacobians(members.points_b)
                R = T_c0_b[:3, :3]
                S_b = H @ pose_cov @ H.transpose(0, 2, 1)
                S_c0 = R @ S_b @ R.T + last_C[j] + model
            T = T_ck_c0 @ T_c0_b
            Rk = T_ck_c0[:3, :3]
            out_ids.append(members.ids)
            out_pts.append(se3.transform_points(T, members.points_b))
            out_cov.append(Rk @ S_c0 @ Rk.T)
        moving = self._moving_free(last_ids)
        if not out_ids:
            return dataclasses.replace(FeaturePrediction.empty(), moving_ids=moving)
        return FeaturePrediction(
            np.concatenate(out_ids), np.concatenate(out_pts), np.concatenate(out_cov), moving
        )

    def _moving_free(self, ids: np.ndarray) -> np.ndarray:
        """The free features among ``ids`` that left the static body in the last
        ``assign_max_window`` frames: a part that started to move and has no body yet."""
        if self._frame is None:
            return np.zeros(0, np.int64)
        since = self._frame - self.config.assign_max_window
        free = ids[~isin_ids(ids, self._assigned_ids())]
        left = [
            int(i) for i in free.tolist()
            if self._freed_from.get(int(i), (-1, -1))[0] == STATIC_BODY
            and self._freed_from[int(i)][1] >= since
        ]
        return np.asarray(left, np.int64)

    def _predicted_pose(
        self, body: Body, dt: float, prediction: BodyPrediction | None
    ) -> tuple[np.ndarray, np.ndarray]:
        return predicted_pose(body, dt, prediction, self._noise)

    # -----------------------------------------------------------------------------------------
    # introspection (benchmarks, tests)
    # -----------------------------------------------------------------------------------------
    def fallback_counts(self) -> dict[int, int]:
        """Body id -> number of RANSAC resets so far, for the bodies alive."""
        return {b.id: b.fallbacks for b in self._bodies}

    def winners(self) -> dict[int, str]:
        """Body id -> the motion hypothesis that won at the last frame."""
        return {b.id: b.winner for b in self._bodies}


