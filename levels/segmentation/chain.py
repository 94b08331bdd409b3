"""Synthetic articulated chains seen as 3D point tracks, to test and benchmark segmenters.

A static base (a table top, a back wall and a floor receding in depth, so that the static scene
spans 1-3 m of depth) carries a chain of revolute links. Points are sampled in the parts' volumes
and seen by a camera looking along +z, optionally moving, with depth-dependent noise
(sigma_z = k z^2, the structured-light model) and lateral noise growing with depth. Tracks can be
lost and replaced by new points with new ids, as a feature tracker does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ChainTracks", "articulated_chain"]

_LINK_SIZE = np.array([0.24, 0.05, 0.05])
"""Link box (length along its x axis, thickness, width) in metres."""


@dataclass(frozen=True)
class ChainTracks:
    """Point tracks of an articulated chain.

    Attributes:
        ids: (F, N) int64 id of the point in each slot; a replaced track gets a new id.
        labels: (F, N) int64 ground-truth part of the point (0 = static base).
        points: (F, N, 3) float64 noisy positions in the camera frame of each frame.
        true_points: (F, N, 3) float64 noiseless positions in the camera frame.
        angles: (F, n_parts - 1) joint angles in radians.
    """

    ids: np.ndarray
    labels: np.ndarray
    points: np.ndarray
    true_points: np.ndarray
    angles: np.ndarray

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.ids.shape[0])


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def _sample_local(part: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """Local coordinates (n, 3) of points of a part: base parts in world, links in link frames."""
    if part > 0:
        return (rng.random((n, 3)) - [0.0, 0.5, 0.5]) * _LINK_SIZE
    # The static base: table top (40 %), back wall (30 %), floor from 1 m to 3 m deep (30 %).
    which = rng.choice(3, size=n, p=[0.4, 0.3, 0.3])
    u = rng.random((n, 3))
    table = np.c_[-0.45 + 0.9 * u[:, 0], 0.10 + 0.03 * u[:, 1], 1.3 + 0.4 * u[:, 2]]
    wall = np.c_[-1.0 + 2.0 * u[:, 0], -0.6 + 1.0 * u[:, 1], 2.6 + 0.02 * u[:, 2]]
    floor = np.c_[-1.0 + 2.0 * u[:, 0], 0.45 + 0.02 * u[:, 1], 1.0 + 2.0 * u[:, 2]]
    return np.where((which == 0)[:, None], table, np.where((which == 1)[:, None], wall, floor))


def _joint_angles(
    n_links: int, n_frames: int, amplitude: float, late_part: int | None
) -> np.ndarray:
    f = np.arange(n_frames) / max(n_frames - 1, 1)
    angles = np.zeros((n_frames, n_links))
    for k in range(n_links):
        # Different rates per joint so that no two links move rigidly together.
        sign = 1.0 if k % 2 == 0 else -1.0
        angles[:, k] = sign * amplitude * np.sin(np.pi * f * (1.0 + 0.35 * k)) ** 2
    if late_part is not None:
        k = late_part - 1
        start = 2.0 / 3.0
        g = np.clip((f - start) / (1.0 - start), 0.0, 1.0)
        angles[:, k] = amplitude * np.sin(0.5 * np.pi * g) ** 2
    return angles


def _link_poses(angles: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """World poses (R, t) of each link for one frame; joint k rotates link k about its axis."""
    R = np.eye(3)
    t = np.array([-0.30, 0.05, 1.45])
    poses = []
    for k, angle in enumerate(angles):
        # Alternate in-image-plane (z) and out-of-plane (y) axes: some links move in depth.
        axis = np.array([0.0, 0.0, 1.0]) if k % 2 == 0 else np.array([0.0, 1.0, 0.0])
        R = R @ _rot(axis, angle)
        poses.append((R.copy(), t.copy()))
        t = t + R @ np.array([_LINK_SIZE[0], 0.0, 0.0])
    return poses


def _camera_poses(n_frames: int, moving: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    """Poses (R, t) of the world in each camera frame: p_cam = R p_world + t."""
    poses = []
    for i in range(n_frames):
        if not moving:
            poses.append((np.eye(3), np.zeros(3)))
            continue
        s = i / max(n_frames - 1, 1)
        R = _rot(np.array([0.2, 1.0, 0.1]), np.deg2rad(12.0) * np.sin(2 * np.pi * s))
        t = np.array([0.15 * np.sin(2 * np.pi * s), 0.05 * s, 0.2 * s])
        poses.append((R, t))
    return poses


def articulated_chain(
    n_parts: int = 4,
    n_frames: int = 90,
    n_points: int = 300,
    depth_noise: float = 1.5e-3,
    lateral_noise: float = 1e-3,
    lost_per_frame: int = 0,
    late_part: int | None = None,
    moving_camera: bool = False,
    amplitude_deg: float = 35.0,
    seed: int = 0,
) -> ChainTracks:
    """Point tracks of a static base carrying a chain of ``n_parts - 1`` revolute links.

    Args:
        n_parts: number of rigid parts including the static base (2 or more).
        n_frames: number of frames F.
        n_points: number of tracks alive in every frame N.
        depth_noise: k of the depth noise sigma_z = k z^2 (m^-1); 0 for noiseless tracks.
        lateral_noise: lateral noise per metre of depth (sigma_xy = lateral_noise * z).
        lost_per_frame: tracks lost every frame, each replaced by a new point with a new id.
        late_part: a link (1 .. n_parts - 1) that stays still until the last third, then moves.
        moving_camera: move the camera along a smooth rigid trajectory.
        amplitude_deg: joint swing in degrees.
        seed: seed of every random choice.

    Returns:
        The tracks; labels are the part indices 0 .. n_parts - 1.

    Raises:
        ValueError: fewer than 2 parts, or ``late_part`` not a link.
    """
    if n_parts < 2:
        raise ValueError(f"n_parts must be at least 2, got {n_parts}")
    if late_part is not None and not 1 <= late_part < n_parts:
        raise ValueError(f"late_part must be a link 1 .. {n_parts - 1}, got {late_part}")
    rng = np.random.default_rng(seed)
    n_links = n_parts - 1
    # The base holds about 40 % of the points, the links share the rest.
    share = np.r_[0.4, np.full(n_links, 0.6 / n_links)]

    part = rng.choice(n_parts, size=n_points, p=share)
    local = np.zeros((n_points, 3))
    for p in range(n_parts):
        local[part == p] = _sample_local(p, int(np.sum(part == p)), rng)
    slot_ids = np.arange(n_points, dtype=np.int64)
    next_id = n_points

    angles = _joint_angles(n_links, n_frames, np.deg2rad(amplitude_deg), late_part)
    cameras = _camera_poses(n_frames, moving_camera)
    ids = np.zeros((n_frames, n_points), dtype=np.int64)
    labels = np.zeros((n_frames, n_points), dtype=np.int64)
    true_points = np.zeros((n_frames, n_points, 3))
    for f in range(n_frames):
        if f > 0 and lost_per_frame > 0:
            lost = rng.choice(n_points, size=lost_per_frame, replace=False)
            part[lost] = rng.choice(n_parts, size=lost_per_frame, p=share)
            for i in lost:
                local[i] = _sample_local(int(part[i]), 1, rng)[0]
            slot_ids[lost] = np.arange(next_id, next_id + lost_per_frame)
            next_id += lost_per_frame
        links = _link_poses(angles[f])
        world = local.copy()
        for k, (R, t) in enumerate(links, start=1):
            on = part == k
            world[on] = local[on] @ R.T + t
        Rc, tc = cameras[f]
        true_points[f] = world @ Rc.T + tc
        ids[f] = slot_ids
        labels[f] = part

    z = true_points[..., 2:3]
    sigma = np.concatenate(
        [lateral_noise * z, lateral_noise * z, depth_noise * z**2], axis=-1
    )
    points = true_points + sigma * rng.standard_normal(true_points.shape)
    return ChainTracks(ids=ids, labels=labels, points=points, true_points=true_points,
                       angles=angles)
