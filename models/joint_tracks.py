"""Generated pose tracks of single joints with known ground truth, for tests and benchmarks.

A track is the pose of one part relative to a fixed reference over time: at rest for a few frames,
then moved along its joint with a smooth (raised-cosine) profile. Noise is a right perturbation
``T Exp([n_rot; n_pos])`` with independent per-axis Gaussian components; an outlier replaces a
pose by one perturbed by 10-30 deg and 5-20 cm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

from omip_py.models import se3
from omip_py.models.joint_models import cross

__all__ = [
    "GeneratedTrack",
    "generate_track",
    "poses_to_track",
    "motion_extent",
    "significant_frame",
    "axis_error_deg",
    "line_distance",
    "TRACK_KINDS",
    "SUITE_KINDS",
    "LoggedTrackSpec",
    "logged_track",
    "track_suite",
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
        # gtsam's stubs leave its Quaternion's accessors untyped.
        q: Any = gtsam.Rot3(T[:3, :3]).toQuaternion()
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
    c = abs(float(np.dot(axis, truth)) / float(np.linalg.norm(axis) * np.linalg.norm(truth)))
    return float(np.rad2deg(np.arccos(min(c, 1.0))))


def line_distance(point: np.ndarray, axis_point: np.ndarray, axis: np.ndarray) -> float:
    """Distance (m) of a point from the line through ``axis_point`` along the unit ``axis``."""
    d = point - axis_point
    return float(np.linalg.norm(d - np.dot(d, axis) * axis))


# -------------------------------------------------------------------------------------------
# A suite of tracks that imitates real logging
# -------------------------------------------------------------------------------------------
SUITE_KINDS = ("prismatic", "revolute", "rigid", "free")


@dataclass(frozen=True)
class LoggedTrackSpec:
    """What a logged track looks like: the joint, the sampling and the faults of the logger.

    Attributes:
        kind: one of ``SUITE_KINDS``.
        positions_only: a 3-DoF track (a tracked handle); else 6-DoF poses (a marker).
        n: number of samples.
        extent: travel (m, prismatic) or opening angle (rad, revolute); unused otherwise.
        radius: distance of the tracked point from a revolute axis (m).
        horizontal: a revolute axis along camera x (a dishwasher, a lid) rather than y (a door).
        rot_noise_deg, pos_noise_m: per-axis noise std.
        outlier_rate: share of samples replaced by gross outliers (10-30 deg, 5-20 cm).
        flip_rate: share of samples (6-DoF) whose orientation flips by half a turn for one
            sample (a marker read from its wrong side) while the position stays right.
        stops: number of pauses during the motion.
        reversal: the motion goes back part of the way and then forward again.
        irregular: the samples are irregularly spaced in time, with a few long gaps, and the
            track carries no stamps (the estimator assumes a constant rate).
        seed: random seed of the geometry, profile, noise and faults.
    """

    kind: str
    positions_only: bool
    n: int
    extent: float
    radius: float
    horizontal: bool
    rot_noise_deg: float
    pos_noise_m: float
    outlier_rate: float
    flip_rate: float
    stops: int
    reversal: bool
    irregular: bool
    seed: int

    @property
    def joint_type(self) -> str:
        """The true joint type."""
        return {"free": "disconnected"}.get(self.kind, self.kind)

    @property
    def label(self) -> str:
        """A short description, for tables."""
        dof = "3dof" if self.positions_only else "6dof"
        ext = (
            f"{100 * self.extent:.0f}cm"
            if self.kind == "prismatic"
            else f"{np.rad2deg(self.extent):.0f}deg r{self.radius:.2f}"
            if self.kind == "revolute"
            else ""
        )
        faults = "".join(
            [
                "s" * self.stops,
                "R" if self.reversal else "",
                "i" if self.irregular else "",
                "f" if self.flip_rate > 0 else "",
            ]
        )
        return (
            f"{self.kind}/{dof} n{self.n} {ext} {1000 * self.pos_noise_m:.0f}mm"
            f"{'' if self.positions_only else f'/{self.rot_noise_deg:.1f}deg'}"
            f" out{100 * self.outlier_rate:.0f}% {faults}"
        ).replace("  ", " ")


def _waypoint_profile(u: np.ndarray, waypoints: list[tuple[float, float]]) -> np.ndarray:
    """Raised-cosine interpolation of (time, value) waypoints at normalised times u (N,)."""
    t = np.array([w[0] for w in waypoints])
    v = np.array([w[1] for w in waypoints])
    k = np.clip(np.searchsorted(t, u, side="right") - 1, 0, len(t) - 2)
    s = np.clip((u - t[k]) / np.maximum(t[k + 1] - t[k], 1e-9), 0.0, 1.0)
    return v[k] + (v[k + 1] - v[k]) * 0.5 * (1.0 - np.cos(np.pi * s))


def _profile_waypoints(
    spec: LoggedTrackSpec, rng: np.random.Generator
) -> list[tuple[float, float]]:
    """Normalised (time, value) waypoints: rest, opening with stops and a reversal, rest."""
    start, end = rng.uniform(0.03, 0.12), rng.uniform(0.85, 0.97)
    levels = [0.0]
    if spec.reversal:
        peak = rng.uniform(0.6, 0.9)
        levels += [peak, peak - rng.uniform(0.25, 0.5) * peak, 1.0]
    else:
        levels += [1.0]
    # Stops: a level repeated (the value holds) inside an opening segment.
    for _ in range(spec.stops):
        i = int(rng.integers(1, len(levels)))
        mid = levels[i - 1] + rng.uniform(0.3, 0.7) * (levels[i] - levels[i - 1])
        levels[i:i] = [mid, mid]
    times = np.linspace(start, end, len(levels))
    return [(0.0, 0.0)] + list(zip(times.tolist(), levels, strict=True)) + [(1.0, 1.0)]


def _sample_times(spec: LoggedTrackSpec, rng: np.random.Generator) -> np.ndarray:
    """Normalised sample times in [0, 1] (N,), regular or irregular with a few long gaps."""
    if not spec.irregular:
        return np.linspace(0.0, 1.0, spec.n)
    gaps = rng.lognormal(0.0, 0.5, spec.n - 1)
    n_long = max(1, spec.n // 40)
    gaps[rng.choice(spec.n - 1, size=n_long, replace=False)] *= rng.uniform(4.0, 10.0, n_long)
    t = np.concatenate([[0.0], np.cumsum(gaps)])
    return t / t[-1]


def _free_poses(u: np.ndarray, T0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A smooth free motion from T0: rotation and translation each a sum of random sinusoids
    of 0.5-2 cycles over the track (amplitudes 20-60 deg and 8-25 cm), no joint explains it."""
    out = np.repeat(T0[None], len(u), axis=0)
    amp_w = np.deg2rad(rng.uniform(20.0, 60.0, 3))
    amp_v = rng.uniform(0.08, 0.25, 3)
    freq = rng.uniform(0.5, 2.0, (2, 6))
    phase = rng.uniform(0.0, 2.0 * np.pi, (2, 6))
    amp = np.concatenate([amp_w, amp_v])
    for k, s in enumerate(u):
        c = np.sin(2 * np.pi * freq * s + phase) - np.sin(phase)
        xi = amp * c.sum(axis=0) / 2.0
        D = se3.make_pose(se3.exp(np.concatenate([xi[:3], np.zeros(3)]))[:3, :3], xi[3:])
        out[k] = se3.make_pose(D[:3, :3] @ T0[:3, :3], T0[:3, 3] + D[:3, 3])
    return out


