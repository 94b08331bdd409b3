"""Analytic kinematics of a synthetic scene: timestamps, camera poses, part and hand poses.

Everything here is exact and vectorised over frames; the renderer and the ground truth both use it.
Poses ``T_w_*`` are in the scene's world frame W (see ``scenes``); ``camera0`` is the optical frame
(x right, y down, z forward) of the camera at the first frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omip_py.synth.options import SynthOptions
from omip_py.synth.scenes import JointSpec, PoseProfile, SceneSpec, smoothstep

__all__ = ["Timeline", "SceneMotion", "timeline", "scene_motion", "rotations", "look_at"]

#: Normalised time the hand takes to reach for a handle before a motion and to withdraw after it.
HAND_REACH_U = 0.06


@dataclass(frozen=True)
class Timeline:
    """When the frames are taken.

    Attributes:
        stamps: (F,) seconds.
        slots: (F,) index of each frame's 30 Hz slot (gaps are dropped frames).
        u: (F,) normalised time in [0, 1] at which the scene's profiles are evaluated.
    """

    stamps: np.ndarray
    slots: np.ndarray
    u: np.ndarray


@dataclass(frozen=True)
class SceneMotion:
    """The poses of a scene at every frame.

    Attributes:
        timeline: the frame times.
        T_w_c0: (4, 4) camera pose at the first frame in W.
        T_w_ck: (F, 4, 4) camera pose per frame in W.
        T_w_part: (P, F, 4, 4) pose of each part in W (identity at rest, so at frame 0).
        values: (P, F) joint value per part (0 for the static part; for a free part the distance
            its centre has moved, metres).
        T_w_hand: (F, 4, 4) pose of the hand's frame in W.
        hand_present: (F,) bool, False where the hand is withdrawn (not in the scene).
        hand_part: (F,) int, the part the hand reaches for (-1 where none).
        T_w_crossers: (C, F, 4, 4) pose of each crossing arm's frame in W.
        crossers_present: (C, F) bool, True where a crossing arm is in the scene.
    """

    timeline: Timeline
    T_w_c0: np.ndarray
    T_w_ck: np.ndarray
    T_w_part: np.ndarray
    values: np.ndarray
    T_w_hand: np.ndarray
    hand_present: np.ndarray
    hand_part: np.ndarray
    T_w_crossers: np.ndarray | None = None
    crossers_present: np.ndarray | None = None

    @property
    def T_c0_ck(self) -> np.ndarray:
        """(F, 4, 4) camera pose per frame in camera0."""
        return _inv(self.T_w_c0)[None] @ self.T_w_ck

    @property
    def T_c0_part(self) -> np.ndarray:
        """(P, F, 4, 4) motion of each part since frame 0, in camera0 coordinates."""
        return _inv(self.T_w_c0)[None, None] @ self.T_w_part @ self.T_w_c0[None, None]


def rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (F, 3, 3) about a unit axis (3,) by angles (F,) (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s = np.sin(angles)[:, None, None]
    c = np.cos(angles)[:, None, None]
    return np.eye(3)[None] + s * K[None] + (1.0 - c) * (K @ K)[None]


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Optical-frame camera pose (4, 4) in W (z up) at ``eye`` looking at ``target``."""
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def timeline(options: SynthOptions) -> Timeline:
    """Timestamps at the nominal rate with seeded jitter and dropped slots."""
    rng = np.random.default_rng([options.seed, 1])
    slots = [0]
    slot = 0
    while len(slots) < options.frames:
        slot += 1
        if rng.random() >= options.drop_frames:
            slots.append(slot)
    slots_a = np.asarray(slots, dtype=np.int64)
    jitter = np.clip(rng.normal(0.0, 1.0, len(slots_a)), -2.5, 2.5) * options.jitter_s
    jitter[0] = 0.0
    dt = 1.0 / options.rate_hz
    rel = slots_a * dt + jitter
    duration = slots_a[-1] * dt
    u = np.clip(rel / duration, 0.0, 1.0)
    return Timeline(options.start_stamp + rel, slots_a, u)


