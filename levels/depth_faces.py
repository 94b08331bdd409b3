"""Parts seen by their depth: the faces that came in front of the static scene's first surface.

A part with no texture to speak of (a plain white door, a dark drawer front) gives level 1 a
handful of corners, too few to found a body or to fix its pose. Its depth shows it all the same:
once it moves towards the camera, the samples of its faces lie in front of the first surface
(``levels/free_space.py``), in space that was seen empty.

**Birth.** Every ``face_step_px``-th pixel of the frame is carried into camera0; the samples in
front of the first surface that no body claims split into connected regions. A region of at
least ``face_min_samples`` whose samples lie mostly on planes (RANSAC, then least squares on the
inliers) is a moving part: a body is founded on it at the frame, with its planes as its faces.

**Tracking.** Each frame, the region in front that overlaps the body's last footprint (widened by
``face_search_samples``) most is the body's now; the planes found in it, matched to the body's
faces by their predicted normals, measure its pose. A plane fixes three of the six degrees of
freedom: the two turns about axes in it and the shift along its normal. The pose is the least
motion from the prediction that takes the predicted faces onto the measured ones: what the planes
leave free (a shift along a face, a turn about its normal) stays where the prediction puts it, and
the body's velocity in those directions is held at zero. For the parts of furniture that is the
motion itself: a hinge lies in (or within a thickness of) the face it carries -- a door, a lid, a
bottom-hinged flap -- so every point of that face moves along its normal, and a drawer moves
along its front's normal. Once level 3 knows the joint, its prediction carries what the planes
do not see. The faces are those found at the founding (a side of a drawer that comes into view
later is not added).

What it cannot see: a part moving away from the camera, or along its own face (a pane sliding in
its plane), does not come in front of the first surface, and a non-planar part (a hand) does not
make a face.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from omip_py.config import RigidBodiesConfig
from omip_py.estimator import DepthView
from omip_py.levels.free_space import FreeSpace
from omip_py.models import se3
from omip_py.models.body_ekf import centred_covariance

__all__ = [
    "Face",
    "FaceFit",
    "FrontView",
    "face_covariance",
    "find_faces",
    "front_view",
    "dilate",
    "least_motion",
    "measure_faces",
    "observed_twist",
    "plane_of",
    "rest_motion",
    "turn_between",
]

_RANSAC_ITERATIONS = 64
"""Plane hypotheses per plane sought; with half the samples on the plane, 64 draws of three
miss it with probability (1 - 1/8)^64 < 1e-3."""
_SCORED = 400
"""Samples a plane hypothesis is scored on."""
_MAX_PLANES = 3
"""Planes sought per region: a box's front and two sides."""
_LEAST_MOTION_STEPS = 3
"""Gauss-Newton steps of the least motion (the planes are linear in a small motion; three steps
take a 10-degree turn of a frame to well under the fit's noise)."""
_INDEPENDENT_SAMPLES = 100
"""A plane's fit carries at most the information of this many independent samples (the depth
errors of neighbouring samples are correlated)."""


@dataclass
class Face:
    """One plane of a body seen by depth, in the body's frame.

    Attributes:
        normal_b: unit normal (3,), facing the camera when found.
        offset_b: ``normal_b . x`` on the plane.
    """

    normal_b: np.ndarray
    offset_b: float


@dataclass
class FaceTrack:
    """What a body seen by its depth keeps between frames.

    Attributes:
        faces: its planes.
        footprint: (h, w) bool on the sample grid: the samples of its faces last measured.
        centre_b: the centre (3,) of its samples when founded, in the body frame: the point the
            least motion turns about.
    """

    faces: list[Face]
    footprint: np.ndarray
    centre_b: np.ndarray
    samples_b: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """Body-frame points of its samples when founded (a few hundred)."""
    confirmed: bool = False
    """Whether it has moved since its founding by a body's birth minimum
    (``birth_min_translation_m`` at its centre, or ``birth_min_rotation_deg``): a part that
    came in front and rests there is not founded."""


