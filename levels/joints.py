"""Level 3: joint filters per body pair, recursive model selection, the kinematic tree, refinement.

Every unordered pair of valid bodies is evaluated once, the body with the lower id being the
parent (the static body 0 is therefore the parent of every pair it is in). For each pair the
relative motion since the pair's reference, ``D_t = T_p_c(t) inv(T_p_c(t_ref))`` (parent
coordinates), with a covariance from both bodies floored to an honest level, is fed to four
filters (``omip_py.models.joint_filters``): rigid, prismatic, revolute and a free-motion
constant-velocity filter for "disconnected".

Model selection is recursive Bayesian: the score of each model accumulates its predictive log
likelihood minus an Occam penalty per static parameter, decaying with a bounded memory so that a
pair can change its mind; the posterior is the softmax of the scores, every frame. A joint is not
allowed to beat the simpler models before its range is clearly above the noise: prismatic needs a
travel of a few noise sigmas, revolute a swept angle (on 6-DoF poses a few rotation sigmas, with
positions only ``min_arc_deg``), never the residual alone, because a long drawer that bends by a
centimetre fits a circle of metres of radius.

The kinematic tree is the minimum spanning forest (rooted at body 0) whose edge costs are
``-log P(best non-disconnected model)`` over the pair's whole history, without decay.

The pair's reference is the configuration at the later of the two bodies' first frames; a body is
taken to be at rest before its trajectory begins, so a body pose not seen at that frame is the
identity (body poses are the identity at their first frame). A body born with a trajectory that
began before its first report was fixed at that frame by a fit whose error all its later poses
share: that reference is taken as a measurement, not as exact. The child is measured in a frame
at its features' centroid (its body frame, camera0 at its first frame, may be metres away, where
a rotation error is a false translation).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from omip_py.config import JointsConfig
from omip_py.errors import InputError
from omip_py.estimator import (
    JOINT_TYPES,
    BodyPrediction,
    BodySet,
    BodyState,
    JointSet,
    JointState,
)
from omip_py.levels.joints_tree import kinematic_tree
from omip_py.models import se3
from omip_py.models.joint_filters import (
    FilterBank,
    FilterSettings,
    JointFilter,
    Measurement,
    PrismaticFilter,
    RevoluteFilter,
    make_filters,
)
from omip_py.models.joint_filters.base import warm_up as warm_up_filters
from omip_py.models.joint_models import (
    chi2_threshold,
    circle_gain,
    cross,
    nearest_point_on_line,
    prismatic_twist,
    revolute_twist,
)

if TYPE_CHECKING:
    from omip_py.models.refine import RefineResult

__all__ = [
    "JointLevel",
    "TrackEstimate",
    "estimate_track",
    "settings_from_config",
    "track_noise",
    "track_poses",
]

_ARC_REFIT_EVERY = 5
_REFERENCE_FRAMES = 300
"""Frames of body poses kept besides those at a body's first frame: a body is born with a first
frame within two of level 2's feature histories (30 frames by default; a body founded late
starts at rest up to a history before its window), far inside this."""
_N_PARAMS = {"rigid": 0, "prismatic": 2, "revolute": 4, "disconnected": 0}


def settings_from_config(config: JointsConfig, kind: str) -> FilterSettings:
    """The filters' settings from the level's configuration."""
    return FilterSettings(
        kind=kind,
        acc_lin=config.acc_lin_m_s2,
        acc_ang=config.acc_ang_rad_s2,
        axis_walk=config.axis_walk_rad,
        point_walk=config.point_walk_m,
        free_lin_speed=config.free_lin_speed_m_s,
        free_ang_speed=config.free_ang_speed_rad_s,
        init_sigmas=config.init_sigmas,
        min_init_travel=config.min_init_travel_m,
        min_init_angle=np.deg2rad(config.min_init_angle_deg),
        outlier_prob=config.outlier_prob,
        outlier_rot=np.deg2rad(config.outlier_rot_deg),
        outlier_pos=config.outlier_pos_m,
        flip_prob=config.flip_prob,
        reinit_rejections=config.reinit_rejections,
        curvature_sigmas=config.curvature_sigmas,
        jump_prob=config.jump_prob,
        jump_lin=config.jump_lin_m,
        jump_ang=np.deg2rad(config.jump_ang_deg),
        process_scales=tuple(config.process_scales),
        process_switch=config.process_switch,
    )


@dataclass
class _Pair:
    """Everything the level keeps about one body pair."""

    parent: int
    child: int
    T_ref: np.ndarray  # T_p_c at the reference (4, 4)
    cov_ref: np.ndarray  # its covariance (6, 6), frame c
    ref_is_measured: bool  # the reference is one of the measurements (pose tracks)
    filters: dict[str, JointFilter | FilterBank]
    scores: dict[str, float] = field(default_factory=dict)
    history_scores: dict[str, float] = field(default_factory=dict)
    history: list[Measurement] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)  # T_p_c(t) (4, 4) per measurement
    pose_covs: list[np.ndarray] = field(default_factory=list)  # (6, 6) per measurement
    # per measurement: the child was measured along its joint only (level 2)
    along_joint: list[bool] = field(default_factory=list)
    # per measurement: the child's registration segment (``BodyState.segment``): its offset is
    # a right one, as the refinement models it
    segments: list[int] = field(default_factory=list)
    last_stamp: float | None = None
    last_frame: int = -1
    probabilities: dict[str, float] = field(default_factory=dict)
    history_probabilities: dict[str, float] = field(default_factory=dict)
    type: str = "rigid"
    arc: tuple[int, float] | None = None  # (history length, swept angle) of the last path fit
    refits: int = 0  # positions only: the revolute filters' circle refits seen
    # The child's frame of the pair (its body frame moved to its centroid): c here is that frame.
    anchor: np.ndarray = field(default_factory=lambda: np.eye(4))


class JointLevel:
    """Level 3 of the estimator (see the module docstring).

    Args:
        config: the level's settings (defaults when None).
        positions_only: measure only the child's position in the parent (3-DoF pose tracks):
            a prismatic joint is a line, a revolute one a circle arc whose normal is the axis.
    """

    def __init__(self, config: JointsConfig | None = None, *, positions_only: bool = False):
        self.config = config or JointsConfig()
        self.kind = "position" if positions_only else "pose"
        self._settings = settings_from_config(self.config, self.kind)
        self._lambda = 1.0 - 1.0 / max(self.config.memory_frames, 1.0)
        self._pairs: dict[tuple[int, int], _Pair] = {}
        self._pose_history: dict[int, dict[int, tuple[np.ndarray, np.ndarray]]] = {}
        self._first_frames: set[int] = set()
        self._bodies: dict[int, BodyState] = {}
        self._stamp = 0.0
        self._frame = -1
        self._tree: tuple[tuple[int, int], ...] = ()
        self._online: JointSet = JointSet(-1, 0.0, (), ())
        self._refined: dict[tuple[int, int], JointState] = {}
        warm_up_filters()

    # ---------------------------------------------------------------------------------------
    # correct
    # ---------------------------------------------------------------------------------------
    def correct(self, bodies: BodySet, prediction: None = None) -> JointSet:
        """Fold one frame of body poses into every pair's filters; returns the joints and tree.

        Args:
            bodies: level 2's bodies at this frame (poses in camera0).
            prediction: unused (level 3 is the top level).

        Returns:
            The JointSet of this frame (online estimates).
        """
        self._frame, self._stamp = bodies.frame_index, bodies.stamp
        self._bodies = {b.id: b for b in bodies.bodies}
        for b in bodies.bodies:
            if b.observed:
                self._pose_history.setdefault(b.id, {})[bodies.frame_index] = (
                    np.asarray(b.pose, dtype=float),
                    np.asarray(b.pose_cov, dtype=float),
                )
        self._forget_poses(bodies)
        ids = sorted(self._bodies)
        for i, p in enumerate(ids):
            for c in ids[i + 1 :]:
                # A body out of view is no measurement: its pairs are only predicted.
                if self._bodies[p].observed and self._bodies[c].observed:
                    self._correct_pair(self._bodies[p], self._bodies[c], bodies)
        self._tree = tuple(self._build_tree(ids))
        joints = tuple(
            self._joint_state(pair, (pair.parent, pair.child) in self._tree_pairs())
            for key, pair in sorted(self._pairs.items())
            if key[0] in self._bodies and key[1] in self._bodies
        )
        self._online = JointSet(bodies.frame_index, bodies.stamp, joints, self._tree)
        self._refined = {}
        return self._online

    def _forget_poses(self, bodies: BodySet) -> None:
        """Drop the body poses no pair can take as its reference any more: a reference is at the
        first frame of one of the pair's bodies, and a body is born with a first frame at most
        ``_REFERENCE_FRAMES`` back; the poses at every first frame seen are kept."""
        self._first_frames.update(b.first_frame for b in bodies.bodies)
        oldest = bodies.frame_index - _REFERENCE_FRAMES
        for poses in self._pose_history.values():
            stale = [f for f in poses if f < oldest and f not in self._first_frames]
            for f in stale:
                del poses[f]

    def _reference(self, body: BodyState, frame: int) -> tuple[np.ndarray, np.ndarray, bool]:
        """A body's pose, covariance and whether it was measured, at a frame.

        A body not seen at that frame is taken at rest there: its pose is the identity.
        """
        poses = self._pose_history.get(body.id, {})
        rec = poses.get(frame)
        if rec is not None:
            return rec[0], rec[1], not body.static
        if not body.static and poses:
            # A body born with a trajectory that began before its first report: its frame is
            # fixed by a fit of the features tracked at that first frame, and its later poses
            # share that fit's error (a newborn drawer's degree of rotation). The reference is
            # then a measurement like the others (the floor's uncertainty), and the filters
            # estimate its offset with the joint.
            return np.eye(4), np.zeros((6, 6)), True
        return np.eye(4), np.zeros((6, 6)), False

    def _new_pair(self, p: BodyState, c: BodyState) -> _Pair:
        r = max(p.first_frame, c.first_frame)
        T_p_r, cov_p_r, meas_p = self._reference(p, r)
        T_c_r, cov_c_r, meas_c = self._reference(c, r)
        anchor = self._anchor(c)
        T_ref = se3.relative_pose(T_p_r, T_c_r) @ anchor
        cov_ref = _anchored_cov(
            se3.relative_pose_covariance(T_p_r, cov_p_r, T_c_r, cov_c_r), anchor
        )
        measured = meas_p or meas_c
        if measured:
            cov_ref = cov_ref + self._floor(6)
        prior = dict.fromkeys(JOINT_TYPES, 0.0)
        prior["disconnected"] = -self.config.disconnected_prior_nats
        return _Pair(
            parent=p.id,
            child=c.id,
            T_ref=T_ref,
            cov_ref=cov_ref,
            ref_is_measured=measured,
            filters=make_filters(self._settings, T_ref, cov_ref),
            scores=dict(prior),
            history_scores=dict(prior),
            anchor=anchor,
        )

    def _anchor(self, c: BodyState) -> np.ndarray:
        """The child's frame for its pair: its body frame moved to the centroid of its features.

        A body's frame is camera0 at its first frame, a metre or more from the part. An error
        of its rotation (a newborn's first pose, the noise of every frame) moves that origin by
        the error times the lever arm, and the joint filters take the child's position to be
        that origin's: a degree at 2 m is 35 mm of false travel across a drawer's axis. At the
        centroid the same error is a rotation only. Relative motions, axes and joint values are
        the same in either frame; a pose track's origin is already its part (no shift).
        """
        anchor = np.eye(4)
        if self.kind != "pose" or c.static:
            return anchor
        centre = np.asarray(c.centroid, dtype=float)
        if centre.shape != (3,) or not np.all(np.isfinite(centre)):
            return anchor
        anchor[:3, 3] = se3.transform_points(se3.inverse(c.pose), centre[None])[0]
        return anchor

    def _floor(self, dim: int) -> np.ndarray:
        r = np.deg2rad(self.config.rot_floor_deg) ** 2
        t = self.config.pos_floor_m**2
        return np.diag([r, r, r, t, t, t]) if dim == 6 else np.eye(3) * t

    def _measurement(
        self, pair: _Pair, p: BodyState, c: BodyState, stamp: float
    ) -> tuple[Measurement, np.ndarray, np.ndarray]:
        T_p_c = se3.relative_pose(p.pose, c.pose) @ pair.anchor
        cov_pc = _anchored_cov(
            se3.relative_pose_covariance(p.pose, p.pose_cov, c.pose, c.pose_cov), pair.anchor
        )
        D = T_p_c @ se3.inverse(pair.T_ref)
        if self.kind == "pose":
            R = cov_pc + self._floor(6)
        else:
            T = np.eye(4)
            T[:3, 3] = T_p_c[:3, 3]
            Rt = T_p_c[:3, :3]
            R = Rt @ cov_pc[3:, 3:] @ Rt.T + self._floor(3)
            T_p_c, D = T, T @ se3.inverse(_translation_only(pair.T_ref))
        R = 0.5 * (R + R.T)
        return Measurement(stamp, T_p_c, R, D), T_p_c, cov_pc

    def _correct_pair(self, p: BodyState, c: BodyState, bodies: BodySet) -> None:
        key = (p.id, c.id)
        pair = self._pairs.get(key)
        if pair is None:
            pair = self._pairs[key] = self._new_pair(p, c)
        m, T_p_c, cov_pc = self._measurement(pair, p, c, bodies.stamp)
        dt = 0.0 if pair.last_stamp is None else bodies.stamp - pair.last_stamp
        pair.history.append(m)
        pair.poses.append(T_p_c)
        pair.pose_covs.append(cov_pc)
        pair.along_joint.append(c.along_joint)
        pair.segments.append(c.segment)
        if len(pair.history) > max(self.config.max_history, 4):
            _thin(pair)
        lam = self._lambda
        lls: dict[str, float] = {}
        born: list[tuple[str, bool]] = []
        for name in ("rigid", "disconnected", "prismatic", "revolute"):
            f = pair.filters[name]
            was_initialized, restarts = f.initialized, f.n_restarts
            f.predict(dt)
            ll = f.correct(m, pair.history)
            lls[name] = lls["rigid"] if ll is None else ll
            if f.initialized and f.n_restarts > restarts:
                born.append((name, True))
            elif f.initialized and not was_initialized:
                born.append((name, False))
        if self.kind == "position":
            # A refit replaces the revolute filter's circle by the circle of the whole path so
            # far: the circle it replaces was fitted to a shorter arc, whose centre the path did
            # not fix, and its losses are not the joint's. The refitted joint resumes level with
            # the best model, as a newly started one does, and must then win by predicting
            # better (a swing of 64 deg in 31 noisy positions lost 16 nats to the free motion on
            # its first two circles and never won them back).
            refits = _refits(pair.filters["revolute"])
            if refits > pair.refits and not any(name == "revolute" for name, _ in born):
                born.append(("revolute", False))
            pair.refits = refits
        for name, ll in lls.items():
            penalty = self.config.occam_nats * _N_PARAMS[name]
            pair.scores[name] = lam * pair.scores[name] + ll - penalty
            pair.history_scores[name] += ll - penalty
        for name, restarted in born:
            # Until its motion is identifiable a joint cannot be tested against the data: the
            # motion so far was within what it could not tell from rest, and the models that
            # could describe it carry the evidence. A new joint starts level with the best of
            # them and must then win by predicting better. A restarted joint (it had lost track)
            # starts below the free motion, so that a free motion does not flicker through joints.
            # The whole-history score does not forgive a restart: a joint that lost track of a
            # free motion and restarted on its last still frames would otherwise enter the tree
            # (the free box at rest after 300 frames was called revolute).
            for scores in (pair.scores, pair.history_scores):
                if restarted and scores is pair.history_scores:
                    continue
                if restarted:
                    start = scores["disconnected"] - self.config.restart_margin_nats
                else:
                    start = max(v for n, v in scores.items() if n != name)
                scores[name] = max(scores[name], start)
        if self.kind == "position" and not self._eligible(pair, "revolute", m):
            # With positions only, a circle's centre is not identifiable before its arc sweeps
            # ``min_arc_deg``: until then the revolute filter cannot be tested against the data
            # (its early circle mispredicts), so it is held level with the best other model, as
            # a newly started joint is, and must then win by predicting better.
            for scores in (pair.scores, pair.history_scores):
                best = max(v for n, v in scores.items() if n != "revolute")
                scores["revolute"] = max(scores["revolute"], best)
        for scores in (pair.scores, pair.history_scores):
            top = max(scores.values())
            for name in scores:
                scores[name] -= top
        pair.last_stamp = bodies.stamp
        pair.last_frame = bodies.frame_index
        # both posteriors weigh the same evidence: the eligibilities are taken once
        eligible = (self._eligible(pair, "prismatic", m), self._eligible(pair, "revolute", m))
        pair.probabilities = self._posterior(pair.scores, eligible)
        pair.history_probabilities = self._posterior(pair.history_scores, eligible)
        # A tie changes nothing: a joint started level with the best model has not yet
        # predicted better than it (the order of JOINT_TYPES would otherwise hand it the type).
        top = max(pair.probabilities.values())
        if pair.probabilities.get(pair.type, 0.0) < top:
            pair.type = max(JOINT_TYPES, key=lambda n: pair.probabilities[n])

    def _eligible(self, pair: _Pair, name: str, m: Measurement) -> bool:
        """Whether a joint's observed range is clearly above the noise (see module docstring)."""
        cfg = self.config
        lo, hi = pair.filters[name].evidence_range
        span = hi - lo
        if name == "prismatic":
            sp = float(np.sqrt(np.trace(m.R[-3:, -3:]) / 3.0))
            if span < max(cfg.min_travel_m, cfg.eligible_sigmas * sp):
                return False
            if self.kind == "pose":
                # A slide does not rotate: clear evidence of rotation rules it out. The recent
                # rotations are summarised by their coordinate-wise median, which a single
                # orientation flip among them does not move (the median of their angles it does).
                sr = float(np.sqrt((np.trace(m.R[:3, :3]) + np.trace(pair.cov_ref[:3, :3])) / 3))
                w = np.array([se3.log(h.D)[:3] for h in pair.history[-5:]])
                angle = float(np.linalg.norm(np.median(w, axis=0)))
                return bool(angle < cfg.eligible_sigmas * sr)
            # With positions only, a path that curves significantly (the revolute filter's circle
            # fit beat a line) over a sweep of ``min_arc_deg`` is not a slide either.
            return not self._eligible(pair, "revolute", m)
        if self.kind == "pose":
            sr = float(np.sqrt(np.trace(m.R[:3, :3]) / 3.0))
            return span >= max(np.deg2rad(cfg.min_angle_deg), cfg.eligible_sigmas * sr)
        min_arc = np.deg2rad(cfg.min_arc_deg)
        return pair.filters[name].initialized and span >= min_arc and self._arc(pair) >= min_arc

    def _arc(self, pair: _Pair) -> float:
        """Swept angle (rad) of a circle fitted to the pair's whole path (positions only).

        The revolute filter's own circle comes from the path when it was last fitted and may be
        stale (a drawer's first 20 cm fit a circle of 2 m that its 45 cm do not); refitted every
        few measurements. Zero while the path does not curve significantly (the circle's gain
        over a line, as in the revolute filter's initialisation).
        """
        n = len(pair.history)
        if pair.arc is None or n - pair.arc[0] >= _ARC_REFIT_EVERY:
            pts = np.array([h.x for h in pair.history])
            sp2 = float(np.trace(pair.history[-1].R) / 3.0)
            gain, (_, _, _, ang, _) = circle_gain(pts, sp2)
            significant = gain >= chi2_threshold(self.config.curvature_sigmas, 2)
            sweep = float(np.ptp(ang)) if significant else 0.0
            pair.arc = (n, sweep)
        return pair.arc[1]

    def _posterior(
        self, scores: dict[str, float], eligible: tuple[bool, bool]
    ) -> dict[str, float]:
        """Model probabilities from their scores; ``eligible``: whether the prismatic and the
        revolute joint's observed ranges are clear of the noise (``_eligible``)."""
        eff = dict(scores)
        margin = self.config.ineligible_margin_nats
        if not eligible[0]:
            eff["prismatic"] = min(eff["prismatic"], eff["rigid"] - margin)
        if not eligible[1]:
            simpler = max(eff["rigid"], eff["prismatic"])
            eff["revolute"] = min(eff["revolute"], simpler - margin)
        top = max(eff.values())
        w = {n: float(np.exp(v - top)) for n, v in eff.items()}
        total = sum(w.values())
        return {n: w[n] / total for n in JOINT_TYPES}

    # ---------------------------------------------------------------------------------------
    # tree
    # ---------------------------------------------------------------------------------------
    def _build_tree(self, ids: list[int]) -> list[tuple[int, int]]:
        costs: dict[tuple[int, int], float] = {}
        for (p, c), pair in self._pairs.items():
            if p not in self._bodies or c not in self._bodies:
                continue
            # A part lost from view hangs from the static body by the joint it was lost with:
            # the bodies still tracked are not hung from its held pose.
            if p != 0 and not (self._bodies[p].in_view and self._bodies[c].in_view):
                continue
            hp = pair.history_probabilities
            best = max((n for n in JOINT_TYPES if n != "disconnected"), key=lambda n: hp[n])
            if hp["disconnected"] > hp[best]:
                continue
            costs[(p, c)] = float(-np.log(max(hp[best], 1e-300)))
        return kinematic_tree(ids, costs, tie=self.config.tree_tie_nats, root=0)

    def _tree_pairs(self) -> set[tuple[int, int]]:
        return {(min(e), max(e)) for e in self._tree}

    # ---------------------------------------------------------------------------------------
    # reporting
    # ---------------------------------------------------------------------------------------
    def _joint_state(self, pair: _Pair, in_tree: bool) -> JointState:
        jtype = pair.type
        p_body = self._bodies[pair.parent]
        c_body = self._bodies[pair.child]
        T_c0_p = p_body.pose
        R_c0_p = T_c0_p[:3, :3]
        centroid = np.asarray(c_body.centroid, dtype=float)
        if jtype not in ("prismatic", "revolute"):
            return JointState(
                pair.parent, pair.child, jtype, dict(pair.probabilities), in_tree=in_tree
            )
        f = _estimate(pair.filters[jtype])
        assert isinstance(f, (PrismaticFilter, RevoluteFilter))
        axis = R_c0_p @ f.axis
        value, rate = f.value, f.rate
        lo, hi = f.value_range
        if value < 0:
            axis, value, rate, lo, hi = -axis, -value, -rate, -hi, -lo
        axis_std = float(np.rad2deg(f.axis_std()))
        if isinstance(f, RevoluteFilter):
            pt = se3.transform_points(T_c0_p, f.point[None])[0]
            point = nearest_point_on_line(pt, axis, centroid)
            point_std = float(f.point_std())
        else:
            point = centroid
            point_std = float(np.sqrt(np.trace(pair.history[-1].R[-3:, -3:]) / 3.0))
        return JointState(
            parent=pair.parent,
            child=pair.child,
            type=jtype,
            probabilities=dict(pair.probabilities),
            in_tree=in_tree,
            axis=axis,
            point=point,
            value=float(value),
            rate=float(rate),
            range=(float(lo), float(hi)),
            axis_std_deg=axis_std,
            point_std_m=point_std,
        )

    def online_joints(self) -> JointSet:
        """The latest online JointSet (the filters' own estimates)."""
        return self._online

    def pair_probabilities(
        self, parent: int, child: int, whole_history: bool = False
    ) -> dict[str, float]:
        """Model posterior of a pair (bounded memory, or over its whole history)."""
        pair = self._pairs[(parent, child)]
        return dict(pair.history_probabilities if whole_history else pair.probabilities)

    # ---------------------------------------------------------------------------------------
    # predict
    # ---------------------------------------------------------------------------------------
    def predict(self, stamp: float, prediction: None = None) -> BodyPrediction:
        """Kinematic prediction of every tree child's pose at ``stamp`` (level 2's hypothesis).

        A child's pose is its parent's predicted pose (the identity for body 0, the kinematic
        prediction for a parent that is itself a tree child, else the parent's constant-velocity
        prediction) composed with the current relative pose advanced along the joint by
        ``q_dot * dt`` (unchanged for rigid joints). ``prediction`` is unused (level 3 is the top
        level).

        Returns:
            The predicted poses ``T_c0_b`` (4, 4) and covariances (6, 6, body frame).
        """
        poses: dict[int, np.ndarray] = {}
        covs: dict[int, np.ndarray] = {}
        generators: dict[int, np.ndarray] = {}
        if self.kind != "pose":
            return BodyPrediction(stamp, poses, covs)
        dt = stamp - self._stamp
        for parent, child in self._tree:
            pair = self._pairs.get((min(parent, child), max(parent, child)))
            if pair is None or not pair.poses:
                continue
            T_w_par, cov_par = self._predicted_parent(parent, dt, poses, covs)
            # A pair last measured before the last frame (a body out of view) is advanced from
            # its last measurement.
            since = dt if pair.last_stamp is None else stamp - pair.last_stamp
            T_p_c, cov_pc, g, var_step = self._advance(pair, since)
            # back from the pair's child frame (at the centroid) to the child's body frame
            T_p_c = T_p_c @ se3.inverse(pair.anchor)
            cov_pc = _anchored_cov(cov_pc, se3.inverse(pair.anchor))
            # Joint increment covariance: a left perturbation along g in the pair's parent
            # frame, carried to the pair's child frame.
            Ad_cp = se3.adjoint(se3.inverse(T_p_c))
            cov_step = Ad_cp @ (np.outer(g, g) * var_step) @ Ad_cp.T
            if parent == pair.parent:
                T_pred = T_w_par @ T_p_c
                cov = Ad_cp @ cov_par @ Ad_cp.T + cov_pc + cov_step
            else:
                # The tree runs against the pair's orientation: the tree child is the pair parent.
                T_c_p = se3.inverse(T_p_c)
                T_pred = T_w_par @ T_c_p
                Ad_pc = se3.adjoint(T_p_c)
                cov = Ad_pc @ (cov_par + cov_pc + cov_step) @ Ad_pc.T
            poses[child] = T_pred
            covs[child] = 0.5 * (cov + cov.T)
            parent_body = self._bodies.get(parent)
            static_parent = parent_body is not None and parent_body.static
            if parent == pair.parent and static_parent and np.any(g):
                generators[child] = g
        return BodyPrediction(stamp, poses, covs, generators)

    def _predicted_parent(
        self,
        parent: int,
        dt: float,
        poses: dict[int, np.ndarray],
        covs: dict[int, np.ndarray],
    ) -> tuple[np.ndarray, np.ndarray]:
        if parent in poses:
            return poses[parent], covs[parent]
        body = self._bodies.get(parent)
        if body is None or body.static or parent == 0:
            return np.eye(4), np.zeros((6, 6))
        step = np.asarray(body.twist, dtype=float) * dt
        return body.pose @ se3.exp(step), body.pose_cov + body.twist_cov * dt**2

    def _advance(
        self, pair: _Pair, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Relative pose of the pair advanced by dt along its joint: (T_p_c, cov, g, var)."""
        T_p_c, cov_pc = pair.poses[-1], pair.pose_covs[-1]
        model = pair.filters.get(pair.type)
        f = None if model is None else _estimate(model)
        g = np.zeros(6)
        var = 0.0
        if pair.type in ("prismatic", "revolute") and f is not None and f.initialized:
            if isinstance(f, PrismaticFilter):
                g = np.concatenate([np.zeros(3), f.axis])
            elif isinstance(f, RevoluteFilter):
                g = np.concatenate([f.axis, cross(f.point, f.axis)])
            step = f.rate * dt
            T_p_c = se3.exp(g * step) @ T_p_c
            assert f.ekf is not None
            var = f.rate_var * dt**2
        return T_p_c, cov_pc, g, var

    # ---------------------------------------------------------------------------------------
    # refinement
    # ---------------------------------------------------------------------------------------
    def refine(self) -> JointSet:
        """Batch-refine every prismatic or revolute tree joint over all its relative poses.

        Uses gtsam (``omip_py.models.refine``). The online estimates stay available through
        ``online_joints()``.

        Returns:
            The JointSet of the last frame with the refined joints in place of the online ones.
        """
        from omip_py.models.refine import refine_joint

        out = []
        for js in self._online.joints:
            pair = self._pairs[(js.parent, js.child)]
            if not js.in_tree or js.type not in ("prismatic", "revolute"):
                out.append(js)
                continue
            f = _estimate(pair.filters[js.type])
            values0 = np.array([_value_of(f, m) for m in pair.history])
            if self.kind == "pose":
                meas = np.array(pair.poses)
                covs = np.array(
                    [cov + self._floor(6) for cov in pair.pose_covs]
                )
                covs = _without_joint_free_directions(
                    covs, meas, np.array(pair.along_joint, dtype=bool), js.type,
                    f.axis, getattr(f, "point", np.zeros(3)),  # type: ignore[attr-defined]
                )
                ref = pair.T_ref
            else:
                meas = np.array([m.x for m in pair.history])
                covs = np.array([m.R for m in pair.history])
                ref = pair.T_ref[:3, 3]
            # The measurements the online gate rejected are outliers for the refinement too.
            keep = ~np.array(f.rejected[-len(meas):], dtype=bool)
            if keep.sum() < max(3, len(meas) // 2):
                keep[:] = True
            # poses after a body's registration along its joint share that moment's offset
            seg_ids = {sg: n for n, sg in enumerate(dict.fromkeys(pair.segments))}
            segments = np.array([seg_ids[sg] for sg in pair.segments], dtype=int)
            res = refine_joint(
                js.type,
                meas[keep],
                covs[keep],
                ref,
                ref_cov=pair.cov_ref if self.kind == "pose" else _position_cov(pair),
                axis0=f.axis,  # type: ignore[attr-defined]
                point0=getattr(f, "point", np.zeros(3)),
                values0=values0[keep],
                huber_k=self.config.refine_huber_k,
                max_iterations=self.config.refine_max_iterations,
                segments=segments[keep] if self.kind == "pose" else None,
            )
            out.append(self._refined_state(js, pair, res))
        refined = JointSet(self._online.frame_index, self._online.stamp, tuple(out), self._tree)
        self._refined = {(j.parent, j.child): j for j in out}
        return refined

    def _refined_state(self, js: JointState, pair: _Pair, res: RefineResult) -> JointState:
        T_c0_p = self._bodies[pair.parent].pose
        axis = T_c0_p[:3, :3] @ res.axis
        values = res.values
        value = float(values[-1])
        lo, hi = float(min(values.min(), 0.0)), float(max(values.max(), 0.0))
        if value < 0:
            axis, value, lo, hi = -axis, -value, -hi, -lo
        centroid = np.asarray(self._bodies[pair.child].centroid, dtype=float)
        if js.type == "revolute":
            pt = se3.transform_points(T_c0_p, res.point[None])[0]
            point = nearest_point_on_line(pt, axis, centroid)
        else:
            point = centroid
        return JointState(
            parent=js.parent,
            child=js.child,
            type=js.type,
            probabilities=dict(js.probabilities),
            axis=axis,
            point=point,
            value=value,
            rate=js.rate,
            range=(lo, hi),
            axis_std_deg=float(np.rad2deg(res.axis_std)),
            point_std_m=float(res.point_std) if js.type == "revolute" else js.point_std_m,
            in_tree=js.in_tree,
        )


#: Variance (rad^2 and m^2) given to a pose measured along its joint only off that joint: the
#: refinement takes its joint value from it and nothing about the axis.
_OFF_JOINT_VAR = 1e2


def _without_joint_free_directions(
    covs: np.ndarray, poses: np.ndarray, along: np.ndarray, joint_type: str,
    axis: np.ndarray, point: np.ndarray,
) -> np.ndarray:
    """The covariances (N, 6, 6) of relative poses (N, 4, 4), those measured along the joint only
    (``along`` (N,)) widened off the joint by ``_OFF_JOINT_VAR``.

    Level 2 measures a body whose features in view cannot fix its pose along its joint only: off
    the joint such a pose is the joint level's own prediction, and taken at its covariance it
    would hold the refined axis where the online filter had it.
    """
    out = np.array(covs, dtype=float)
    if not along.any():
        return out
    a = np.asarray(axis, dtype=float)
    xi = revolute_twist(a, np.asarray(point, dtype=float), 1.0) if joint_type == "revolute" \
        else prismatic_twist(a, 1.0)
    for i in np.flatnonzero(along):
        u = se3.adjoint(se3.inverse(poses[i])) @ xi
        u /= np.linalg.norm(u)
        out[i] += _OFF_JOINT_VAR * (np.eye(6) - np.outer(u, u))
    return out


def _thin(pair: _Pair) -> None:
    """Keep every other measurement of the older half of a pair's history (its poses alike):
    the recent motion stays whole, the early motion stays represented."""
    n = len(pair.history)
    half = n // 2
    keep = list(range(0, half, 2)) + list(range(half, n))
    pair.history = [pair.history[i] for i in keep]
    pair.poses = [pair.poses[i] for i in keep]
    pair.pose_covs = [pair.pose_covs[i] for i in keep]
    pair.along_joint = [pair.along_joint[i] for i in keep]
    pair.segments = [pair.segments[i] for i in keep]
    pair.arc = None
    # each filter's outlier flags end with the latest measurement, as the history does
    members = [
        f for model in pair.filters.values()
        for f in (model.members if isinstance(model, FilterBank) else [model])
    ]
    for f in members:
        flags = f.rejected[-n:]
        lead = n - len(flags)
        f.rejected = [flags[i - lead] for i in keep if i >= lead]


def _refits(model: JointFilter | FilterBank) -> int:
    """Circle refits of a revolute model's filters (the most among a bank's members)."""
    members = model.members if isinstance(model, FilterBank) else [model]
    return max(getattr(f, "n_refits", 0) for f in members)


def _estimate(model: JointFilter | FilterBank) -> JointFilter:
    """The filter whose estimates are a model's (a bank's member of largest weight)."""
    return model.best if isinstance(model, FilterBank) else model


def _position_cov(pair: _Pair) -> np.ndarray:
    R = pair.T_ref[:3, :3]
    return R @ pair.cov_ref[3:, 3:] @ R.T


def _anchored_cov(cov: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """A pose covariance (6, 6, right perturbation in frame c) carried to the frame
    ``c @ anchor``: ``T A Exp(x') = T Exp(x) A``, so ``x' = Ad(A^-1) x``."""
    Ad = se3.adjoint(se3.inverse(anchor))
    out = Ad @ cov @ Ad.T
    return 0.5 * (out + out.T)


def _translation_only(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = T[:3, 3]
    return out


def _value_of(f: JointFilter, m: Measurement) -> float:
    """The joint value that best explains one measurement under the filter's current geometry."""
    if isinstance(f, PrismaticFilter):
        return float(np.dot(m.x - f.T_ref0[:3, 3], f.axis))
    assert isinstance(f, RevoluteFilter)
    if f.settings.kind == "pose":
        w = se3.log(m.D)[:3]
        return float(np.dot(w, f.axis))
    a, p = f.axis, f.point
    u0 = f.x_ref - p
    u1 = m.x - p
    u0 = u0 - np.dot(u0, a) * a
    u1 = u1 - np.dot(u1, a) * a
    return float(np.arctan2(np.dot(cross(u0, u1), a), np.dot(u0, u1)))


# -------------------------------------------------------------------------------------------
# pose tracks
# -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrackEstimate:
    """Level 3 run over a pose track of one part (body 1) relative to a fixed reference (body 0).

    Attributes:
        joint_sets: the online JointSet after every pose (N,).
        online: the online estimate of the joint (0, 1) after the last pose.
        refined: its batch-refined estimate (None when not refined or not a prismatic/revolute
            joint).
        positions_only: True for a 3-DoF track.
        noise: (rotation std rad, position std m) used as the measurement noise.
        stamps: the stamps used (N,).
    """

    joint_sets: tuple[JointSet, ...]
    online: JointState
    refined: JointState | None
    positions_only: bool
    noise: tuple[float, float]
    stamps: np.ndarray


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def track_poses(track: np.ndarray) -> np.ndarray:
    """Poses (N, 4, 4) of track rows (N, 3) ``x y z`` or (N, 7) ``x y z qx qy qz qw``.

    Raises:
        InputError: a quaternion is zero (names the pose).
    """
    track = np.asarray(track, dtype=float)
    n = track.shape[0]
    poses = np.repeat(np.eye(4)[None], n, axis=0)
    poses[:, :3, 3] = track[:, :3]
    if track.shape[1] >= 7:
        qn = np.linalg.norm(track[:, 3:7], axis=1)
        if np.any(qn < 1e-9):
            bad = int(np.argmax(qn < 1e-9))
            raise InputError(f"pose {bad + 1} of the track has a zero quaternion")
        for k in range(n):
            poses[k, :3, :3] = _quat_to_matrix(track[k, 3:7])
    return poses


def track_noise(poses: np.ndarray, positions_only: bool) -> tuple[float, float]:
    """Robust per-axis noise (rotation rad, position m) of a track from its second differences.

    For a smooth motion sampled densely, ``x[k+1] - 2 x[k] + x[k-1]`` is dominated by the noise
    (std ``sqrt(6)`` times the per-sample std); the median absolute deviation ignores outliers.

    Args:
        poses: (N, 4, 4) poses (positions-only tracks have identity rotations).
    """
    t = poses[:, :3, 3]
    if len(t) < 3:
        return 0.0, 0.0
    d2 = t[2:] - 2 * t[1:-1] + t[:-2]
    sp = float(1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0))) / np.sqrt(6.0))
    sr = 0.0
    if not positions_only:
        w = np.array([se3.log(poses[k - 1] @ se3.inverse(poses[k]))[:3] for k in range(1, len(t))])
        dw = w[1:] - w[:-1]
        sr = float(1.4826 * np.median(np.abs(dw - np.median(dw, axis=0))) / np.sqrt(6.0))
    return sr, sp