def logged_track(spec: LoggedTrackSpec) -> GeneratedTrack:
    """A track of one part as a real logger records it (see ``LoggedTrackSpec``).

    The tracked point (a handle, a marker) sits ``spec.radius`` from a revolute axis; the motion
    follows waypoints with rests at both ends, optional stops and a reversal. Stamps are those
    the estimator should be given: the true sample times for regular sampling at 30 Hz, and a
    constant 30 Hz for irregular sampling (the logger records no stamps).

    Returns:
        The GeneratedTrack (``kind`` is the spec's kind; ``poses`` hold identity rotations for a
        positions-only track).
    """
    rng = np.random.default_rng(spec.seed)
    n = spec.n
    R0 = se3.exp(np.concatenate([rng.normal(0, 0.5, 3), np.zeros(3)]))[:3, :3]
    t0 = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.8, 1.6)])
    T0 = se3.make_pose(R0, t0)
    u = _sample_times(spec, rng)
    values = np.zeros(n)
    axis = point = None
    truth = np.repeat(T0[None], n, axis=0)
    if spec.kind in ("prismatic", "revolute"):
        values = spec.extent * _waypoint_profile(u, _profile_waypoints(spec, rng))
    if spec.kind == "prismatic":
        a = rng.normal(size=3)
        axis = a / np.linalg.norm(a)
        for k in range(n):
            truth[k] = se3.exp(np.concatenate([np.zeros(3), values[k] * axis])) @ T0
    elif spec.kind == "revolute":
        axis = np.array([1.0, 0.0, 0.0]) if spec.horizontal else np.array([0.0, 1.0, 0.0])
        tilt = se3.exp(np.concatenate([rng.normal(0, 0.05, 3), np.zeros(3)]))[:3, :3]
        axis = tilt @ axis
        w = cross(axis, rng.normal(size=3))
        w /= np.linalg.norm(w)
        point = t0 - spec.radius * w
        g = np.concatenate([axis, cross(point, axis)])
        for k in range(n):
            truth[k] = se3.exp(values[k] * g) @ T0
    elif spec.kind == "free":
        truth = _free_poses(u, T0, rng)
    elif spec.kind != "rigid":
        raise ValueError(f"unknown kind {spec.kind!r}; known: {', '.join(SUITE_KINDS)}")
    sr, sp = np.deg2rad(spec.rot_noise_deg), spec.pos_noise_m
    poses = truth.copy()
    for k in range(n):
        noise = np.concatenate([rng.normal(0, sr, 3), rng.normal(0, sp, 3)])
        poses[k] = truth[k] @ se3.exp(noise)
    outliers = np.zeros(n, bool)
    n_out = int(round(spec.outlier_rate * n))
    if n_out:
        idx = rng.choice(np.arange(1, n), size=n_out, replace=False)
        outliers[idx] = True
        for k in idx:
            d_rot, d_pos = rng.normal(size=3), rng.normal(size=3)
            gross = np.concatenate(
                [
                    d_rot / np.linalg.norm(d_rot) * np.deg2rad(rng.uniform(10, 30)),
                    d_pos / np.linalg.norm(d_pos) * rng.uniform(0.05, 0.2),
                ]
            )
            poses[k] = poses[k] @ se3.exp(gross)
    n_flip = int(round(spec.flip_rate * n)) if not spec.positions_only else 0
    if n_flip:
        free = np.nonzero(~outliers[1:])[0] + 1
        for k in rng.choice(free, size=min(n_flip, free.size), replace=False):
            # Half a turn about an axis in the marker's plane: the position is unchanged.
            ang = rng.uniform(0.0, 2.0 * np.pi)
            flip = se3.exp(np.array([np.pi * np.cos(ang), np.pi * np.sin(ang), 0.0, 0, 0, 0]))
            poses[k] = poses[k] @ flip
            outliers[k] = True
    if spec.positions_only:
        poses[:, :3, :3] = np.eye(3)
    stamps = np.arange(n) / 30.0 if spec.irregular else u * (n - 1) / 30.0
    first_move = np.nonzero(np.abs(values) > 1e-9)[0]
    return GeneratedTrack(
        kind=spec.kind,
        joint_type=spec.joint_type,
        poses=poses,
        true_poses=truth,
        values=values,
        axis=axis,
        point=point,
        onset=int(first_move[0]) if first_move.size else 0,
        stamps=stamps,
        outliers=outliers,
    )