@dataclass(frozen=True)
class FrontView:
    """One frame's depth samples, in camera0, and which lie in front of the first surface.

    Attributes:
        points: (h, w, 3) camera0 coordinates (NaN where invalid).
        front: (h, w) bool.
        step: pixels between samples; sample (i, j) is pixel (step // 2 + j * step,
            step // 2 + i * step).
        sigma: (h, w) the depth noise (m) of each sample.
    """

    points: np.ndarray
    front: np.ndarray
    step: int
    sigma: np.ndarray

    def cell(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The sample rows, columns and in-grid mask (M,) of pixels (M, 2) (u, v)."""
        h, w = self.front.shape
        half = self.step // 2
        j = np.rint((np.asarray(pixels[:, 0], float) - half) / self.step).astype(np.int64)
        i = np.rint((np.asarray(pixels[:, 1], float) - half) / self.step).astype(np.int64)
        ok = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        return np.clip(i, 0, h - 1), np.clip(j, 0, w - 1), ok


@dataclass(frozen=True)
class FaceFit:
    """Planes found in one region of samples in front.

    Attributes:
        normals: (P, 3) unit normals facing the camera (camera0).
        offsets: (P,) ``n . x`` on each plane.
        centres: (P, 3) the centres of their inliers.
        counts: (P,) their inliers.
        normal_std: (P,) each normal's standard deviation (rad).
        offset_std: (P,) each offset's (m).
        inliers: (h, w) bool, the samples on one of the planes.
        points: (K, 3) those samples.
    """

    normals: np.ndarray
    offsets: np.ndarray
    centres: np.ndarray
    counts: np.ndarray
    normal_std: np.ndarray
    offset_std: np.ndarray
    inliers: np.ndarray
    points: np.ndarray


def front_view(
    view: DepthView, T_c0_ck: np.ndarray, free_space: FreeSpace, config: RigidBodiesConfig
) -> FrontView:
    """The samples of a frame (camera pose ``T_c0_ck``) on the face grid, in camera0."""
    step = config.face_step_px
    points, ahead = free_space.grid(view.depth, view.intrinsics, T_c0_ck, step)
    valid = np.isfinite(points[..., 2])
    # A sample counts as in front when most of its eight neighbours are, not by its own depth:
    # chosen by its own noise, the samples by the border of a region (where the part is just
    # in front) would be those whose noise brought them forward, and a plane fitted to a thin
    # region -- a door that has just begun to open -- would tilt by ten degrees or more.
    ring = np.ones((3, 3), np.float32)
    ring[1, 1] = 0.0
    near = cv2.filter2D(ahead.astype(np.float32), -1, ring, borderType=cv2.BORDER_CONSTANT)
    front = (near >= 4.5) & valid
    z = np.asarray(view.depth, dtype=float)[step // 2::step, step // 2::step]
    z = np.where(valid, z, 0.0)
    sigma = config.camera_depth_noise_coeff * z**2 + config.feature_model_std_m
    return FrontView(points, front, step, sigma)


def _regions(mask: np.ndarray, least: int) -> list[np.ndarray]:
    """The 8-connected regions (h, w) bool of ``mask`` with at least ``least`` samples, the
    largest first."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    found = [(int(stats[i, cv2.CC_STAT_AREA]), i) for i in range(1, n)
             if stats[i, cv2.CC_STAT_AREA] >= least]
    return [labels == i for _, i in sorted(found, reverse=True)]