def _inv(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    R = T[..., :3, :3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def _camera_drift(t: np.ndarray, seed: int) -> np.ndarray:
    """Smooth camera drift (F, 4, 4) in the camera frame: a few cm and degrees, identity at t=0."""
    rng = np.random.default_rng([seed, 2])
    periods = rng.uniform(3.0, 8.0, 6)
    phases = rng.uniform(0.0, 2 * np.pi, 6)
    amps = np.array([1.5, 1.5, 1.0, 0.0, 0.0, 0.0]) * np.pi / 180.0 + np.array(
        [0.0, 0.0, 0.0, 0.03, 0.02, 0.025]
    )
    tt = (t - t[0])[:, None]
    xi = amps * (np.sin(2 * np.pi * tt / periods + phases) - np.sin(phases))
    out = np.tile(np.eye(4), (len(t), 1, 1))
    for k in range(len(t)):
        w, v = xi[k, :3], xi[k, 3:]
        angle = np.linalg.norm(w)
        out[k, :3, :3] = rotations(w if angle > 0 else np.array([0, 0, 1.0]), np.array([angle]))[0]
        out[k, :3, 3] = v
    return out


def _camera_sweep(u: np.ndarray, seed: int) -> np.ndarray:
    """A deliberate camera move (F, 4, 4) in the camera frame: 15 cm along a random direction
    across the view and a 10 degree turn about the vertical, smoothly over the recording, with a
    small seeded wobble; identity at u = 0."""
    rng = np.random.default_rng([seed, 12])
    phi = rng.uniform(0.0, 2 * np.pi)
    direction = np.array([np.cos(phi), 0.3 * np.sin(phi), 0.2 * rng.uniform(-1, 1)])
    direction /= np.linalg.norm(direction)
    s = smoothstep(u)
    phase = rng.uniform(0, 1)
    wobble = 0.005 * (np.sin(2 * np.pi * (3.0 * u + phase)) - np.sin(2 * np.pi * phase))
    out = np.tile(np.eye(4), (len(u), 1, 1))
    turn = np.sign(rng.uniform(-1, 1)) * 10.0 * np.pi / 180.0
    # About the camera's y axis (down in the image): a pan; a little tilt about x as well.
    axis = np.array([0.15, 1.0, 0.0]) / np.linalg.norm([0.15, 1.0, 0.0])
    out[:, :3, :3] = rotations(axis, turn * s)
    out[:, :3, 3] = 0.15 * s[:, None] * direction[None] + wobble[:, None] * np.array([0, 1.0, 0])
    return out


def _crossers(scene: SceneSpec, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses (C, F, 4, 4) and presence (C, F) of the scene's crossing arms."""
    C, F = len(scene.crossers), len(u)
    T = np.tile(np.eye(4), (C, F, 1, 1))
    present = np.zeros((C, F), dtype=bool)
    for c, arm in enumerate(scene.crossers):
        s = smoothstep((u - arm.u0) / max(arm.u1 - arm.u0, 1e-9))
        T[c, :, :3, 3] = (np.asarray(arm.start)[None]
                          + s[:, None] * (np.asarray(arm.end) - np.asarray(arm.start))[None])
        present[c] = (u >= arm.u0) & (u <= arm.u1)
    return T, present


def _joint_motion(joint: JointSpec, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Motion (F, 4, 4) of a joint in its parent's frame, and its values (F,)."""
    F = len(u)
    T = np.tile(np.eye(4), (F, 1, 1))
    if joint.type == "disconnected":
        return _free_motion(joint.pose_profile, u)
    q = joint.profile(u)
    axis = np.asarray(joint.axis, dtype=float)
    if joint.type == "prismatic":
        T[:, :3, 3] = q[:, None] * axis[None]
    elif joint.type == "revolute":
        R = rotations(axis, q)
        p = np.asarray(joint.point, dtype=float)
        T[:, :3, :3] = R
        T[:, :3, 3] = p[None] - R @ p
    else:
        raise ValueError(f"unknown joint type {joint.type!r}")
    return T, q


def _free_motion(profile: PoseProfile, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    F = len(u)
    c = np.asarray(profile.center, dtype=float)
    t = np.stack([profile.tx(u), profile.ty(u), profile.tz(u)], axis=1)
    R = (
        rotations(np.array([0.0, 0.0, 1.0]), profile.yaw(u))
        @ rotations(np.array([0.0, 1.0, 0.0]), profile.pitch(u))
        @ rotations(np.array([1.0, 0.0, 0.0]), profile.roll(u))
    )
    T = np.tile(np.eye(4), (F, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = c[None] + t - R @ c
    return T, np.linalg.norm(t, axis=1)


def _hand(scene: SceneSpec, u: np.ndarray, T_w_part: np.ndarray):
    """Hand pose (F, 4, 4), presence (F,) and grasped part (F,) from the parts' motion intervals."""
    F = len(u)
    grasps = []  # (u_start, u_end, part)
    for i, part in enumerate(scene.parts):
        if part.joint is None or part.handle is None:
            continue
        for a, b in part.joint.moving_intervals():
            grasps.append((a, b, i))
    grasps.sort()
    T = np.tile(np.eye(4), (F, 1, 1))
    present = np.zeros(F, dtype=bool)
    which = np.full(F, -1, dtype=np.int64)
    retreat = np.ones(F)
    for a, b, i in grasps:
        span = (u >= a - HAND_REACH_U) & (u <= b + HAND_REACH_U) & (which < 0)
        if not span.any():
            continue
        reach = np.minimum(smoothstep((u - (a - HAND_REACH_U)) / HAND_REACH_U),
                           1.0 - smoothstep((u - b) / HAND_REACH_U))
        which[span] = i
        retreat[span] = 1.0 - reach[span]
        handle = np.eye(4)
        handle[:3, 3] = scene.parts[i].handle
        T[span] = T_w_part[i, span] @ handle
    # Withdrawing moves the hand back towards the camera and up, out of the way.
    T[:, :3, 3] += retreat[:, None] * np.array([0.0, -0.6, 0.3])[None]
    present = (which >= 0) & (retreat < 0.999)
    return T, present, which


def scene_motion(scene: SceneSpec, options: SynthOptions, at: Timeline | None = None
                 ) -> SceneMotion:
    """All poses of a scene at the frames of ``options`` (or at the moments ``at``)."""
    tl = at or timeline(options)
    F = len(tl.u)
    P = len(scene.parts)
    T_w_part = np.tile(np.eye(4), (P, F, 1, 1))
    values = np.zeros((P, F))
    for i, part in enumerate(scene.parts):
        if part.joint is None:
            continue
        D, values[i] = _joint_motion(part.joint, tl.u)
        T_w_part[i] = T_w_part[part.parent] @ D
    T_w_c0 = look_at(np.asarray(scene.eye), np.asarray(scene.target))
    if options.camera == "moving":
        T_w_ck = T_w_c0[None] @ _camera_drift(tl.stamps, options.seed)
    elif options.camera == "sweep":
        T_w_ck = T_w_c0[None] @ _camera_sweep(tl.u, options.seed)
    else:
        T_w_ck = np.tile(T_w_c0, (F, 1, 1))
    T_hand, present, which = _hand(scene, tl.u, T_w_part)
    if not options.hand:
        present = np.zeros(F, dtype=bool)
    T_cross, cross_present = _crossers(scene, tl.u)
    return SceneMotion(tl, T_w_c0, T_w_ck, T_w_part, values, T_hand, present, which,
                       T_cross, cross_present)
