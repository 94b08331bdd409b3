"""Analytic 3D point tracks of a synthetic scene, without rendering.

Points are sampled on the part surfaces that the camera sees (facing it, inside the image, not
hidden by any box, the hand included), fixed in their part and moved with its exact pose. A point
is tracked while it stays visible and is not randomly lost; every lost point is replaced at once by
a new visible point with a new id (ids are never reused), drawn from the parts in proportion to
their visible area (each part gets at least a fair share, so small moving parts are not starved).
This is what an ideal feature tracker delivers, and it feeds the tests of the segmentation and
rigid-body levels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omip_py.synth.kinematics import SceneMotion, scene_motion
from omip_py.synth.options import SynthOptions
from omip_py.synth.scenes import SceneSpec, get_scene
from omip_py.synth.truth import OCCLUDER_LABEL

__all__ = ["PointTracks", "point_tracks"]

#: A surface seen at a more grazing angle than this (cosine to the line of sight) is not tracked.
_MIN_FACING_COS = 0.1
#: Share of the points on the hand while it is in view.
_HAND_SHARE = 0.08


@dataclass(frozen=True)
class PointTracks:
    """3D tracks of surface points of a synthetic scene.

    Columns are points; a point lives from its birth until it is lost, never to return.

    Attributes:
        ids: (N,) int64 point ids, unique, in order of birth.
        labels: (N,) int64 part index of each point (``OCCLUDER_LABEL`` for points on the hand).
        positions_c0: (F, N, 3) positions in camera0 (with ``noise_m`` noise where alive); also
            given, exact, outside a point's life.
        positions_ck: (F, N, 3) the same positions in the camera frame of each frame.
        alive: (F, N) bool, True while the point is tracked.
        stamps: (F,) seconds.
        part_names: the scene's part names.
    """

    ids: np.ndarray
    labels: np.ndarray
    positions_c0: np.ndarray
    positions_ck: np.ndarray
    alive: np.ndarray
    stamps: np.ndarray
    part_names: tuple[str, ...]

    def at(self, frame: int, camera0: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The points alive at a frame: ids (M,), positions (M, 3), labels (M,)."""
        m = self.alive[frame]
        pos = self.positions_c0 if camera0 else self.positions_ck
        return self.ids[m], pos[frame, m], self.labels[m]


class _Geometry:
    """The boxes of a scene with their poses per frame, for sampling and visibility."""

    def __init__(self, scene: SceneSpec, motion: SceneMotion, options: SynthOptions):
        self.motion = motion
        self.options = options
        centers, halves, owner = [], [], []
        for i, part in enumerate(scene.parts):
            for b in part.boxes:
                centers.append(b.center)
                halves.append(b.half)
                owner.append(i)
        for b in scene.hand_boxes:
            centers.append(b.center)
            halves.append(b.half)
            owner.append(OCCLUDER_LABEL)
        self.centers = np.array(centers)
        self.halves = np.array(halves)
        self.owner = np.array(owner)
        self.T_ck_w = np.linalg.inv(motion.T_w_ck)
        self.eye = motion.T_w_ck[:, :3, 3]

    def pose(self, label: int, k: int) -> np.ndarray:
        """Pose (4, 4) in W at frame k of a part (or of the hand for ``OCCLUDER_LABEL``)."""
        if label == OCCLUDER_LABEL:
            return self.motion.T_w_hand[k]
        return self.motion.T_w_part[label, k]

    def present(self, label: int, k: int) -> bool:
        return label != OCCLUDER_LABEL or bool(self.motion.hand_present[k])

    def sample(self, label: int, m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """m points (m, 3) and normals (m, 3) uniform on the surface of a label, in its frame."""
        sel = np.nonzero(self.owner == label)[0]
        c, h = self.centers[sel], self.halves[sel]
        # Face f of a box: normal axis f // 2, sign (-1, +1)[f % 2]; area from the other two axes.
        areas = np.stack([4 * h[:, 1] * h[:, 2], 4 * h[:, 0] * h[:, 2], 4 * h[:, 0] * h[:, 1]], 1)
        areas = np.repeat(areas, 2, axis=1).reshape(-1)
        pick = rng.choice(areas.size, size=m, p=areas / areas.sum())
        box, face = pick // 6, pick % 6
        axis, sign = face // 2, np.where(face % 2 == 0, -1.0, 1.0)
        local = rng.uniform(-1.0, 1.0, (m, 3))
        local[np.arange(m), axis] = sign
        pts = c[box] + local * h[box]
        normals = np.zeros((m, 3))
        normals[np.arange(m), axis] = sign
        return pts, normals

    def visible(self, labels: np.ndarray, local: np.ndarray, normals: np.ndarray, k: int
                ) -> np.ndarray:
        """(M,) bool: points (their labels, local points and normals) seen by the camera at k."""
        M = len(labels)
        pw = np.empty((M, 3))
        nw = np.empty((M, 3))
        ok = np.ones(M, dtype=bool)
        for lab in np.unique(labels):
            s = labels == lab
            T = self.pose(int(lab), k)
            pw[s] = local[s] @ T[:3, :3].T + T[:3, 3]
            nw[s] = normals[s] @ T[:3, :3].T
            ok[s] &= self.present(int(lab), k)
        eye = self.eye[k]
        ray = eye[None] - pw
        dist = np.linalg.norm(ray, axis=1)
        ok &= np.einsum("ij,ij->i", nw, ray) > _MIN_FACING_COS * dist
        T_ck_w = self.T_ck_w[k]
        pc = pw @ T_ck_w[:3, :3].T + T_ck_w[:3, 3]
        opt = self.options
        z = pc[:, 2]
        ok &= z > opt.min_range_m
        with np.errstate(divide="ignore", invalid="ignore"):
            u = opt.fx * pc[:, 0] / z + opt.cx
            v = opt.fy * pc[:, 1] / z + opt.cy
        ok &= (u >= 0) & (u <= opt.width - 1) & (v >= 0) & (v <= opt.height - 1)
        return ok & ~self._occluded(pw, k)

    def _occluded(self, pw: np.ndarray, k: int) -> np.ndarray:
        """(M,) bool: the segment from the eye to each point crosses a box before the point."""
        present = np.array([self.present(int(lab), k) for lab in self.owner])
        owners = self.owner[present]
        poses = np.stack([self.pose(int(lab), k) for lab in owners])
        R, t = poses[:, :3, :3], poses[:, :3, 3]
        c, h = self.centers[present], self.halves[present]
        B = len(owners)
        # Local coordinates of every point in every box with one matrix product: x_l = R^T (x - t).
        R_cat = R.transpose(1, 0, 2).reshape(3, 3 * B)
        shift = (np.einsum("bj,bji->bi", t, R) + c).reshape(1, B, 3)
        e_l = (self.eye[k] @ R_cat).reshape(1, B, 3) - shift
        p_l = (pw @ R_cat).reshape(-1, B, 3) - shift
        d = p_l - e_l
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-h[None] - e_l) / d
            t2 = (h[None] - e_l) / d
        tmin = np.minimum(t1, t2).max(axis=2)
        tmax = np.maximum(t1, t2).min(axis=2)
        return np.any((tmin < tmax) & (tmax > 0) & (tmin < 1.0 - 1e-5), axis=1)