def plane_of(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The least-squares plane (normal (3,), offset) of points (K, 3), the normal facing the
    camera0 origin."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    n = vt[2]
    if float(n @ centre) > 0:
        n = -n
    return n, float(n @ centre)


def _ransac_plane(
    P: np.ndarray, sigma: np.ndarray, need: int, rng: np.random.Generator,
    config: RigidBodiesConfig,
) -> tuple[np.ndarray, float, np.ndarray] | None:
    """The plane (normal, offset, inlier mask (K,)) of most of the points P (K, 3) of depth
    noise sigma (K,, with ``feature_model_std_m``): RANSAC over three-point planes, the inliers
    within ``face_plane_sigmas`` of their noise; None when it holds fewer than ``need`` or
    they lie on a curved surface (``_curved``).

    The plane itself is fitted on the inliers within ``face_fit_sigmas`` of the depth noise
    alone: the tolerance takes in what lies a centimetre or two off the face at a few metres
    (a handle, a frame the face stands proud of), which would tilt it by degrees."""
    c = config
    tol = c.face_plane_sigmas * sigma
    if len(P) < max(need, 3):
        return None
    draws = rng.integers(0, len(P), (_RANSAC_ITERATIONS, 3))
    a, b, d = P[draws[:, 0]], P[draws[:, 1]], P[draws[:, 2]]
    n = np.cross(b - a, d - a)
    norm = np.linalg.norm(n, axis=1)
    good = norm > 1e-12
    if not good.any():
        return None
    n, a = n[good] / norm[good, None], a[good]
    # scored on a subset: the support's share is known to a few per cent from a few hundred
    score = rng.choice(len(P), _SCORED, replace=False) if len(P) > _SCORED else slice(None)
    dist = np.abs((P[score][None] - a[:, None]) @ n[..., None])[..., 0]  # (hypotheses, K)
    best = int(np.argmax((dist <= tol[score][None]).sum(axis=1)))
    inl = np.abs((P - a[best]) @ n[best]) <= tol
    tight = c.face_fit_sigmas * np.maximum(sigma - c.feature_model_std_m, 1e-3)
    for _ in range(3):
        if inl.sum() < 3:
            return None
        normal, offset = plane_of(P[inl])
        r = np.abs(P @ normal - offset)
        inl = r <= tol
        core = inl & (r <= tight)
        if core.sum() >= 3:
            normal, offset = plane_of(P[core])
            inl = np.abs(P @ normal - offset) <= tol
    if inl.sum() < max(need, 3):
        return None
    if _curved(P[inl], normal, offset, c):
        return None
    return normal, offset, inl


def _curved(P: np.ndarray, normal: np.ndarray, offset: float, config: RigidBodiesConfig) -> bool:
    """Whether points P (K, 3) on a plane lie on a curved surface: a quadratic in the plane's
    coordinates explains their distances to it better than the plane by ``face_curved_ratio``
    (of the RMS). Noise leaves the two alike, whatever its level (the sensor's noise need not be
    the model's); a ball's cap cut by the tolerance is a quadratic."""
    if len(P) < 12:
        return False
    r = P @ normal - offset
    centred = P - P.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    u, v = centred @ vt[0], centred @ vt[1]
    scale = max(float(np.sqrt(np.mean(u**2 + v**2))), 1e-6)
    u, v = u / scale, v / scale
    A = np.stack([u * u, u * v, v * v, u, v, np.ones(len(u))], 1)
    coef, *_ = np.linalg.lstsq(A, r, rcond=None)
    quad = float(np.sqrt(np.mean((r - A @ coef) ** 2)))
    plane = float(np.sqrt(np.mean((r - r.mean()) ** 2)))
    return quad < config.face_curved_ratio * plane


def _planes(
    points: np.ndarray, sigma: np.ndarray, config: RigidBodiesConfig, rng: np.random.Generator
) -> list[tuple[np.ndarray, float, np.ndarray]]:
    """Planes (normal, offset, inlier mask (K,)) among points (K, 3) with depth noise sigma (K,):
    sequential RANSAC while a plane holds a tenth of them and at least ``face_keep_samples``."""
    c = config
    left = np.ones(len(points), bool)
    out: list[tuple[np.ndarray, float, np.ndarray]] = []
    # a plane holds at least a tenth of the region: a box's side, not a stray patch
    need = max(c.face_keep_samples, int(np.ceil(0.1 * len(points))))
    for _ in range(_MAX_PLANES):
        idx = np.flatnonzero(left)
        found = _ransac_plane(points[idx], sigma[idx], need, rng, c)
        if found is None:
            break
        normal, offset, inl = found
        mask = np.zeros(len(points), bool)
        mask[idx[inl]] = True
        out.append((normal, offset, mask))
        left &= ~mask
    return out


def _assemble(
    planes: list[tuple[np.ndarray, float, np.ndarray]], points: np.ndarray, sigma: np.ndarray,
    cells: np.ndarray, shape: tuple[int, ...],
) -> FaceFit:
    """The fit of planes (normal, offset, mask over ``points``) found among the samples
    ``cells`` (flat indices into a grid of ``shape``)."""
    on = np.any([m for _, _, m in planes], axis=0)
    inliers = np.zeros(int(np.prod(shape)), bool)
    inliers[cells[on]] = True
    normals, offsets, centres, counts, nstd, dstd = [], [], [], [], [], []
    for n, d, m in planes:
        P, s = points[m], sigma[m]
        k = min(int(m.sum()), _INDEPENDENT_SAMPLES)
        # the narrowest spread in the plane: a thin strip fixes its tilt across poorly
        spread = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)[1] / np.sqrt(len(P))
        noise = float(np.sqrt(np.mean(s**2)))
        normals.append(n)
        offsets.append(d)
        centres.append(P.mean(axis=0))
        counts.append(int(m.sum()))
        nstd.append(noise / max(float(spread), 1e-3) / np.sqrt(k))
        dstd.append(noise / np.sqrt(k))
    return FaceFit(np.array(normals), np.array(offsets), np.array(centres),
                   np.array(counts), np.array(nstd), np.array(dstd),
                   inliers.reshape(shape), points[on])


