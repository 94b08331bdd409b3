"""Generated pose tracks of single joints with known ground truth, for tests and benchmarks.

A track is the pose of one part relative to a fixed reference over time: at rest for a few frames,
then moved along its joint with a smooth (raised-cosine) profile. Noise is a right perturbation
``T Exp([n_rot; n_pos])`` with independent per-axis Gaussian components; an outlier replaces a
pose by one perturbed by 10-30 deg and 5-20 cm.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from omip_py.models import se3

__all__ = [
    "GeneratedTrack",
    "generate_track",
    "poses_to_track",
    "motion_extent",
    "significant_frame",
    "axis_error_deg",
    "line_distance",
    "TRACK_KINDS",
]

TRACK_KINDS = ("prismatic", "revolute_vertical", "revolute_horizontal", "rigid", "free")


@dataclass(frozen=True)
class GeneratedTrack:
    """A generated track and its truth.

    Attributes:
        kind: one of ``TRACK_KINDS``.
        joint_type: the true joint type (free motion is ``"disconnected"``).
        poses: noisy poses (N, 4, 4); true_poses: noise-free poses (N, 4, 4).
        values: true joint value per pose (N,) (zeros for rigid and free).
        axis: true unit axis (3,) oriented so the final value is >= 0 (None for rigid/free).
        point: a point of the true axis (3,) (revolute) or None.
        onset: index of the first pose that moves.
        stamps: times (N,) in seconds.
        outliers: (N,) bool, which poses are outliers.
    """

    kind: str
    joint_type: str
    poses: np.ndarray
    true_poses: np.ndarray
    values: np.ndarray
    axis: np.ndarray | None
    point: np.ndarray | None
    onset: int
    stamps: np.ndarray
    outliers: np.ndarray


def _profile(n: int, onset: int, total: float) -> np.ndarray:
    """Raised-cosine ramp from 0 to ``total`` over the frames after ``onset``."""
    k = np.arange(n, dtype=float)
    s = np.clip((k - onset) / max(n - 1 - onset, 1), 0.0, 1.0)
    return total * 0.5 * (1.0 - np.cos(np.pi * s))


def generate_track(
    kind: str,
    n: int = 100,
    extent: float | None = None,
    rot_noise_deg: float = 0.0,
    pos_noise_m: float = 0.0,
    outlier_rate: float = 0.0,
    seed: int = 0,
    onset: int = 5,
    rate_hz: float = 30.0,
    radius: float = 0.35,
) -> GeneratedTrack:
    """A track of one part moved along a joint.

    Args:
        kind: ``prismatic``, ``revolute_vertical`` (axis along camera y), ``revolute_horizontal``
            (axis along camera x), ``rigid`` or ``free`` (changing twist).
        n: number of poses.
        extent: total travel (m, prismatic, default 0.3) or swept angle (rad, revolute,
            default 1.2).
        rot_noise_deg, pos_noise_m: per-axis noise std.
        outlier_rate: fraction of poses replaced by gross outliers (never the first).
        seed: random seed (geometry, noise and outliers all derive from it).
        onset: frames at rest before the motion starts.
        rate_hz: frame rate of the stamps.
        radius: distance of the part's origin from a revolute axis (m).

    Returns:
        The GeneratedTrack.
    """
    rng = np.random.default_rng(seed)
    R0 = se3.exp(np.concatenate([rng.normal(0, 0.5, 3), np.zeros(3)]))[:3, :3]
    t0 = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(1.0, 1.6)])
    T0 = se3.make_pose(R0, t0)
    axis = point = None
    values = np.zeros(n)
    truth = np.repeat(T0[None], n, axis=0)
    joint_type = "rigid" if kind == "rigid" else kind.split("_")[0]
    if kind == "prismatic":
        a = rng.normal(size=3)
        axis = a / np.linalg.norm(a)
        values = _profile(n, onset, 0.3 if extent is None else extent)
        for k in range(n):
            truth[k] = se3.exp(np.concatenate([np.zeros(3), values[k] * axis])) @ T0
    elif kind.startswith("revolute"):
        axis = np.array([0.0, 1.0, 0.0]) if kind.endswith("vertical") else np.array([1.0, 0, 0])
        tilt = se3.exp(np.concatenate([rng.normal(0, 0.05, 3), np.zeros(3)]))[:3, :3]
        axis = tilt @ axis
        u = np.cross(axis, rng.normal(size=3))
        u /= np.linalg.norm(u)
        point = t0 - radius * u
        values = _profile(n, onset, 1.2 if extent is None else extent)
        g = np.concatenate([axis, np.cross(point, axis)])
        for k in range(n):
            truth[k] = se3.exp(values[k] * g) @ T0
    elif kind == "free":
        joint_type = "disconnected"
        dt = 1.0 / rate_hz
        T = T0.copy()
        phase = rng.uniform(0, 2 * np.pi, 6)
        for k in range(n):
            truth[k] = T
            if k >= onset:
                s = (k - onset) * dt
                # The twist turns within a fraction of a second: no single joint explains it.
                w = np.concatenate(
                    [1.0 * np.sin(4.0 * s + phase[:3]), 0.3 * np.sin(5.0 * s + phase[3:])]
                )
                T = T @ se3.exp(w * dt)
    elif kind != "rigid":
        raise ValueError(f"unknown track kind {kind!r}; known: {', '.join(TRACK_KINDS)}")
    sr, sp = np.deg2rad(rot_noise_deg), pos_noise_m
    poses = truth.copy()
    for k in range(n):
        noise = np.concatenate([rng.normal(0, sr, 3), rng.normal(0, sp, 3)])
        poses[k] = truth[k] @ se3.exp(noise)
    outliers = np.zeros(n, bool)
    n_out = int(round(outlier_rate * n))
    if n_out:
        idx = rng.choice(np.arange(1, n), size=n_out, replace=False)
        outliers[idx] = True
        for k in idx:
            d_rot = rng.normal(size=3)
            d_pos = rng.normal(size=3)
            gross = np.concatenate(
                [
                    d_rot / np.linalg.norm(d_rot) * np.deg2rad(rng.uniform(10, 30)),
                    d_pos / np.linalg.norm(d_pos) * rng.uniform(0.05, 0.2),
                ]
            )
            poses[k] = poses[k] @ se3.exp(gross)
    return GeneratedTrack(
        kind=kind,
        joint_type=joint_type,
        poses=poses,
        true_poses=truth,
        values=values,
        axis=axis,
        point=point,
        onset=onset,
        stamps=np.arange(n) / rate_hz,
        outliers=outliers,
    )


def poses_to_track(poses: np.ndarray, positions_only: bool = False) -> np.ndarray:
    """Rows ``x y z qx qy qz qw`` (N, 7), or ``x y z`` (N, 3), of poses (N, 4, 4)."""
    t = poses[:, :3, 3]
    if positions_only:
        return t.copy()
    quats = []
    for T in poses:
        q = gtsam.Rot3(T[:3, :3]).toQuaternion()
        quats.append([q.x(), q.y(), q.z(), q.w()])
    return np.hstack([t, np.array(quats)])


def motion_extent(true_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How far each pose has moved from the first: (origin travel (N,) m, rotation (N,) rad)."""
    T0 = true_poses[0]
    travel = np.linalg.norm(true_poses[:, :3, 3] - T0[:3, 3], axis=1)
    rot = np.array([se3.rotation_angle(se3.inverse(T0) @ T) for T in true_poses])
    return travel, rot


def significant_frame(
    true_poses: np.ndarray, travel_m: float = 0.05, angle_rad: float = np.deg2rad(10.0)
) -> int | None:
    """First index from which the motion has exceeded ``travel_m`` or ``angle_rad``, or None."""
    travel, rot = motion_extent(true_poses)
    hit = np.nonzero((travel > travel_m) | (rot > angle_rad))[0]
    return int(hit[0]) if hit.size else None


def axis_error_deg(axis: np.ndarray, truth: np.ndarray) -> float:
    """Angle (deg) between an estimated and a true axis, ignoring their orientation."""
    c = abs(float(np.dot(axis, truth)) / (np.linalg.norm(axis) * np.linalg.norm(truth)))
    return float(np.rad2deg(np.arccos(min(c, 1.0))))


def line_distance(point: np.ndarray, axis_point: np.ndarray, axis: np.ndarray) -> float:
    """Distance (m) of a point from the line through ``axis_point`` along the unit ``axis``."""
    d = point - axis_point
    return float(np.linalg.norm(d - np.dot(d, axis) * axis))
