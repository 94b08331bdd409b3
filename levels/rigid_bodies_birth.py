"""Body birth: segments of free and static features moving rigidly against the static scene."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from omip_py.config import RigidBodiesConfig
from omip_py.levels.rigid_bodies_tracks import (
    FeatureHistory,
    assign_gate,
    track_chi2,
    trailing_runs,
)
from omip_py.levels.segmentation.base import Segmentation
from omip_py.models import se3
from omip_py.models.rigid_fit import (
    RansacResult,
    kabsch,
    ransac_rigid,
    rotation_std_deg,
    trimmed_kabsch,
)
from omip_py.models.sym3 import largest_eigenvalues

__all__ = ["Birth", "find_births", "largest_group", "link_distance"]


@dataclass(frozen=True)
class Birth:
    """A new body found in a segment.

    Attributes:
        ids: supporting feature ids (K,).
        points_b: their body-frame coordinates (K, 3); the body frame is camera0 at ``first_frame``.
        frames: frame indices (W,) of the trajectory, ``first_frame`` first.
        poses: the trajectory T_c0_b (W, 4, 4) fitted by RANSAC/Kabsch, identity at ``first_frame``.
        twist: body-frame twist (6,) at the last frame.
    """

    ids: np.ndarray
    points_b: np.ndarray
    frames: list[int]
    poses: np.ndarray
    twist: np.ndarray

    @property
    def first_frame(self) -> int:
        return self.frames[0]


def find_births(
    segmentation: Segmentation,
    candidates: np.ndarray,
    history: FeatureHistory,
    stamps: dict[int, float],
    config: RigidBodiesConfig,
    rng: np.random.Generator,
    known: Callable[[np.ndarray, int], bool] | None = None,
) -> list[Birth]:
    """New bodies among the segments.

    Args:
        segmentation: labels of the points last fed to the segmenter.
        candidates: ids (M,) of the features that may found a body (free or static now).
        history: the features' positions in camera0.
        stamps: frame index -> time (s) of the held frames.
        config: thresholds (minimum size, motion, RANSAC).
        rng: seeded generator.
        known: tells whether points (K, 3) in camera0 at a frame lie on a body seen before (a
            retired one); such a group needs only to have moved above its noise, not the
            ``birth_min_*`` motion.

    Returns:
        One Birth per segment (or per moving subset of a segment) that moved rigidly above noise.
    """
    labels = segmentation.label_of()
    cand = set(np.asarray(candidates).tolist())
    births: list[Birth] = []
    for label in sorted({lab for lab in labels.values() if lab >= 0}):
        ids = np.array(sorted(i for i, lab in labels.items() if lab == label and i in cand))
        if len(ids) < config.min_features:
            continue
        frames, pts, covs = history.tracks(ids)
        if len(frames) < 2:
            continue
        births.extend(
            _births_in_segment(ids, frames, pts, covs, stamps, config, rng, known)
        )
    return births


def _births_in_segment(
    ids: np.ndarray,
    frames: list[int],
    pts: np.ndarray,
    covs: np.ndarray,
    stamps: dict[int, float],
    config: RigidBodiesConfig,
    rng: np.random.Generator,
    known: Callable[[np.ndarray, int], bool] | None = None,
) -> list[Birth]:
    present_all = ~np.isnan(pts[..., 0])
    out: list[Birth] = []
    remaining = present_all[-1].copy()
    # A segment may hold a moving part and static points around it: fit, and if the consensus is
    # static, try again on the rest. The window is chosen for the features still in play: a
    # part whose old features turned out of view has young ones only.
    def split_still(cand: np.ndarray, w0: int) -> tuple[np.ndarray, np.ndarray]:
        """(the features of ``cand`` still within their noise over the window from w0, the
        ones that moved); features not tracked over the whole window are in neither."""
        both = present_all[w0, cand] & present_all[-1, cand]
        cand = cand[both]
        d = pts[-1, cand] - pts[w0, cand]
        S = covs[-1, cand] + covs[w0, cand]
        still = np.einsum("ni,ni->n", d, np.linalg.solve(S, d[..., None])[..., 0])
        still = still < config.gate_chi2
        return cand[still], cand[~still]

    def consensus(cand: np.ndarray, w0: int) -> tuple[np.ndarray, np.ndarray, RansacResult] | None:
        """(the features still over the window from w0, the others, their rigid consensus)."""
        # Features still within their noise over the window are set aside: any rigid fit
        # explains them (a static consensus would swallow a part's slow features near its hinge,
        # a moving one would take a neighbour's), and they join a body once they have moved.
        still, idx = split_still(cand, w0)
        if len(idx) < config.min_features:
            return None
        fit = ransac_rigid(pts[w0, idx], pts[-1, idx], 1.0, config.ransac_iterations, rng,
                           scale=_inlier_distance(covs[w0, idx] + covs[-1, idx], config))
        if fit.n_inliers < config.min_features:
            return None
        return still, idx, fit

    fits = 0
    while fits <= config.birth_max_per_segment:
        cand = np.flatnonzero(remaining)
        if len(cand) < config.min_features:
            break
        counts = (present_all[:, cand] & present_all[-1, cand][None]).sum(axis=1)
        windows = [int(np.argmax(counts >= 0.8 * counts[:-1].max())) if len(frames) > 1 else 0]
        # Features detected on a part once it was seen moving (or once its old features turned
        # away) are most of its features but have tracked only the end of its motion; the older
        # ones, if enough, have tracked more of it: their longer window is tried when the
        # short one has not moved enough to found a body.
        longest = int(np.argmax(counts >= config.min_features))
        if counts[windows[0]] < config.min_features:
            # That window holds fewer features than a body needs (a part whose features came
            # and went): the longest window that holds enough is the only one that can found it.
            windows = [longest]
        elif longest < windows[0]:
            windows.append(longest)
        found = None
        for w in windows:
            attempt = consensus(cand, w)
            if attempt is None:
                continue
            inliers = attempt[1][attempt[2].inliers]
            moved = _moved(attempt[2].T, pts[w, inliers], config)
            before = not moved and _moved_before(
                attempt[2].T, pts, present_all, w, inliers, config, rng)
            moved = moved or before
            if found is None or moved:
                found = (w, attempt, moved, before)
            if moved:
                break
        if found is None:
            # Nothing moved rigidly over the windows of the features in play. Those still over
            # the first window (a static majority, tracked all along) are set aside, and the
            # rest try again over a window of their own: a part whose features came and went
            # while it moved (detected where it was seen moving, or as its old ones turned out
            # of view) has young features only, untracked at the start of the majority's
            # window, and was never weighed otherwise.
            still_ids, _ = split_still(cand, windows[0])
            if len(still_ids) == 0:
                break
            remaining[still_ids] = False
            continue
        fits += 1
        w0, (still_ids, idx, fit), moved, before = found
        remaining[still_ids] = False
        p0, p1 = pts[w0, idx], pts[-1, idx]
        inl = idx[fit.inliers]
        remaining[inl] = False
        if not moved and not (known is not None and known(pts[w0, inl], frames[w0])):
            continue
        # The consensus of a moving part can take in still points that its motion happens to
        # pass near (a screw about an axis through them). Measured on the bundled sample
        # (320x240): the drawer was born with 5 static features of 37 and a 4 degree rotation
        # that it never shed. A point that has moved less than the inlier distance or twice its
        # measurement noise, or that staying put explains better than the fitted motion, does
        # not found a moving body (it may join it later, when its own track shows the motion);
        # the motion is refitted without such points until none is left.
        # (A body coming back where it was lost need not have moved that far: not applied.)
        # A consensus that moved enough only counting the motion before its window may have
        # moved less than the inlier distance within it: its points are then weighed against
        # their noise alone.
        if moved:
            floor = 0.0 if before else config.ransac_threshold_m
            inl = _without_still_points(fit, idx, p0, p1, covs, w0, config, floor)
            if len(inl) < config.min_features:
                continue
        # A neighbouring part may move alike for a few frames: the connected group founds the
        # body when it is big enough to be one, the rest stays in play. (Sparse features on a
        # large part need not be connected at the link scale; they are not split.)
        group = largest_group(pts[-1, inl], link_distance(pts[-1, inl], config))
        if group.sum() >= config.min_features:
            remaining[inl[~group]] = True
            inl = inl[group]
        if rotation_std_deg(pts[-1, inl], covs[-1, inl]) > config.birth_max_rotation_std_deg:
            continue
        # Features detected on the part during the window (where it was seen moving) have not
        # tracked it from w0; those near the group, tracked for ``assign_window`` frames and
        # moved beyond their inlier distance, join the newborn when they pass the test a free
        # feature passes to join a body (``_follows``), and count towards it.
        young = _young_near(np.flatnonzero(remaining & ~present_all[w0]), pts, present_all, w0,
                            pts[-1, inl], config)
        both = np.concatenate([inl, young])
        birth = _trajectory(
            ids[both], frames, pts[:, both], present_all[:, both], w0, stamps, config, rng,
            np.concatenate([_inlier_distance(covs[w0, inl] + covs[-1, inl], config),
                            _inlier_distance(2.0 * covs[-1, young], config)]),
            anchors=len(inl), covs=covs[:, both],
        )
        if birth is not None:
            remaining[young[np.isin(ids[young], birth.ids)]] = False
            out.append(birth)
    return out


def _young_near(
    cand: np.ndarray,
    pts: np.ndarray,
    present: np.ndarray,
    w0: int,
    group: np.ndarray,
    config: RigidBodiesConfig,
) -> np.ndarray:
    """The features of ``cand`` (untracked at ``w0``) tracked for at least ``assign_window``
    frames of the window to the last, within the link distance of the group's points (G, 3) at
    the last frame, that moved beyond ``ransac_threshold_m`` over their own track."""
    if len(cand) == 0:
        return cand
    tracked = present[w0:, cand]
    cand = cand[(tracked.sum(axis=0) >= config.assign_window) & tracked[-1]]
    if len(cand) == 0:
        return cand
    first = np.argmax(present[w0:, cand], axis=0) + w0
    shift = np.linalg.norm(pts[-1, cand] - pts[first, cand], axis=1)
    d, _ = cKDTree(group).query(pts[-1, cand], k=1)
    near = d <= link_distance(group, config)
    return cand[near & (shift > config.ransac_threshold_m)]


def _inlier_distance(S: np.ndarray, config: RigidBodiesConfig) -> np.ndarray:
    """Each feature's inlier distance (K,) for a difference of two measurements of covariance
    S (K, 3, 3): ``ransac_threshold_m``, or the chi-square gate on its largest std if that is
    larger. Far away, depth noise alone exceeds a fixed centimetre (a pane 2.75 m away, 2 cm std
    in depth, never had a feature inside 1 cm through a 20-frame window, and was never born)."""
    std = np.sqrt(largest_eigenvalues(S))
    return np.maximum(config.ransac_threshold_m, np.sqrt(config.gate_chi2) * std)


def link_distance(points: np.ndarray, config: RigidBodiesConfig) -> float:
    """The distance (m) at which features (N, 3) of one body are taken to be connected:
    ``link_m``, or ``link_spacing`` times their median nearest-neighbour distance if larger."""
    if len(points) < 2:
        return config.link_m
    d, _ = cKDTree(points).query(points, k=2)
    return max(config.link_m, config.link_spacing * float(np.median(d[:, 1])))


def largest_group(points: np.ndarray, link: float) -> np.ndarray:
    """Mask (N,) of the largest group of points (N, 3) connected by steps of at most ``link``."""
    if len(points) == 0:
        return np.zeros(0, bool)
    pairs = cKDTree(points).query_pairs(link, output_type="ndarray")
    graph = coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points))
    )
    _, labels = connected_components(graph, directed=False)
    return labels == np.bincount(labels).argmax()


def _without_still_points(
    fit: RansacResult,
    idx: np.ndarray,
    p0: np.ndarray,
    p1: np.ndarray,
    covs: np.ndarray,
    w0: int,
    config: RigidBodiesConfig,
    floor: float,
) -> np.ndarray:
    """The moving inliers (indices into the segment) of a moving consensus (see the caller):
    those that moved at least ``floor`` and twice their noise, and that the motion explains
    better than staying put."""
    q0, q1, T = p0[fit.inliers], p1[fit.inliers], fit.T
    shift = np.linalg.norm(q1 - q0, axis=1)
    j = idx[fit.inliers]
    noise = np.sqrt(
        np.trace(covs[w0, j], axis1=1, axis2=2) + np.trace(covs[-1, j], axis1=1, axis2=2)
    )
    moving = shift >= np.maximum(floor, 2.0 * noise)
    for _ in range(3):
        if moving.sum() < 3:
            break
        T = kabsch(q0[moving], q1[moving])
        still = shift < np.linalg.norm(q1 - se3.transform_points(T, q0), axis=1)
        if not (moving & still).any():
            break
        moving &= ~still
    return j[moving]


def _moved(T: np.ndarray, points: np.ndarray, config: RigidBodiesConfig) -> bool:
    c = points.mean(axis=0)
    shift = np.linalg.norm(se3.transform_points(T, c[None])[0] - c)
    angle = np.degrees(se3.rotation_angle(T))
    return bool(shift >= config.birth_min_translation_m or angle >= config.birth_min_rotation_deg)


def _moved_before(
    T: np.ndarray,
    pts: np.ndarray,
    present: np.ndarray,
    w0: int,
    inliers: np.ndarray,
    config: RigidBodiesConfig,
    rng: np.random.Generator,
) -> bool:
    """Whether a consensus that did not move enough over its window (motion ``T`` from ``w0``
    to the last frame) did so counting the motion before it: its pose carried back over the
    earlier frames in which enough of its features were tracked (``_earlier_poses``). A part
    whose features turn away as it moves (a lid lifted towards vertical) is followed by
    features detected on it during the motion; the window in which most of them are tracked is
    short and holds only a part of the motion, while the older ones saw the rest."""
    if w0 == 0:
        return False
    p0 = pts[w0, inliers]
    earlier = _earlier_poses(p0, pts[:w0, inliers], present[:w0, inliers], config, rng)
    if len(earlier) == 0:
        return False
    T_first = earlier[0]
    return _moved(T @ se3.inverse(T_first), se3.transform_points(T_first, p0), config)


def _trajectory(
    ids: np.ndarray,
    frames: list[int],
    pts: np.ndarray,
    present: np.ndarray,
    w0: int,
    stamps: dict[int, float],
    config: RigidBodiesConfig,
    rng: np.random.Generator,
    inlier_m: np.ndarray | None = None,
    anchors: int | None = None,
    covs: np.ndarray | None = None,
) -> Birth | None:
    """Fit the pose at every frame of the window from ``w0`` and drop the features inconsistent
    with it as a body's tracking would free them: off the motion (further than ``inlier_m``
    (K,), default ``ransac_threshold_m``) for more than ``max_feature_misses`` consecutive
    frames. A feature off it for a frame or two (its depth window on a border, a tracking
    glitch) stays, and those frames count neither in the poses nor in its body coordinates.
    Then carry the trajectory back over the earlier frames in which enough of the features were
    tracked: the motion the part already made before the window (its young features were
    detected during the motion) belongs to the body. The body frame is camera0 at the first
    frame of the trajectory, before which the body is taken to be at rest.

    The first ``anchors`` features (default all) are tracked at ``w0``; the others, detected
    later in the window, must follow the anchors' poses as a free feature must follow a body to
    join it (``_follows``, on their covariances ``covs`` (W, K, 3, 3)), get their body
    coordinates from those poses, and then take part like the anchors. The first poses are
    trimmed fits, so that features off the motion in a frame do not bend it there."""
    W = len(frames) - w0
    p_w, pr_w = pts[w0:], present[w0:]
    limit = np.broadcast_to(config.ransac_threshold_m if inlier_m is None else inlier_m,
                            (len(ids),))
    good = np.ones(len(ids), bool)
    agree = pr_w.copy()
    placed = np.arange(len(ids)) < (len(ids) if anchors is None else anchors)
    points_b = np.where(placed[:, None], p_w[0], 0.0)  # body coordinates: positions at w0 first
    poses = np.tile(np.eye(4), (W, 1, 1))
    for it in range(3):
        for w in range(W):
            m = good & agree[w] & placed
            if m.sum() < 3:
                if w:
                    poses[w] = poses[w - 1]
            elif it == 0:
                poses[w] = trimmed_kabsch(points_b[m], p_w[w, m], limit[m])
            else:
                poses[w] = kabsch(points_b[m], p_w[w, m])
        if not placed.all():
            late = np.flatnonzero(~placed)
            if covs is not None:
                good[late] &= _follows(poses, p_w[:, late], pr_w[:, late], covs[w0:, late],
                                       config)
            q = np.einsum("wji,wmj->wmi", poses[:, :3, :3], p_w - poses[:, None, :3, 3])
            points_b[late] = np.nanmean(np.where(pr_w[:, late, None], q[:, late], np.nan), axis=0)
            placed[:] = True
        pred = np.einsum("wij,mj->wmi", poses[:, :3, :3], points_b) + poses[:, None, :3, 3]
        err = np.linalg.norm(p_w - pred, axis=2)
        off = pr_w & (np.where(pr_w, err, 0.0) > limit)
        good &= _longest_run(off) <= config.max_feature_misses
        if good.sum() < config.min_features:
            return None
        agree = pr_w & ~off
        q = np.einsum("wji,wmj->wmi", poses[:, :3, :3], p_w - poses[:, None, :3, 3])
        q = np.where(agree[..., None], q, np.nan)
        seen: np.ndarray = np.any(agree, axis=0)
        points_b = np.where(seen[:, None], np.nanmean(np.where(seen[None, :, None], q, 0.0),
                                                      axis=0), points_b)
    for w in range(W):  # the poses of the features and coordinates kept
        m = good & agree[w]
        if m.sum() >= 3:
            poses[w] = kabsch(points_b[m], p_w[w, m])
    # re-base: the body frame is camera0 at the window's first frame
    T0 = poses[0]
    points_b = se3.transform_points(T0, points_b[good])
    poses = poses @ se3.inverse(T0)[None]
    earlier = _earlier_poses(points_b, pts[:w0, good], present[:w0, good], config, rng)
    poses = np.concatenate([earlier, poses])
    frames = list(frames[w0 - len(earlier) :])
    if len(earlier):
        # re-base: the body frame is camera0 at the first frame of the trajectory
        T0 = poses[0]
        points_b = se3.transform_points(T0, points_b)
        poses = poses @ se3.inverse(T0)[None]
    m = min(config.birth_velocity_frames, len(frames) - 1)
    dt = stamps[frames[-1]] - stamps[frames[-1 - m]]
    twist = se3.log(se3.inverse(poses[-1 - m]) @ poses[-1]) / dt if dt > 0 else np.zeros(6)
    return Birth(ids[good], points_b, frames, poses, twist)


def _follows(poses: np.ndarray, pts: np.ndarray, present: np.ndarray, covs: np.ndarray,
             config: RigidBodiesConfig) -> np.ndarray:
    """Mask (L,) of the features whose tracks (W, L, 3), over their run to the last frame (at
    most ``assign_max_window`` frames), the poses (W, 4, 4) explain as a free feature's track must
    be explained to join a body: the track chi-square within its gate, and staying put
    ``assign_margin`` times worse (``rigid_bodies_membership.explaining_body``)."""
    out = np.zeros(pts.shape[1], bool)
    runs = np.minimum(trailing_runs(present), config.assign_max_window)
    for j in range(pts.shape[1]):
        n = int(runs[j])
        if n < 2:
            continue
        rows = np.arange(len(poses) - n, len(poses))
        P, C = pts[rows, j][:, None], covs[rows, j][:, None]
        moving = track_chi2(poses[rows], P, C, config.feature_model_std_m)[0]
        still = track_chi2(np.tile(np.eye(4), (n, 1, 1)), P, C, config.feature_model_std_m)[0]
        out[j] = (moving < assign_gate(n, config.assign_confidence)
                  and still > config.assign_margin * moving)
    return out


def _longest_run(flags: np.ndarray) -> np.ndarray:
    """Longest run of consecutive True (K,) along the first axis of ``flags`` (W, K)."""
    run = np.zeros(flags.shape[1], int)
    best = np.zeros(flags.shape[1], int)
    for row in flags:
        run = np.where(row, run + 1, 0)
        best = np.maximum(best, run)
    return best


def _earlier_poses(
    points_b: np.ndarray,
    pts: np.ndarray,
    present: np.ndarray,
    config: RigidBodiesConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """Poses (E, 4, 4) of the body at the last E frames before its window, going back while
    enough of its features were tracked and agree on a rigid pose.

    Args:
        points_b: body-frame coordinates (K, 3) of the features.
        pts: their positions (W0, K, 3) in the earlier frames (NaN: unseen).
        present: (W0, K) bool.
        config: minimum support, inlier threshold and RANSAC iterations.
        rng: the level's seeded generator.
    """
    need = max(6, config.min_features // 2)
    out: list[np.ndarray] = []
    for w in range(len(pts) - 1, -1, -1):
        m = present[w]
        if m.sum() < need:
            break
        fit = ransac_rigid(
            points_b[m], pts[w, m], config.ransac_threshold_m, config.ransac_iterations, rng
        )
        if fit.n_inliers < max(need, 0.8 * m.sum()):
            break
        out.append(fit.T)
    return np.stack(out[::-1]) if out else np.zeros((0, 4, 4))