def _fit(region: np.ndarray, view: FrontView, config: RigidBodiesConfig,
         rng: np.random.Generator) -> FaceFit | None:
    """The planes of one region (h, w) bool; None when they hold less than
    ``face_plane_share`` of its samples or fewer than ``face_keep_samples``."""
    cells = np.flatnonzero(region.reshape(-1))
    points = view.points.reshape(-1, 3)[cells]
    sigma = view.sigma.reshape(-1)[cells]
    planes = _planes(points, sigma, config, rng)
    if not planes:
        return None
    on = np.any([m for _, _, m in planes], axis=0)
    if on.sum() < max(config.face_keep_samples, config.face_plane_share * len(cells)):
        return None
    return _assemble(planes, points, sigma, cells, region.shape)


def find_faces(
    view: FrontView, claimed: np.ndarray, config: RigidBodiesConfig, rng: np.random.Generator,
    every: np.ndarray | None = None,
) -> list[FaceFit]:
    """The unclaimed regions in front (``claimed`` (h, w) bool) that are planes.

    ``every`` (h, w) counts the features per sample: a region (widened by a sample) holding
    ``face_max_features`` of them is left to the features."""
    c = config
    out = []
    for region in _regions(view.front & ~claimed, c.face_min_samples):
        if every is not None and int(every[dilate(region, 1)].sum()) >= c.face_max_features:
            continue
        fit = _fit(region, view, c, rng)
        if fit is not None and (fit.normal_std[int(np.argmax(fit.counts))]
                                <= np.radians(c.face_birth_normal_deg)):
            out.append(fit)
    return _merged(out, config)


def _same_plane(fit: FaceFit, p: int, other: FaceFit, q: int, config: RigidBodiesConfig) -> bool:
    """Whether plane p of ``fit`` and plane q of ``other`` are one: their normals within
    ``face_match_deg``, each centre within ``face_match_m`` of the other plane."""
    n, m = fit.normals[p], other.normals[q]
    if float(n @ m) < np.cos(np.radians(config.face_match_deg)):
        return False
    return (abs(float(n @ other.centres[q]) - fit.offsets[p]) <= config.face_match_m
            and abs(float(m @ fit.centres[p]) - other.offsets[q]) <= config.face_match_m)