class _Pool:
    """Candidate surface points of one label, pre-filtered to those visible at some frame."""

    def __init__(self, geo: _Geometry, label: int, rng: np.random.Generator):
        self.geo, self.label, self.rng = geo, label, rng
        F = len(geo.eye)
        self.probe = sorted({0, F // 4, F // 2, (3 * F) // 4, F - 1})
        self.local = np.zeros((0, 3))
        self.normal = np.zeros((0, 3))
        self.cursor = 0

    def _refill(self, k: int) -> None:
        m = 4096
        p, n = self.geo.sample(self.label, m, self.rng)
        keep = np.zeros(m, dtype=bool)
        for f in sorted(set(self.probe) | {k}):
            keep |= self.geo.visible(np.full(m, self.label), p, n, f)
        self.local, self.normal, self.cursor = p[keep], n[keep], 0

    def draw(self, need: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Up to ``need`` points (local (n, 3), normals (n, 3)) of the label visible at frame k."""
        got_p, got_n = [], []
        have = 0
        for _ in range(12):
            if self.cursor >= len(self.local):
                self._refill(k)
                if not len(self.local):
                    break
            stop = min(self.cursor + max(4 * (need - have), 32), len(self.local))
            p, n = self.local[self.cursor:stop], self.normal[self.cursor:stop]
            ok = np.nonzero(self.geo.visible(np.full(len(p), self.label), p, n, k))[0]
            ok = ok[: need - have]
            got_p.append(p[ok])
            got_n.append(n[ok])
            have += len(ok)
            self.cursor = stop if have < need else self.cursor + int(ok[-1]) + 1
            if have >= need:
                break
        if not got_p:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return np.concatenate(got_p), np.concatenate(got_n)


def point_tracks(
    name: str,
    options: SynthOptions | None = None,
    n_points: int = 300,
    noise_m: float = 0.0,
    lost_per_frame: float = 0.0,
) -> PointTracks:
    """Analytic point tracks of a scene: what an ideal tracker would follow.

    Args:
        name: one of ``list_scenes()``.
        options: scene options (frames, seed, camera, hand, ...); defaults if None. The points are
            drawn from a generator seeded by ``options.seed``.
        n_points: number of points alive at every frame.
        noise_m: standard deviation (m) of the isotropic Gaussian noise added to every alive
            position (in the camera frame, then carried into camera0).
        lost_per_frame: probability that an alive point is lost at a frame (and replaced).

    Returns:
        The PointTracks; N >= n_points columns (one per point ever alive).

    Raises:
        UsageError: unknown scene.
    """
    options = options or SynthOptions()
    scene = get_scene(name, options.seed)
    motion = scene_motion(scene, options)
    geo = _Geometry(scene, motion, options)
    rng = np.random.default_rng([options.seed, 3])
    F = len(motion.timeline.stamps)
    labels_all = [i for i in range(len(scene.parts))]
    weights = _part_weights(geo, labels_all, rng)

    pools = {lab: _Pool(geo, lab, rng) for lab in labels_all + [OCCLUDER_LABEL]}
    col_label: list[np.ndarray] = []
    col_local: list[np.ndarray] = []
    col_normal: list[np.ndarray] = []
    col_birth: list[np.ndarray] = []

    def spawn(k: int, count: int) -> None:
        if count <= 0:
            return
        cand = labels_all + ([OCCLUDER_LABEL] if geo.present(OCCLUDER_LABEL, k) else [])
        w = np.array([weights[lab] if lab >= 0 else _HAND_SHARE for lab in cand])
        picks = rng.choice(len(cand), size=count, p=w / w.sum())
        short = 0
        # The static part comes last so that it can make up for parts hardly visible now.
        for j in sorted(range(len(cand)), key=lambda j: cand[j] == 0):
            need = int(np.sum(picks == j)) + (short if cand[j] == 0 else 0)
            if need == 0:
                continue
            p, n = pools[cand[j]].draw(need, k)
            short += need - len(p)
            col_label.append(np.full(len(p), cand[j], dtype=np.int64))
            col_local.append(p)
            col_normal.append(n)
            col_birth.append(np.full(len(p), k))

    spawn(0, n_points)
    death_at: dict[int, int] = {}
    alive_cols = np.arange(sum(len(a) for a in col_label))
    for k in range(1, F):
        labels_now = np.concatenate(col_label)
        local_now = np.concatenate(col_local)
        normal_now = np.concatenate(col_normal)
        vis = geo.visible(labels_now[alive_cols], local_now[alive_cols], normal_now[alive_cols], k)
        lost = ~vis | (rng.random(alive_cols.size) < lost_per_frame)
        for c in alive_cols[lost]:
            death_at[int(c)] = k
        n_before = len(labels_now)
        spawn(k, int(lost.sum()))
        n_after = sum(len(a) for a in col_label)
        alive_cols = np.concatenate([alive_cols[~lost], np.arange(n_before, n_after)])

    labels = np.concatenate(col_label)
    local = np.concatenate(col_local)
    birth = np.concatenate(col_birth)
    N = len(labels)
    death = np.full(N, F)
    for c, k in death_at.items():
        death[c] = k
    pw = np.empty((F, N, 3))
    for lab in np.unique(labels):
        s = labels == lab
        T = motion.T_w_hand if lab == OCCLUDER_LABEL else motion.T_w_part[lab]
        pw[:, s] = np.einsum("fij,nj->fni", T[:, :3, :3], local[s]) + T[:, None, :3, 3]
    T_ck_w = geo.T_ck_w
    pos_ck = np.einsum("fij,fnj->fni", T_ck_w[:, :3, :3], pw) + T_ck_w[:, None, :3, 3]
    frames = np.arange(F)[:, None]
    alive = (frames >= birth[None]) & (frames < death[None])
    if noise_m > 0:
        noise = np.random.default_rng([options.seed, 4]).normal(0.0, noise_m, pos_ck.shape)
        pos_ck = pos_ck + noise * alive[..., None]
    T_c0_ck = motion.T_c0_ck
    pos_c0 = np.einsum("fij,fnj->fni", T_c0_ck[:, :3, :3], pos_ck) + T_c0_ck[:, None, :3, 3]
    return PointTracks(
        ids=np.arange(N, dtype=np.int64),
        labels=labels,
        positions_c0=pos_c0,
        positions_ck=pos_ck,
        alive=alive,
        stamps=motion.timeline.stamps,
        part_names=scene.part_names,
    )


def _part_weights(geo: _Geometry, labels: list[int], rng: np.random.Generator) -> dict[int, float]:
    """Share of the points per part: its visible area at frame 0, at least half a fair share."""
    m = 2000
    vis_area = []
    for lab in labels:
        sel = geo.owner == lab
        h = geo.halves[sel]
        area = float(np.sum(8 * (h[:, 0] * h[:, 1] + h[:, 1] * h[:, 2] + h[:, 0] * h[:, 2])))
        p, n = geo.sample(lab, m, rng)
        vis_area.append(area * float(geo.visible(np.full(m, lab), p, n, 0).mean()))
    share = np.array(vis_area) / max(sum(vis_area), 1e-12)
    share = np.maximum(share, 0.5 / len(labels))
    share /= share.sum()
    return {lab: float(s) for lab, s in zip(labels, share, strict=True)}
