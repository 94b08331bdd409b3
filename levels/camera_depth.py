"""The camera pose refined on the depth image: every surface in view, textured or not.

The static features alone fix the camera poorly when they crowd into one part of the view: a
turn of the camera across the view and a shift along it move such a patch alike. On a
randomised scene (a cabinet 1.8 m away holding most of 110-160 static features, bare walls
around it) the feature fit is 0.5-1.5 degrees and 15-45 mm off frame after frame before anything
moves, and 2-3 degrees once a drawer holding most of those features begins to open; the moving
parts' poses in camera0 carry that error.

The depth image sees the bare walls and the floor too. Every ``camera_depth_step``-th pixel of
the frame is aligned, point to plane, onto a reference depth image (the first frame, later a
keyframe), by Gauss-Newton on the camera pose from the feature fit, together with the static
features' own residuals (the planes leave a shift along them free; the features fix it). Both
terms have Tukey weights against their noise, so that samples on moving parts, in disocclusions
and on depth edges drop out, and each term carries at most the information of a fixed number of
independent measurements (depth samples and features are correlated with their neighbours). On
the same scene the refined camera is 0.03 degrees and 3 mm off at the median, the feature fit
2.1 degrees and 58 mm.

A part that moves within the samples' Tukey limit (a centimetre or two from its reference
plane) still pulls on the camera, as it does on the feature fit; without a feature fit the
camera is extrapolated, not refined on depth alone, which would follow a large part moving
towards the camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omip_py.compiled import compiled
from omip_py.config import RigidBodiesConfig
from omip_py.estimator import CameraIntrinsics, DepthView
from omip_py.models import se3

__all__ = ["DepthReference", "make_reference", "refine_camera", "warm_up"]

_ITERATIONS = 12
"""Gauss-Newton iterations at most; they stop once a step is under 1e-4 (0.1 mm, 0.006 degrees,
well under the estimate's noise): from a feature fit near the truth in a few, from one that a
fast moving part dragged several degrees off in about ten."""
_MIN_SAMPLES = 100
"""Fewer depth samples on the reference than this and the depth term is left out."""


@dataclass(frozen=True)
class DepthReference:
    """A depth image to align frames onto: its samples' points and normals in its own camera.

    Attributes:
        T_c0_ref: the reference camera's pose in camera0 (4, 4).
        points: (h, w, 3) the samples' points in the reference camera (NaN where invalid).
        normals: (h, w, 3) their unit normals, facing the camera.
        valid: (h, w) bool, samples with a point, a normal and no depth edge beside them.
        step: pixels between samples; sample (i, j) is pixel (step // 2 + j * step, step // 2 + i
            * step).
        intrinsics: its camera.
    """

    T_c0_ref: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    valid: np.ndarray
    step: int
    intrinsics: CameraIntrinsics


def _samples(depth: np.ndarray, intrinsics: CameraIntrinsics, step: int) -> np.ndarray:
    """Back-projected samples (h, w, 3) of a depth image, every ``step`` pixels (NaN where
    invalid)."""
    h, w = depth.shape
    v, u = np.mgrid[step // 2:h:step, step // 2:w:step]
    z = depth[v, u].astype(float)
    z = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    x = (u - intrinsics.cx) / intrinsics.fx * z
    y = (v - intrinsics.cy) / intrinsics.fy * z
    return np.dstack([x, y, z])


def make_reference(
    view: DepthView, T_c0_ref: np.ndarray, config: RigidBodiesConfig
) -> DepthReference:
    """The reference of a frame's depth taken at camera pose ``T_c0_ref``.

    A sample's normal is the cross product of its neighbours' differences across and down the
    grid; a sample whose neighbours' depths jump by more than the level's depth-edge limit (at
    the samples' spacing) straddles an edge and is not used.
    """
    step = config.camera_depth_step
    P = _samples(np.asarray(view.depth, dtype=np.float32), view.intrinsics, step)
    h, w = P.shape[:2]
    normals = np.full(P.shape, np.nan)
    valid = np.zeros((h, w), bool)
    if h >= 3 and w >= 3:
        n = np.cross(P[1:-1, 2:] - P[1:-1, :-2], P[2:, 1:-1] - P[:-2, 1:-1])
        norm = np.linalg.norm(n, axis=2, keepdims=True)
        n = n / np.where(norm > 0, norm, np.nan)
        centre = P[1:-1, 1:-1]
        n = np.where((np.sum(n * centre, axis=2) > 0)[..., None], -n, n)
        normals[1:-1, 1:-1] = n
        z = P[..., 2]
        zc = z[1:-1, 1:-1]
        limit = _edge_limit(zc, step, view.intrinsics.fx, config)
        smooth = np.ones(zc.shape, bool)
        for a, b in ((0, 1), (2, 1), (1, 0), (1, 2)):
            smooth &= np.abs(z[a:a + h - 2, b:b + w - 2] - zc) < limit
        valid[1:-1, 1:-1] = smooth & np.all(np.isfinite(n), axis=2)
    return DepthReference(np.asarray(T_c0_ref, float), P, normals, valid, step, view.intrinsics)


def _edge_limit(z: np.ndarray, step: int, fx: float, config: RigidBodiesConfig) -> np.ndarray:
    """Largest depth step (m) between neighbouring samples of one smooth surface: a surface at
    76 degrees to the view (4 times the samples' spacing), plus six depth-noise standard
    deviations (NaN compares False)."""
    spacing = step * z / fx
    return 4.0 * spacing + 6.0 * config.camera_depth_noise_coeff * z**2


def refine_camera(
    ref: DepthReference,
    view: DepthView,
    T_c0_ck: np.ndarray,
    config: RigidBodiesConfig,
    features: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, float, float]:
    """The camera pose ``T_c0_ck`` refined on the frame's depth, the share of the frame's samples
    that fit the reference there, and the share that lands on it (valid reference samples,
    fitting or not: below ``camera_depth_keyframe_share`` the camera has moved on).

    Args:
        ref: the reference depth.
        view: the frame's depth and camera.
        T_c0_ck: the starting pose (the feature fit).
        config: the level's settings.
        features: the static features' points (N, 3) in camera k, coordinates (N, 3) in camera0,
            covariances (N, 3, 3) and weights (N,) (their shares of the view, as in the feature
            fit, so that a finely textured part holding most features does not hold the camera
            where the depth leaves it free: a pane sliding along its wall), or None.

    Returns:
        The refined pose and the two shares. With fewer than ``_MIN_SAMPLES`` samples fitting
        at the start the depth is left out: the pose is the starting one and the fitting share
        0; a step after which too few fit is not taken.
    """
    c = config
    p = _samples(np.asarray(view.depth, dtype=np.float32), view.intrinsics, ref.step).reshape(-1, 3)
    p = np.ascontiguousarray(p[np.isfinite(p[:, 2])])
    n = len(p)
    if n < _MIN_SAMPLES:
        return np.asarray(T_c0_ck, float), 0.0, 0.0
    T_ref_c0 = se3.inverse(ref.T_c0_ref)
    K = ref.intrinsics
    H = np.zeros((6, 6))
    g = np.zeros(6)

    def depth_terms(T: np.ndarray) -> tuple[int, int]:
        return _depth_terms(
            p, T, ref.points, ref.normals, ref.valid, K.fx, K.fy, K.cx, K.cy, ref.step,
            c.camera_depth_noise_coeff, c.feature_model_std_m, c.camera_depth_gate_sigmas, H, g,
        )

    T = T_ref_c0 @ np.asarray(T_c0_ck, float)  # T_ref_ck, refined
    static = None
    if features is not None and len(features[0]):
        Wf = np.asarray(features[3], float)
        R = T[:3, :3]  # their covariances are in camera k
        Sf = R @ np.asarray(features[2], float) @ R.T + np.eye(3) * c.feature_model_std_m**2
        static = (np.asarray(features[0], float),
                  se3.transform_points(T_ref_c0, np.asarray(features[1], float)),
                  np.linalg.inv(Sf), Wf / max(float(Wf.mean()), 1e-12))
    used, landed = depth_terms(T)
    if used < _MIN_SAMPLES:
        return np.asarray(T_c0_ck, float), 0.0, landed / n
    for _ in range(_ITERATIONS):
        # H, g hold the depth terms at T
        scale = min(1.0, c.camera_depth_samples / used)
        H *= scale
        g *= scale
        if static is not None:
            Hf, gf = _feature_terms(T, *static, c)
            H += Hf
            g += gf
        try:
            d = -np.linalg.solve(H + 1e-9 * np.eye(6), g)
        except np.linalg.LinAlgError:
            break
        T_next = se3.exp(d) @ T
        used_next, landed_next = depth_terms(T_next)
        if used_next < _MIN_SAMPLES:
            break
        T, used, landed = T_next, used_next, landed_next
        if np.linalg.norm(d) < 1e-4:
            break
    return ref.T_c0_ref @ T, used / n, landed / n


@compiled()
def _depth_terms(
    p: np.ndarray, T: np.ndarray, ref_points: np.ndarray, ref_normals: np.ndarray,
    ref_valid: np.ndarray, fx: float, fy: float, cx: float, cy: float, step: int,
    noise_coeff: float, model_std: float, gate_sigmas: float, H: np.ndarray, g: np.ndarray,
) -> tuple[int, int]:
    """Normal equations H (6, 6), g (6,) (overwritten) of the samples p (N, 3) of camera k, moved
    by T (T_ref_ck), point to plane onto the reference: the sample's point is projected into the
    reference, the reference sample there gives the plane, the residual is the distance to it,
    with Tukey's weight against ``gate_sigmas`` of its noise over its variance. Returns the
    number of samples that kept a weight and the number that landed on a valid reference
    sample."""
    h, w = ref_valid.shape
    half = step // 2
    H[:, :] = 0.0
    g[:] = 0.0
    J = np.empty(6)
    used = 0
    landed = 0
    for i in range(p.shape[0]):
        x0 = T[0, 0] * p[i, 0] + T[0, 1] * p[i, 1] + T[0, 2] * p[i, 2] + T[0, 3]
        x1 = T[1, 0] * p[i, 0] + T[1, 1] * p[i, 1] + T[1, 2] * p[i, 2] + T[1, 3]
        x2 = T[2, 0] * p[i, 0] + T[2, 1] * p[i, 1] + T[2, 2] * p[i, 2] + T[2, 3]
        if x2 <= 1e-6:
            continue
        iu = int(np.rint((fx * x0 / x2 + cx - half) / step))
        iv = int(np.rint((fy * x1 / x2 + cy - half) / step))
        if iu < 0 or iu >= w or iv < 0 or iv >= h or not ref_valid[iv, iu]:
            continue
        landed += 1
        n0, n1, n2 = ref_normals[iv, iu, 0], ref_normals[iv, iu, 1], ref_normals[iv, iu, 2]
        r = (n0 * (x0 - ref_points[iv, iu, 0]) + n1 * (x1 - ref_points[iv, iu, 1])
             + n2 * (x2 - ref_points[iv, iu, 2]))
        sigma = noise_coeff * x2 * x2 + model_std
        u = r / (gate_sigmas * sigma)
        if u * u >= 1.0:
            continue
        wgt = (1.0 - u * u) ** 2 / (sigma * sigma)
        used += 1
        # d r / d [omega, v] = [x cross n, n]
        J[0] = x1 * n2 - x2 * n1
        J[1] = x2 * n0 - x0 * n2
        J[2] = x0 * n1 - x1 * n0
        J[3], J[4], J[5] = n0, n1, n2
        for a in range(6):
            g[a] += wgt * J[a] * r
            for b in range(6):
                H[a, b] += wgt * J[a] * J[b]
    return used, landed


def warm_up() -> None:
    """Compile the depth kernel (on disk once; in each new process otherwise)."""
    z = np.zeros((3, 3, 3))
    _depth_terms(np.ones((1, 3)), np.eye(4), z, z, np.zeros((3, 3), np.bool_), 1.0, 1.0, 1.0,
                 1.0, 8, 1e-3, 1e-3, 3.0, np.zeros((6, 6)), np.zeros(6))


def _feature_terms(
    T: np.ndarray, P: np.ndarray, Q: np.ndarray, S_inv: np.ndarray, weights: np.ndarray,
    config: RigidBodiesConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Normal equations (6, 6), (6,) of the static features' residuals ``T P - Q`` under a left
    perturbation of T, Tukey-weighted within their gate times their ``weights`` (N,, mean 1),
    and carrying at most the information of ``max_independent_features`` features."""
    x = P @ T[:3, :3].T + T[:3, 3]
    r = x - Q
    d2 = np.einsum("ni,nij,nj->n", r, S_inv, r)
    u2 = d2 / config.gate_chi2
    wgt = np.where(u2 < 1.0, (1.0 - u2) ** 2, 0.0) * weights
    total = float(weights[wgt > 0].sum())
    if total <= 0.0:
        return np.zeros((6, 6)), np.zeros(6)
    wgt = wgt * min(1.0, config.max_independent_features / total)
    # J_i = [-[x_i]x, I]: A_i = S_i^-1 J_i
    Sw = S_inv * wgt[:, None, None]
    X = np.zeros((len(x), 3, 3))
    X[:, 0, 1], X[:, 0, 2] = x[:, 2], -x[:, 1]
    X[:, 1, 0], X[:, 1, 2] = -x[:, 2], x[:, 0]
    X[:, 2, 0], X[:, 2, 1] = x[:, 1], -x[:, 0]
    J = np.concatenate([X, np.broadcast_to(np.eye(3), X.shape)], axis=2)
    A = Sw @ J
    H = np.einsum("nki,nkj->ij", J, A)
    g = np.einsum("nki,nk->i", A, r)
    return H, g