def _merged(fits: list[FaceFit], config: RigidBodiesConfig) -> list[FaceFit]:
    """Fits that share a plane made one (a face split in two regions by a hand or a handle in
    front of it), each plane once (the larger fit's)."""
    groups: list[list[FaceFit]] = []
    for fit in fits:  # the largest region first
        for group in groups:
            if any(_same_plane(g, p, fit, q, config) for g in group
                   for p in range(len(g.counts)) for q in range(len(fit.counts))):
                group.append(fit)
                break
        else:
            groups.append([fit])
    out = []
    for group in groups:
        head = group[0]
        keep = [(head, p) for p in range(len(head.counts))]
        for fit in group[1:]:
            keep += [(fit, q) for q in range(len(fit.counts))
                     if not any(_same_plane(f, p, fit, q, config) for f, p in keep)]
        out.append(FaceFit(
            np.array([f.normals[p] for f, p in keep]),
            np.array([f.offsets[p] for f, p in keep]),
            np.array([f.centres[p] for f, p in keep]),
            np.array([f.counts[p] for f, p in keep]),
            np.array([f.normal_std[p] for f, p in keep]),
            np.array([f.offset_std[p] for f, p in keep]),
            np.any([f.inliers for f in group], axis=0),
            np.concatenate([f.points for f in group]),
        ))
    return out


def dilate(mask: np.ndarray, r: int) -> np.ndarray:
    if r <= 0:
        return mask.copy()
    kernel = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)


def measure_faces(
    track: FaceTrack, T_pred: np.ndarray, view: FrontView, claimed: np.ndarray,
    config: RigidBodiesConfig, rng: np.random.Generator,
) -> tuple[FaceFit, list[tuple[int, int]]] | None:
    """Each of the body's faces found again among the samples in front within its widened last
    footprint (not ``claimed`` (h, w)): RANSAC over the samples within ``face_match_m`` of the
    face where ``T_pred`` (4, 4) puts it, its plane within ``face_match_deg`` of the predicted
    one. Returns the planes found and which face each measures (plane, face); None when none
    is found."""
    c = config
    search = dilate(track.footprint, c.face_search_samples) & view.front & ~claimed
    cells = np.flatnonzero(search.reshape(-1))
    if len(cells) < c.face_keep_samples:
        return None
    points = view.points.reshape(-1, 3)[cells]
    sigma = view.sigma.reshape(-1)[cells]
    tol = c.face_plane_sigmas * sigma
    R, t = T_pred[:3, :3], T_pred[:3, 3]
    limit = np.cos(np.radians(c.face_match_deg))
    left = np.ones(len(points), bool)
    planes: list[tuple[np.ndarray, float, np.ndarray]] = []
    pairs: list[tuple[int, int]] = []
    for i, face in enumerate(track.faces):
        n_p = R @ face.normal_b
        d_p = face.offset_b + float(n_p @ t)
        idx = np.flatnonzero(left & (np.abs(points @ n_p - d_p) <= c.face_match_m + tol))
        found = _ransac_plane(points[idx], sigma[idx], c.face_keep_samples, rng, c)
        if found is not None and float(found[0] @ n_p) < 0:
            # facing camera0's origin, which a camera that moved round it may see from behind
            found = (-found[0], -found[1], found[2])
        if found is None or float(found[0] @ n_p) < limit:
            continue
        mask = np.zeros(len(points), bool)
        mask[idx[found[2]]] = True
        pairs.append((len(planes), i))
        planes.append((found[0], found[1], mask))
        left &= ~mask
    if not planes:
        return None
    return _assemble(planes, points, sigma, cells, view.front.shape), pairs


