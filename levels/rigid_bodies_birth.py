"""Body birth: segments of free and static features moving rigidly against the static scene."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omip_py.config import RigidBodiesConfig
from omip_py.levels.rigid_bodies_tracks import FeatureHistory
from omip_py.levels.segmentation.base import Segmentation
from omip_py.models import se3
from omip_py.models.rigid_fit import kabsch, ransac_rigid

__all__ = ["Birth", "find_births"]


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
) -> list[Birth]:
    """New bodies among the segments.

    Args:
        segmentation: labels of the points last fed to the segmenter.
        candidates: ids (M,) of the features that may found a body (free or static now).
        history: the features' positions in camera0.
        stamps: frame index -> time (s) of the held frames.
        config: thresholds (minimum size, motion, RANSAC).
        rng: seeded generator.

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
        births.extend(_births_in_segment(ids, frames, pts, covs, stamps, config, rng))
    return births


def _births_in_segment(
    ids: np.ndarray,
    frames: list[int],
    pts: np.ndarray,
    covs: np.ndarray,
    stamps: dict[int, float],
    config: RigidBodiesConfig,
    rng: np.random.Generator,
) -> list[Birth]:
    present_all = ~np.isnan(pts[..., 0])
    out: list[Birth] = []
    remaining = present_all[-1].copy()
    # A segment may hold a moving part and static points around it: fit, and if the consensus is
    # static, try again on the rest. The window is chosen for the features still in play: a
    # part whose old features turned out of view has young ones only.
    for _ in range(config.birth_max_per_segment + 1):
        idx = np.flatnonzero(remaining)
        if len(idx) < config.min_features:
            break
        both = present_all[:, idx] & present_all[-1, idx][None]
        counts = both.sum(axis=1)
        w0 = int(np.argmax(counts >= 0.8 * counts[:-1].max())) if len(frames) > 1 else 0
        idx = idx[both[w0]]
        if len(idx) < config.min_features:
            break
        p0, p1 = pts[w0, idx], pts[-1, idx]
        fit = ransac_rigid(p0, p1, config.ransac_threshold_m, config.ransac_iterations, rng)
        if fit.n_inliers < config.min_features:
            break
        inl = idx[fit.inliers]
        remaining[inl] = False
        if not _moved(fit.T, pts[w0, inl], config):
            continue
        # The consensus of a moving part can take in still points that its motion happens to
        # pass near (a screw about an axis through them). Measured on the bundled sample
        # (320x240): the drawer was born with 5 static features of 37 and a 4 degree rotation
        # that it never shed. A point that has moved less than the inlier distance or twice its
        # measurement noise, or that staying put explains better than the fitted motion, does
        # not found a moving body (it may join it later, when its own track shows the motion);
        # the motion is refitted without such points until none is left.
        q0, q1, T = p0[fit.inliers], p1[fit.inliers], fit.T
        shift = np.linalg.norm(q1 - q0, axis=1)
        j = idx[fit.inliers]
        noise = np.sqrt(np.trace(covs[w0, j], axis1=1, axis2=2)
                        + np.trace(covs[-1, j], axis1=1, axis2=2))
        moving = shift >= np.maximum(config.ransac_threshold_m, 2.0 * noise)
        for _ in range(3):
            if moving.sum() < 3:
                break
            T = kabsch(q0[moving], q1[moving])
            still = shift < np.linalg.norm(q1 - se3.transform_points(T, q0), axis=1)
            if not (moving & still).any():
                break
            moving &= ~still
        inl = inl[moving]
        if len(inl) < config.min_features:
            continue
        birth = _trajectory(
            ids[inl], frames[w0:], pts[w0:, inl], present_all[w0:, inl], stamps, config
        )
        if birth is not None:
            out.append(birth)
    return out


def _moved(T: np.ndarray, points: np.ndarray, config: RigidBodiesConfig) -> bool:
    c = points.mean(axis=0)
    shift = np.linalg.norm(se3.transform_points(T, c[None])[0] - c)
    angle = np.degrees(se3.rotation_angle(T))
    return bool(shift >= config.birth_min_translation_m or angle >= config.birth_min_rotation_deg)


def _trajectory(
    ids: np.ndarray,
    frames: list[int],
    pts: np.ndarray,
    present: np.ndarray,
    stamps: dict[int, float],
    config: RigidBodiesConfig,
) -> Birth | None:
    """Fit the pose at every frame of the window, drop features inconsistent with it anywhere."""
    good = np.ones(len(ids), bool)
    poses = np.tile(np.eye(4), (len(frames), 1, 1))
    for _ in range(2):
        for w in range(1, len(frames)):
            m = good & present[w]
            if m.sum() >= 3:
                poses[w] = kabsch(pts[0, m], pts[w, m])
            else:
                poses[w] = poses[w - 1]
        pred = np.einsum("wij,mj->wmi", poses[:, :3, :3], pts[0]) + poses[:, None, :3, 3]
        err = np.linalg.norm(pts - pred, axis=2)
        bad = np.nanmax(np.where(present, err, 0.0), axis=0) > config.ransac_threshold_m
        good &= ~bad
        if good.sum() < config.min_features:
            return None
    q = np.einsum("wji,wmj->wmi", poses[:, :3, :3], pts - poses[:, None, :3, 3])
    q = np.where(present[..., None], q, np.nan)
    points_b = np.nanmean(q[:, good], axis=0)
    m = min(config.birth_velocity_frames, len(frames) - 1)
    dt = stamps[frames[-1]] - stamps[frames[-1 - m]]
    twist = se3.log(se3.inverse(poses[-1 - m]) @ poses[-1]) / dt if dt > 0 else np.zeros(6)
    return Birth(ids[good], points_b, list(frames), poses, twist)