def track_suite(count: int = 320, seed: int = 0) -> list[LoggedTrackSpec]:
    """A suite of logged-track specs spanning what real logging produces (fixed seeds).

    Kinds cycle prismatic, revolute, rigid, free, and 3-DoF and 6-DoF alternate in pairs, so any
    prefix of the suite is balanced. Per track: 20-400 samples (log-uniform), noise 1-10 mm and
    0.5-3 deg, outliers 0-5 %, in a third of the 6-DoF tracks orientation flips (1-3 %),
    opening angles 20-120 deg, radii 0.2-0.7 m, travels 5-40 cm, up to two stops, reversals
    in a quarter, irregular sampling in a quarter.

    Args:
        count: number of tracks.
        seed: seed of the suite (each track's own seed derives from it).
    """
    rng = np.random.default_rng(seed)
    specs = []
    for i in range(count):
        kind = SUITE_KINDS[i % 4]
        positions_only = (i // 4) % 2 == 0
        n = int(round(np.exp(rng.uniform(np.log(20), np.log(400)))))
        if kind == "prismatic":
            extent = float(rng.uniform(0.05, 0.40))
        else:
            extent = float(np.deg2rad(rng.uniform(20.0, 120.0)))
        flips = (not positions_only) and rng.uniform() < 1 / 3
        specs.append(
            LoggedTrackSpec(
                kind=kind,
                positions_only=positions_only,
                n=n,
                extent=extent,
                radius=float(rng.uniform(0.2, 0.7)),
                horizontal=bool(rng.uniform() < 0.3),
                rot_noise_deg=float(rng.uniform(0.5, 3.0)),
                pos_noise_m=float(np.exp(rng.uniform(np.log(0.001), np.log(0.01)))),
                outlier_rate=float(rng.choice([0.0, 0.01, 0.02, 0.03, 0.05])),
                flip_rate=float(rng.uniform(0.01, 0.03)) if flips else 0.0,
                stops=int(rng.choice([0, 0, 1, 2])),
                reversal=bool(rng.uniform() < 0.25),
                irregular=bool(rng.uniform() < 0.25),
                seed=int(rng.integers(0, 2**31 - 1)),
            )
        )
    return specs