def estimate_track(
    track: np.ndarray,
    stamps: np.ndarray | None = None,
    config: JointsConfig | None = None,
    refine: bool | None = None,
) -> TrackEstimate:
    """Estimate the joint of a part from a track of its poses or positions.

    The track's first pose is the reference; the measurement noise is estimated from the track
    (``track_noise``) and floored by ``rot_floor_deg`` / ``pos_floor_m``.

    Args:
        track: (N, 3) positions ``x y z`` or (N, 7) poses ``x y z qx qy qz qw``, N >= 3.
        stamps: (N,) increasing times (s); None for ``1 / track_rate_hz`` spacing.
        config: the level's settings.
        refine: batch-refine the joint (defaults to ``config.refine``).

    Returns:
        The TrackEstimate.

    Raises:
        InputError: too few poses, wrong column count, non-finite values, stamps not increasing.
    """
    config = config or JointsConfig()
    refine = config.refine if refine is None else refine
    # A track carries no covariance: its noise is estimated from the track, above its own floor.
    config = dataclasses.replace(
        config, rot_floor_deg=config.track_rot_floor_deg, pos_floor_m=config.track_pos_floor_m
    )
    track = np.asarray(track, dtype=float)
    if track.ndim != 2 or track.shape[1] not in (3, 7):
        raise InputError(f"a pose track has 3 or 7 columns per pose, got shape {track.shape}")
    n = track.shape[0]
    if n < 3:
        raise InputError(f"a pose track needs at least 3 poses, got {n}")
    if not np.all(np.isfinite(track)):
        raise InputError("the pose track holds non-finite values (nan or inf)")
    if stamps is None:
        stamps = np.arange(n) / config.track_rate_hz
    stamps = np.asarray(stamps, dtype=float)
    if stamps.shape != (n,) or np.any(np.diff(stamps) <= 0):
        raise InputError("the pose track's timestamps must increase strictly, one per pose")
    positions_only = track.shape[1] == 3
    poses = track_poses(track)
    sr, sp = track_noise(poses, positions_only)
    sr = max(sr, np.deg2rad(config.rot_floor_deg))
    sp = max(sp, config.pos_floor_m)
    # The floor is then added by the level on top of the body covariance; give the body the
    # part of the noise above the floor.
    cov = np.diag(
        [max(sr**2 - np.deg2rad(config.rot_floor_deg) ** 2, 0.0)] * 3
        + [max(sp**2 - config.pos_floor_m**2, 0.0)] * 3
    )
    cov = cov + np.eye(6) * 1e-12
    level = JointLevel(config, positions_only=positions_only)
    ref = _static_body()
    sets = []
    for k in range(n):
        part = BodyState(
            id=1,
            pose=poses[k],
            twist=np.zeros(6),
            pose_cov=cov,
            twist_cov=np.zeros((6, 6)),
            feature_ids=np.zeros(0, np.int64),
            centroid=poses[k, :3, 3].copy(),
            first_frame=0,
        )
        sets.append(level.correct(BodySet(k, float(stamps[k]), np.eye(4), (ref, part))))
    online = sets[-1].joints[0]
    refined = None
    if refine and online.type in ("prismatic", "revolute"):
        refined = level.refine().joints[0]
    return TrackEstimate(tuple(sets), online, refined, positions_only, (sr, sp), stamps)


def _static_body() -> BodyState:
    return BodyState(
        id=0,
        pose=np.eye(4),
        twist=np.zeros(6),
        pose_cov=np.zeros((6, 6)),
        twist_cov=np.zeros((6, 6)),
        feature_ids=np.zeros(0, np.int64),
        centroid=np.zeros(3),
        first_frame=0,
        static=True,
    )
