"""Which body each feature belongs to: the members of a body, and the features that join or
leave the moving bodies by how well each body's motion explains their recent tracks."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from omip_py.config import RigidBodiesConfig
from omip_py.levels.ids import isin_ids
from omip_py.levels.rigid_bodies_birth import link_distance
from omip_py.levels.rigid_bodies_tracks import (
    FeatureHistory,
    assign_gate,
    information,
    track_chi2,
    trailing_runs,
    window_chi2,
)
from omip_py.models import se3

if TYPE_CHECKING:
    from omip_py.levels.rigid_bodies_tracking import Body

__all__ = [
    "STATIC_BODY",
    "Members",
    "assign_free",
    "explaining_body",
    "join",
    "join_along_joint",
    "joint_motion",
    "near_members",
    "on_resting_surface",
    "review_members",
    "track_ratios",
]

STATIC_BODY = 0

FreedFrom = dict[int, tuple[int, int]]
"""Feature id -> (the body it left, the frame from which it is free)."""


@dataclass
class Members:
    """The features supporting one body: ids (K,), body-frame coordinates (K, 3), observation
    counts (K,) and consecutive frames outside the gate (K,)."""

    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    points_b: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    nobs: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    misses: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return len(self.ids)

    def keep(self, mask: np.ndarray) -> np.ndarray:
        """Keep the members where mask is True; returns the ids dropped."""
        dropped = self.ids[~mask]
        self.ids, self.points_b = self.ids[mask], self.points_b[mask]
        self.nobs, self.misses = self.nobs[mask], self.misses[mask]
        return dropped

    def add(self, ids: np.ndarray, points_b: np.ndarray) -> None:
        """Add members: ids (K,) at body-frame coordinates (K, 3), observed once."""
        self.ids = np.concatenate([self.ids, np.asarray(ids, np.int64)])
        self.points_b = np.concatenate([self.points_b, points_b])
        self.nobs = np.concatenate([self.nobs, np.ones(len(ids), np.int64)])
        self.misses = np.concatenate([self.misses, np.zeros(len(ids), np.int64)])

    def observe(self, inliers: np.ndarray, points_b: np.ndarray, memory: int) -> None:
        """Fold the inliers' new body-frame coordinates (K, 3) into the means of their first
        ``memory`` observations. The mean then stays fixed: a mean that kept adapting would follow
        a feature that slowly leaves its body, and the body (the camera pose, for the static one)
        would be dragged along with it."""
        w = np.where(inliers & (self.nobs < memory), 1.0 / (self.nobs + 1), 0.0)[:, None]
        self.points_b = self.points_b + w * (points_b - self.points_b)
        self.nobs = np.where(inliers, self.nobs + 1, self.nobs)
        self.misses = np.where(inliers, 0, self.misses + 1)


def assign_free(
    free: np.ndarray,
    static: Members,
    bodies: Sequence[Body],
    history: FeatureHistory,
    freed_from: FreedFrom,
    config: RigidBodiesConfig,
    in_front: Callable[[np.ndarray], np.ndarray] | None = None,
) -> None:
    """Free features (ids (M,)) whose recent track a body's motion explains join that body
    (``in_front``: see ``explaining_body``)."""
    if len(free) == 0 or len(history.frames) < config.assign_window:
        return
    frames, pts, covs = history.tracks(free)
    run = trailing_runs(~np.isnan(pts[..., 0]))
    owner = explaining_body(bodies, free, frames, pts, covs, run, freed_from, config, static,
                            in_front)
    for body_id in sorted({int(o) for o in owner if o >= 0}):
        sel = owner == body_id
        L = int(run[sel].min())
        join(body_id, free[sel], frames[-L:], pts[-L:, sel], static, bodies)


def explaining_body(
    bodies: Sequence[Body],
    ids: np.ndarray,
    frames: list[int],
    pts: np.ndarray,
    covs: np.ndarray,
    run: np.ndarray,
    freed_from: FreedFrom,
    config: RigidBodiesConfig,
    static: Members | None = None,
    in_front: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """The body that explains each feature's track, or -1.

    The track chi-square (``track_ratios``), relative to its gate, must pass, and the
    second-best body must do ``assign_margin`` times worse. A track that the static body and a
    resting body explain alike (both still) goes to the resting body when the feature lies on
    the surface that body has held and ``assign_margin`` times farther from every feature of the
    static body (``static``, ``on_resting_surface``): a part that has stopped keeps the features
    detected on it since.

    Args:
        bodies: the moving bodies.
        ids: feature ids (M,).
        frames: frame indices (W,) of the tracks.
        pts, covs: tracks (W, M, 3) and covariances (W, M, 3, 3) in camera0 (NaN: unseen).
        run: frames (M,) each feature has been seen without a break, up to the last.
        freed_from: where each freed feature came from, and when.
        config: the level's settings.
        static: the static body's members (for the resting-body tie), or None.
        in_front: which points (M, 3) in camera0 lie in front of the static scene's first
            surface (``levels/free_space.py``); the static body does not explain those.

    Returns:
        Owner body id (M,) or -1.
    """
    c = config
    ids_of, ratio = track_ratios(bodies, ids, frames, pts, covs, run, c)
    ahead = in_front(pts[-1]) if in_front is not None else np.zeros(len(ids), bool)
    recent = np.array([freed_from.get(int(i), (-1, -(10**9))) for i in ids.tolist()])
    by_id = {b.id: b for b in bodies}
    for row, body_id in enumerate(ids_of.tolist()):
        barred = (recent[:, 0] == body_id) & (recent[:, 1] > frames[-1] - c.assign_window)
        if body_id != STATIC_BODY:
            barred |= ~near_members(by_id[body_id], pts[-1], c)
        else:
            barred |= ahead
        ratio[row, barred] = np.inf
    order = np.argsort(ratio, axis=0)
    cols = np.arange(len(ids))
    best = ratio[order[0], cols]
    second = ratio[order[1], cols] if len(ids_of) > 1 else np.full(len(ids), np.inf)
    # A track that two bodies explain about equally well (both still, or moving alike over the
    # window) stays free until their motions tell them apart.
    ok = (best < 1.0) & (second > c.assign_margin * best)
    owner = np.where(ok, ids_of[order[0]], -1)
    if static is not None and len(ids_of) > 1:
        first, other = ids_of[order[0]], ids_of[order[1]]
        tie = ~ok & (best < 1.0) & (second < 1.0)
        tie &= (first == STATIC_BODY) | (other == STATIC_BODY)
        resting = np.where(first == STATIC_BODY, other, first)
        for body_id in sorted(set(resting[tie].tolist())):
            sel = np.flatnonzero(tie & (resting == body_id))
            on = on_resting_surface(by_id[body_id], static, pts[-1, sel], c)
            owner[sel[on]] = body_id
    owner[_near_unborn_motion(ids, pts[-1], run, recent, frames[-1], owner, c)] = -1
    return owner


def _near_unborn_motion(
    ids: np.ndarray,
    points: np.ndarray,
    run: np.ndarray,
    recent: np.ndarray,
    frame: int,
    owner: np.ndarray,
    config: RigidBodiesConfig,
) -> np.ndarray:
    """Mask (M,) of the features the static body would take that lie among features which left
    it lately and have no body yet (a part that started to move, before its birth), on a track
    shorter than ``assign_max_window``.

    A few frames of a slow motion along the depth axis (a drawer pulled towards the camera) are
    within the noise of staying put; with no moving body to compare with, the static body would
    take the features detected on the part once it was seen moving, and hold them (and the
    camera with them) until they had moved out of its gate. Such a feature stays free until its
    track is long enough to tell, or a body born of its neighbours explains it.
    """
    c = config
    left = (recent[:, 0] == STATIC_BODY) & (recent[:, 1] > frame - c.assign_max_window)
    left &= owner == -1
    asks = (owner == STATIC_BODY) & (run < c.assign_max_window)
    out = np.zeros(len(ids), bool)
    if not left.any() or not asks.any():
        return out
    seen = np.isfinite(points[:, 0])
    movers = points[left & seen]
    if len(movers) == 0:
        return out
    d, _ = cKDTree(movers).query(np.nan_to_num(points[asks], nan=1e9), k=1)
    out[np.flatnonzero(asks)[d <= c.link_m]] = True
    return out


def on_resting_surface(body: Body, static: Members, points: np.ndarray,
                       config: RigidBodiesConfig) -> np.ndarray:
    """Mask (M,) of the points (M, 3) in camera0 that lie on the surface ``body`` has held
    (``near_members``) and ``assign_margin`` times farther from every member of the static body:
    where a resting part and the static scene both explain a still track, where the point lies
    decides."""
    d_body, link = _surface_distance(body, points, config)
    if len(static.points_b) and len(points):
        d_static, _ = cKDTree(static.points_b).query(np.nan_to_num(points, nan=1e9), k=1)
    else:
        d_static = np.full(len(points), np.inf)
    return (d_body <= link) & (d_static > config.assign_margin * d_body)


def _surface_distance(body: Body, points: np.ndarray, config: RigidBodiesConfig
                      ) -> tuple[np.ndarray, float]:
    """Distance (M,) of the points (M, 3) in camera0 to the nearest of the body's members and
    held surface points (where its pose puts them; inf for a body that holds none), and the
    body's link distance."""
    surface = np.concatenate([body.members.points_b, body.surface])
    if len(surface) == 0 or len(points) == 0:
        return np.full(len(points), np.inf), config.link_m
    where = se3.transform_points(body.est.pose, surface)
    d, _ = cKDTree(where).query(np.nan_to_num(points, nan=1e9), k=1)
    return d, link_distance(surface, config)


