"""Lens distortion of a camera: the models of ``CameraInfo.D``, and intrinsics that apply them.

A distorted camera's images are used as recorded (never resampled): a feature keeps its pixel
position in the recorded image, and only its back-projection goes through the undistortion of
that position. ``DistortedIntrinsics`` is a ``CameraIntrinsics`` whose ``project`` and
``backproject`` include the distortion, so every level that projects or back-projects through
the frame's intrinsics sees the real lens without knowing about it.

Models (coefficients in the order of ``CameraInfo.D``, OpenCV's conventions):

- ``plumb_bob``: radial-tangential, ``[k1, k2, p1, p2, k3]`` (Brown-Conrady);
- ``rational_polynomial``: ``[k1, k2, p1, p2, k3, k4, k5, k6]`` (radial ratio of polynomials);
- ``equidistant``: fisheye, ``[k1, k2, k3, k4]``, θd = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from omip_py.errors import InputError
from omip_py.estimator import CameraIntrinsics

__all__ = [
    "MODELS",
    "DistortedIntrinsics",
    "distort_normalised",
    "undistort_normalised",
    "with_distortion",
    "distortion_of_camera_info",
    "describe_distortion",
]

MODELS = {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}
"""Supported models and their number of coefficients."""

# The names other recorders give the same models (RealSense SDK, Azure Kinect SDK, OpenCV).
_ALIASES = {
    "brown conrady": "plumb_bob",
    "brown_conrady": "plumb_bob",
    "radtan": "plumb_bob",
    "radial_tangential": "plumb_bob",
    "rational": "rational_polynomial",
    "fisheye": "equidistant",
    "kannala brandt4": "equidistant",
    "kannala_brandt": "equidistant",
}
_UNDISTORT_ITERATIONS = 20
_UNDISTORT_EPS = 1e-10


@dataclass(frozen=True)
class DistortedIntrinsics(CameraIntrinsics):
    """Pinhole intrinsics of a recorded (distorted) image with its lens distortion.

    Attributes:
        model: one of ``MODELS``.
        coeffs: the model's coefficients (see the module docstring).
    """

    model: str = "plumb_bob"
    coeffs: tuple[float, ...] = ()

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) in the recorded image of camera-frame points (N, 3); NaN where z <= 0."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        z = points[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = points[:, :2] / z[:, None]
        xd = distort_normalised(xn, self.model, self.coeffs)
        uv = np.stack([self.fx * xd[:, 0] + self.cx, self.fy * xd[:, 1] + self.cy], axis=1)
        uv[z <= 0] = np.nan
        return uv

    def backproject(self, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) of recorded pixels (N, 2) at depths (N,): the pixels are
        undistorted first."""
        z = np.asarray(z, dtype=float).reshape(-1)
        xn = self.undistort_normalised(uv)
        return np.stack([xn[:, 0] * z, xn[:, 1] * z, z], axis=1)

    def undistort_normalised(self, uv: np.ndarray) -> np.ndarray:
        """Normalised image coordinates (N, 2) (x/z, y/z) of recorded pixels (N, 2)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        xd = np.stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy], axis=1)
        return undistort_normalised(xd, self.model, self.coeffs)

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Where recorded pixels (N, 2) would be in the image of the undistorted camera."""
        xn = self.undistort_normalised(uv)
        return np.stack([self.fx * xn[:, 0] + self.cx, self.fy * xn[:, 1] + self.cy], axis=1)

    def pinhole(self) -> CameraIntrinsics:
        """The same camera without its distortion."""
        return CameraIntrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height)

    def scaled(self, width: int, height: int) -> DistortedIntrinsics:
        """The same camera at another resolution (distortion acts on normalised coordinates and
        is kept)."""
        base = self.pinhole().scaled(width, height)
        return DistortedIntrinsics(base.fx, base.fy, base.cx, base.cy, width, height,
                                   self.model, self.coeffs)