def least_motion(
    track: FaceTrack, T_pred: np.ndarray, fit: FaceFit, pairs: list[tuple[int, int]],
    config: RigidBodiesConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The pose (4, 4) nearest ``T_pred`` that lays the body's faces on their measured planes,
    and the normal-equation matrix (6, 6) of the measurement about the body's centre (rotation
    first, camera0 axes): what it observes.

    Each matched plane gives two equations on the turn (its normal) and one on the turn and
    shift together (its offset, at its measured centre), weighted by the fit's noise; a small
    damping keeps what no plane sees at the prediction."""
    T = np.asarray(T_pred, float).copy()
    H = np.zeros((6, 6))
    for _ in range(_LEAST_MOTION_STEPS):
        c_w = se3.transform_points(T, track.centre_b[None])[0]
        H = np.zeros((6, 6))
        g = np.zeros(6)
        for p, i in pairs:
            face = track.faces[i]
            n_p = T[:3, :3] @ face.normal_b
            d_p = float(n_p @ T[:3, 3]) + face.offset_b
            n_m, d_m, m = fit.normals[p], float(fit.offsets[p]), fit.centres[p]
            # the normal: n_p + phi x n_p = n_m  ->  -[n_p]x phi = n_m - n_p
            A = -se3.hat3(n_p)
            wn = 1.0 / float(fit.normal_std[p]) ** 2
            r = n_m - n_p
            H[:3, :3] += wn * A.T @ A
            g[:3] += wn * A.T @ r
            # the offset at the measured centre's foot on the predicted plane
            x = m - (float(n_p @ m) - d_p) * n_p
            J = np.concatenate([np.cross(x - c_w, n_m), n_m])
            wd = 1.0 / float(fit.offset_std[p]) ** 2
            res = d_m - float(n_m @ x)
            H += wd * np.outer(J, J)
            g += wd * J * res
        spread = max(float(np.sqrt(np.mean(np.sum(
            (track.samples_b - track.centre_b) ** 2, axis=1)))) if len(track.samples_b) else 0.1,
            0.05)
        damp = 1e-6 * max(float(np.trace(H)), 1.0) * np.diag([spread**2] * 3 + [1.0] * 3)
        d = np.linalg.solve(H + damp, g)
        phi, tau = d[:3], d[3:]
        Rm = se3.exp(np.concatenate([phi, np.zeros(3)]))[:3, :3]
        M = np.eye(4)
        M[:3, :3] = Rm
        M[:3, 3] = c_w - Rm @ c_w + tau
        T = M @ T
        if np.linalg.norm(phi) * spread + np.linalg.norm(tau) < 1e-5:
            break
    return T, H


def rest_motion(
    fit: FaceFit, rest: np.ndarray, config: RigidBodiesConfig, rng: np.random.Generator
) -> np.ndarray | None:
    """The motion (4, 4, camera0) of a new body from rest to its founding: the turn about
    their line of intersection (``turn_between``) that takes the first surface behind its
    samples (``rest`` (K, 3), NaN where the first view did not see them;
    ``FreeSpace.surface_points``) onto its largest plane. A part that came
    in front of the first surface was, before it moved, that surface itself: a door or a lid
    on its frame, a drawer's front flush with its cabinet. None when the surface behind is not
    one plane (``face_plane_share`` of the samples), turns more than ``face_rest_max_deg``
    from the plane, or the motion moves a sample more than ``face_rest_max_m``: something that
    came from elsewhere (a box carried in). A box held up in front of a wall, parallel to it and
    within that distance, still passes for a drawer pulled out."""
    c = config
    ok = np.isfinite(rest[:, 2])
    if ok.sum() < c.face_keep_samples:
        return None
    R = rest[ok]
    sigma = c.camera_depth_noise_coeff * np.sum(R**2, axis=1) + c.feature_model_std_m
    found = _ransac_plane(R, sigma, int(np.ceil(c.face_plane_share * len(R))), rng, c)
    if found is None:
        return None
    n_r, d_r, inl = found
    p = int(np.argmax(fit.counts))
    if float(n_r @ fit.normals[p]) < np.cos(np.radians(c.face_rest_max_deg)):
        return None
    T = turn_between(n_r, d_r, fit.normals[p], float(fit.offsets[p]))
    # A part is founded a few frames after it came in front: its samples have not moved far
    # from rest. One that did (a board held up 40 cm before the wall) came from elsewhere.
    rest_points = se3.transform_points(se3.inverse(T), fit.points)
    if float(np.max(np.linalg.norm(fit.points - rest_points, axis=1))) > c.face_rest_max_m:
        return None
    return T


def turn_between(n_a: np.ndarray, d_a: float, n_b: np.ndarray, d_b: float) -> np.ndarray:
    """The motion (4, 4) that takes plane a onto plane b (normal, offset) turning about their
    line of intersection: the exact motion of a face whose hinge lies in it, where the least
    motion about the face's centre, over a turn of 15 degrees at 35 cm from the hinge, slides
    it 12 mm along itself. Planes within a degree of parallel: the shift along the normal."""
    axis = np.cross(n_a, n_b)
    s = float(np.linalg.norm(axis))
    if s < np.sin(np.radians(1.0)):
        return se3.make_pose(t=(d_b - d_a * float(n_a @ n_b)) * n_b)
    axis /= s
    angle = float(np.arctan2(s, float(n_a @ n_b)))
    # the point of the line nearest the origin: on both planes, along the span of the normals
    A = np.stack([n_a, n_b])
    q = A.T @ np.linalg.solve(A @ A.T, np.array([d_a, d_b]))
    return se3.exp(np.concatenate([axis, -np.cross(axis, q)]) * angle)


def observed_twist(
    twist_b: np.ndarray, T: np.ndarray, centre_b: np.ndarray, H: np.ndarray
) -> np.ndarray:
    """The body-frame twist (6,) with what the planes do not observe (``H`` (6, 6), about the
    centre, camera0 axes) set to zero: the least motion's velocity."""
    Ad = se3.adjoint(T)
    xi = Ad @ np.asarray(twist_b, float)  # camera0 twist [omega; v] at its origin
    c_w = se3.transform_points(T, centre_b[None])[0]
    omega, v_c = xi[:3], xi[3:] + np.cross(xi[:3], c_w)
    vals, vecs = np.linalg.eigh(H)
    keep = vecs[:, vals > 1e-6 * max(float(vals.max()), 1e-12)]
    x = keep @ (keep.T @ np.concatenate([omega, v_c]))
    omega, v_c = x[:3], x[3:]
    xi = np.concatenate([omega, v_c - np.cross(omega, c_w)])
    return se3.adjoint(se3.inverse(T)) @ xi


def face_covariance(
    T: np.ndarray, centre_b: np.ndarray, H: np.ndarray, config: RigidBodiesConfig
) -> np.ndarray:
    """The pose covariance (12, 12), body frame, of a body measured by its faces: what the
    planes observe (``H``, about the centre, camera0 axes) with their information, the rest with
    the reset one's (``reset_pose_std_deg`` / ``_m``); the twist with the reset one's."""
    c = config
    rot, lin = np.radians(c.reset_pose_std_deg), c.reset_pose_std_m
    prior = np.diag(1.0 / np.square([rot] * 3 + [lin] * 3))
    cov_c0 = np.linalg.inv(H + prior)  # about the centre, camera0 axes
    # to body axes (about the centre): rotate both blocks by R^T
    R = T[:3, :3]
    B = np.zeros((6, 6))
    B[:3, :3] = B[3:, 3:] = R.T
    cov_c = B @ cov_c0 @ B.T
    twist = np.diag(np.square([c.reset_twist_std_rot] * 3 + [c.reset_twist_std_lin] * 3))
    cov = np.zeros((12, 12))
    cov[:6, :6] = centred_covariance(cov_c, centre_b)
    cov[6:, 6:] = centred_covariance(twist, centre_b)
    return cov