def near_members(body: Body, points: np.ndarray, config: RigidBodiesConfig) -> np.ndarray:
    """Mask (M,) of the points (M, 3) in camera0 now within ``link_m`` of one of the body's
    features or of the surface it has held (where its pose puts them), or ``link_spacing`` times
    their spacing: a part whose first features turned out of view is recognised by where they
    were, and a large part that holds a few features now is still looked for all over."""
    d, link = _surface_distance(body, points, config)
    return d <= link


def track_ratios(
    bodies: Sequence[Body],
    ids: np.ndarray,
    frames: list[int],
    pts: np.ndarray,
    covs: np.ndarray,
    run: np.ndarray,
    config: RigidBodiesConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """How well every body (the static one first) explains each feature's recent track.

    Each body is tested over the feature's track since the first frame of the body's tracked
    trajectory (``Body.tracked_from`` where it starts later than its first frame; at most
    ``assign_max_window`` frames, at least ``assign_window``): a long window tells apart parts
    that move alike for a few frames.

    Returns:
        The body ids (B,) and the track chi-square over its gate (B, M): below 1 the body
        explains the track (inf: track too short to tell).
    """
    c = config
    candidates: list[tuple[int, int]] = [(STATIC_BODY, -(10**9))]
    candidates += [(b.id, max(b.first_frame, b.tracked_from)) for b in bodies]
    by_id = {b.id: b for b in bodies}
    ratio = np.full((len(candidates), len(ids)), np.inf)
    info: np.ndarray | None = None
    for row, (body_id, first) in enumerate(candidates):
        since = sum(1 for f in frames if f >= first)
        L = np.minimum(np.minimum(run, since), c.assign_max_window)
        sel = np.flatnonzero(L >= c.assign_window)
        if sel.size == 0:
            continue
        if info is None:
            info = information(covs, c.feature_model_std_m)
        longest = int(L[sel].max())
        window = frames[-longest:]
        if body_id == STATIC_BODY:
            poses = np.tile(np.eye(4), (longest, 1, 1))
        else:
            poses = np.stack([by_id[body_id].pose_at(f) for f in window])
        chi = window_chi2(poses, pts[-longest:, sel], info[-longest:, sel], L[sel])
        gates = {n: assign_gate(n, c.assign_confidence) for n in np.unique(L[sel]).tolist()}
        ratio[row, sel] = chi / np.array([gates[n] for n in L[sel].tolist()])
    return np.array([body_id for body_id, _ in candidates]), ratio


def review_members(
    bodies: Sequence[Body], history: FeatureHistory, config: RigidBodiesConfig
) -> list[tuple[int, np.ndarray]]:
    """Free the members of moving bodies whose recent track their body no longer explains, or
    another body explains ``assign_margin`` times better: features of a neighbouring part
    that moved alike when the body was born, and leave it only slowly.

    Returns:
        (body id, the ids freed from it) for every body that lost members.
    """
    if not bodies or len(history.frames) < config.assign_window:
        return []
    ids = np.concatenate([b.members.ids for b in bodies])
    if len(ids) == 0:
        return []
    owner = np.concatenate([np.full(len(b.members), b.id) for b in bodies])
    # no window is longer than assign_max_window frames: the older ones are not gathered
    frames, pts, covs = history.tracks(ids, last=config.assign_max_window)
    run = trailing_runs(~np.isnan(pts[..., 0]))
    ids_of, ratio = track_ratios(bodies, ids, frames, pts, covs, run, config)
    own = ratio[np.searchsorted(ids_of, owner), np.arange(len(ids))]
    # Only another moving body can claim a member: a part that has stopped is explained by
    # the static body as well as by its own, and handing its features to the static body
    # left the chain's box body with the lid's features alone once the lid began to turn
    # (the box then joined the environment and the lid was called disconnected).
    claim = (ids_of[:, None] != owner[None]) & (ids_of[:, None] != STATIC_BODY)
    other = np.where(claim, ratio, np.inf).min(axis=0)
    margin = config.assign_margin
    bad = np.isfinite(own) & ((own > 1.0) | ((other < 1.0) & (own > margin * other)))
    if not bad.any():
        return []
    freed = []
    for body in bodies:
        leave = isin_ids(body.members.ids, ids[bad & (owner == body.id)])
        if leave.any():
            freed.append((body.id, body.members.keep(~leave)))
    return freed


def join(
    body_id: int,
    ids: np.ndarray,
    frames: list[int],
    pts: np.ndarray,
    static: Members,
    bodies: Sequence[Body],
) -> None:
    """Features ids (M,) join a body, at the mean of their track (L, M, 3) over ``frames`` (L,)
    mapped into the body frame."""
    if body_id == STATIC_BODY:
        static.add(ids, pts.mean(axis=0))
        return
    body = next(b for b in bodies if b.id == body_id)
    poses = np.stack([body.pose_at(f) for f in frames])
    q = np.einsum("wji,wmj->wmi", poses[:, :3, :3], pts - poses[:, None, :3, 3])
    body.add_members(ids, q.mean(axis=0))
    if max(frames) > body.last_free_frame:
        # placed by poses its features did not measure freely: their error stays with them
        body.segment += 1


def joint_motion(g: np.ndarray, p0: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The joint displacement q (rad or m) that carries each point p0 (M, 3) to p (M, 3) along
    the unit twist g = [omega; v] (6,) of a revolute (|omega| = 1) or prismatic (omega = 0)
    joint, ``p = exp(g q) p0`` in least squares; (M,)."""
    omega, v = g[:3], g[3:]
    if not np.any(omega):
        return np.asarray((p - p0) @ v, dtype=float)
    centre = np.cross(omega, v)  # the point of the axis nearest the origin
    a, b = p0 - centre, p - centre
    a = a - np.outer(a @ omega, omega)
    b = b - np.outer(b @ omega, omega)
    return np.asarray(np.arctan2(np.cross(a, b) @ omega, np.einsum("mi,mi->m", a, b)))


def register_along_joint(
    g: np.ndarray, surface: np.ndarray, points: np.ndarray, truncate: float
) -> tuple[float, float]:
    """The joint displacement q that puts a body's surface (K, 3, camera0) where points (M, 3)
    are: ``exp(g q) surface`` nearest them (truncated least squares over a grid of the joint's
    range, then a finer one). Returns q and the points' median distance to the surface there."""
    tree = cKDTree(surface)
    revolute = bool(np.any(g[:3]))
    span, step = (np.pi, np.radians(1.0)) if revolute else (0.6, 0.005)

    def distances(q: float) -> np.ndarray:
        d, _ = tree.query(se3.transform_points(se3.exp(-g * q), points), k=1)
        return np.asarray(d)

    def best(grid: np.ndarray) -> float:
        costs = [float(np.sum(np.minimum(distances(q), truncate) ** 2)) for q in grid]
        return float(grid[int(np.argmin(costs))])

    q = best(np.arange(-span, span + step / 2, step))
    q = best(q + np.linspace(-step, step, 21))
    return q, float(np.median(distances(q)))


def join_along_joint(
    body: Body,
    free: np.ndarray,
    g: np.ndarray,
    history: FeatureHistory,
    stamps: dict[int, float],
    config: RigidBodiesConfig,
) -> np.ndarray:
    """Features that come into view on a body out of view join it, and give its pose back.

    A hidden body is coasted along its joint, whose rate may change while nothing of the body is
    seen (a drawer that stops behind a hand, a door slowing down as it opens): its coasted pose
    drifts, and new features on it do not fit it. Its one degree of freedom is known, though,
    and so is its shape (the body-frame points it has held). Free features whose last
    ``assign_window`` frames one motion along the joint explains (the track chi-square within
    its gate), and that moved above their noise over it, are the body's when at least
    ``keep_features`` of them agree and, at the joint value that lays the body's shape over
    them, they lie on it (median distance within the body's link distance). The body's poses
    over the window become that motion from there.

    Args:
        body: the hidden body; gains the members and its pose in place.
        free: ids (M,) of the free features.
        g: its joint's unit twist (6,) in camera0 (``BodyPrediction.generators``).
        history: the features' tracks in camera0.
        stamps: frame index -> time (s).
        config: the level's settings.

    Returns:
        The ids that joined.
    """
    c = config
    L = c.assign_window
    none = np.zeros(0, np.int64)
    shape = np.concatenate([body.members.points_b, body.surface])
    if len(free) < c.keep_features or len(history.frames) < L or len(shape) < c.keep_features:
        return none
    frames, pts, covs = history.tracks(free)
    run = trailing_runs(~np.isnan(pts[..., 0]))
    ids, p, S = free[run >= L], pts[-L:, run >= L], covs[-L:, run >= L]
    d = p[-1] - p[0]
    moved = np.einsum("mi,mi->m", d, np.linalg.solve(S[-1] + S[0], d[..., None])[..., 0])
    ids, p, S = ids[moved > c.gate_chi2], p[:, moved > c.gate_chi2], S[:, moved > c.gate_chi2]
    if len(ids) < c.keep_features:
        return none
    gate = assign_gate(L, c.assign_confidence)
    # the common motion: the median of every feature's own, then refitted on those it explains
    q = np.array([float(np.median(joint_motion(g, p[0], p[w]))) for w in range(L)])
    for _ in range(2):
        motion = np.stack([se3.exp(g * qw) for qw in q])
        good = track_chi2(motion, p, S, c.feature_model_std_m) < gate
        if good.sum() < c.keep_features:
            return none
        q = np.array([float(np.mean(joint_motion(g, p[0, good], p[w, good]))) for w in range(L)])
    motion = np.stack([se3.exp(g * qw) for qw in q])
    good &= track_chi2(motion, p, S, c.feature_model_std_m) < gate
    if good.sum() < c.keep_features:
        return none
    window = frames[-L:]
    coasted = body.pose_at(window[0])
    link = link_distance(shape, c)
    offset, spread = register_along_joint(
        g, se3.transform_points(coasted, shape), p[0, good], truncate=2.0 * link
    )
    if spread > link:
        return none
    start = se3.exp(g * offset) @ coasted
    poses = motion @ start[None]
    for f, T in zip(window, poses, strict=True):
        body.poses[f] = T
    R0, t0 = start[:3, :3], start[:3, 3]
    body.add_members(ids[good], (p[0, good] - t0) @ R0)
    dt = stamps[window[-1]] - stamps[window[-3]]
    rate = (q[-1] - q[-3]) / dt if dt > 0 else 0.0
    twist = se3.adjoint(se3.inverse(poses[-1])) @ (g * rate)
    body.est = dataclasses.replace(body.est, pose=poses[-1], twist=twist)
    body.seen = (window[-1], poses[-1])
    if window[-1] > body.last_free_frame:
        body.segment += 1
    return ids[good]