def with_distortion(intrinsics: CameraIntrinsics, model: str,
                    coeffs: np.ndarray | list[float] | tuple[float, ...]) -> CameraIntrinsics:
    """``intrinsics`` with a lens distortion; the plain pinhole when every coefficient is 0.

    Raises:
        ValueError: unknown model or wrong number of coefficients.
    """
    if model not in MODELS:
        raise ValueError(f"distortion model must be one of {', '.join(MODELS)}, not {model!r}")
    c = tuple(float(v) for v in np.asarray(coeffs, dtype=float).reshape(-1))
    n = MODELS[model]
    if len(c) > n and not any(c[n:]):
        c = c[:n]
    if len(c) < n:
        c = c + (0.0,) * (n - len(c))
    if len(c) != n:
        raise ValueError(f"{model} has {n} coefficients, got {len(c)}")
    if not any(c):
        return CameraIntrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy,
                                intrinsics.width, intrinsics.height)
    return DistortedIntrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy,
                               intrinsics.width, intrinsics.height, model, c)


def distort_normalised(xn: np.ndarray, model: str, coeffs: tuple[float, ...]) -> np.ndarray:
    """Distorted normalised coordinates (N, 2) of ideal ones (N, 2)."""
    x, y = xn[:, 0], xn[:, 1]
    r2 = x * x + y * y
    if model == "equidistant":
        k1, k2, k3, k4 = coeffs
        r = np.sqrt(r2)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(r > 1e-12, theta_d / r, 1.0)
        return xn * scale[:, None]
    c = tuple(coeffs) + (0.0,) * (8 - len(coeffs))
    k1, k2, p1, p2, k3, k4, k5, k6 = c
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    radial = num / den
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=1)


def undistort_normalised(xd: np.ndarray, model: str, coeffs: tuple[float, ...]) -> np.ndarray:
    """Ideal normalised coordinates (N, 2) of distorted ones (N, 2) (OpenCV's iterative
    inversion, run to convergence)."""
    import cv2

    xd = np.asarray(xd, dtype=np.float64).reshape(-1, 2)
    if len(xd) == 0:
        return xd.copy()
    src = np.ascontiguousarray(xd.reshape(-1, 1, 2))
    eye = np.eye(3)
    D = np.asarray(coeffs, dtype=np.float64)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, _UNDISTORT_ITERATIONS,
                _UNDISTORT_EPS)
    finite = np.isfinite(src).all(axis=2).reshape(-1)
    out = np.full_like(xd, np.nan)
    if not finite.any():
        return out
    src = np.ascontiguousarray(src[finite])
    if model == "equidistant":
        und = cv2.fisheye.undistortPoints(src, eye, D, criteria=criteria)
    else:
        und = cv2.undistortPoints(src, eye, D, None, None, None, criteria)
    out[finite] = und.reshape(-1, 2)
    return out


def distortion_of_camera_info(msg: Any, where: str) -> tuple[str, tuple[float, ...]] | None:
    """The distortion model and coefficients of a CameraInfo, None when it has none.

    Args:
        msg: a ``sensor_msgs/CameraInfo`` (ROS1 ``D`` or ROS2 ``d``).
        where: the topic, for messages.

    Raises:
        InputError: non-zero coefficients of a model omip-py cannot invert (names the model).
    """
    D = getattr(msg, "D", None)
    if D is None:
        D = getattr(msg, "d", None)
    coeffs = np.asarray(D if D is not None else [], dtype=float).reshape(-1)
    if coeffs.size == 0 or not np.any(coeffs):
        return None
    raw = str(getattr(msg, "distortion_model", "") or "")
    model = _ALIASES.get(raw.lower(), raw.lower())
    if model not in MODELS:
        raise InputError(
            f"CameraInfo {where!r} has distortion model {raw!r} with non-zero coefficients; "
            f"supported are {', '.join(MODELS)} (and their RealSense names); give an undistorted "
            "(rectified) image topic with --rgb-topic"
        )
    n = MODELS[model]
    if model == "plumb_bob" and coeffs.size == 8:
        model, n = "rational_polynomial", 8
    if coeffs.size > n and np.any(coeffs[n:]):
        raise InputError(f"CameraInfo {where!r}: {raw!r} has {coeffs.size} coefficients, "
                         f"{model} takes {n}")
    return model, tuple(float(v) for v in coeffs[:n])


def describe_distortion(intrinsics: CameraIntrinsics) -> str:
    """One line for ``omip-py info``: the model and coefficients, or 'none'."""
    if not isinstance(intrinsics, DistortedIntrinsics):
        return "none"
    coeffs = ", ".join(f"{c:.4g}" for c in intrinsics.coeffs)
    return (f"{intrinsics.model} [{coeffs}] (feature positions are undistorted before "
            "back-projection; images are used as recorded)")
