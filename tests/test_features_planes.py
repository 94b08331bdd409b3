"""Textured-plane frames with exactly known motion, for the level-1 tests (and a check of them).

A background plane and a foreground rectangle, each with its own random high-frequency texture,
fronto-parallel at known depths; each translates in the image by a known shift per frame, so the
true position of every pixel in every frame is known exactly. The rectangle makes a depth edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from omip_py.estimator import CameraIntrinsics, Frame

INTRINSICS = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
MARGIN = 200


def texture(
    rng: np.random.Generator, shape: tuple[int, int], sigma: float = 1.2, contrast: float = 1.0
) -> np.ndarray:
    """Random texture (H, W) float32 with structure at ``sigma`` pixels, spanning ``contrast``
    of 0..255 about mid-grey."""
    t = rng.random(shape).astype(np.float32)
    t = cv2.GaussianBlur(t, (0, 0), sigma)
    t -= t.min()
    t /= t.max()
    return (127.5 + 255.0 * contrast * (t - 0.5)).astype(np.float32)


@dataclass
class Planes:
    """Two textured planes; shifts are per-frame pixel translations (callables of frame index).

    Attributes:
        fg_rect: (x0, y0, x1, y1) of the foreground rectangle at zero shift.
        z_bg, z_fg: plane depths (m).
        bg_shift, fg_shift: frame index -> (sx, sy) image translation of each plane.
        fg_depth: optional frame index -> foreground depth (default z_fg), to fake depth jumps.
        noise: intensity noise sigma (grey levels); depth noise is 1.5e-3 z^2 when > 0.
        invalid_rect: optional (x0, y0, x1, y1) where depth is NaN.
        bg_texture, fg_texture: (sigma in pixels, contrast) of each plane's texture.
    """

    fg_rect: tuple[int, int, int, int] = (200, 140, 440, 340)
    z_bg: float = 2.0
    z_fg: float = 1.0
    bg_shift: object = field(default=lambda k: (0.0, 0.0))
    fg_shift: object = field(default=lambda k: (0.0, 0.0))
    fg_depth: object = None
    noise: float = 0.0
    invalid_rect: tuple[int, int, int, int] | None = None
    seed: int = 0
    bg_texture: tuple[float, float] = (1.2, 1.0)
    fg_texture: tuple[float, float] = (1.2, 1.0)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        h, w = INTRINSICS.height, INTRINSICS.width
        self._bg = texture(rng, (h + 2 * MARGIN, w + 2 * MARGIN), *self.bg_texture)
        self._fg = texture(rng, (h + 2 * MARGIN, w + 2 * MARGIN), *self.fg_texture)
        m = np.zeros((h + 2 * MARGIN, w + 2 * MARGIN), np.uint8)
        x0, y0, x1, y1 = self.fg_rect
        m[y0 + MARGIN : y1 + MARGIN, x0 + MARGIN : x1 + MARGIN] = 1
        self._mask = m
        self._noise_rng = np.random.default_rng(self.seed + 1)

    @staticmethod
    def _warp(img: np.ndarray, shift: tuple[float, float], interp: int) -> np.ndarray:
        # dst(x) = src(x - shift + MARGIN): the texture's origin sits MARGIN pixels inside.
        m = np.array([[1.0, 0.0, shift[0] - MARGIN], [0.0, 1.0, shift[1] - MARGIN]])
        h, w = INTRINSICS.height, INTRINSICS.width
        return cv2.warpAffine(img, m, (w, h), flags=interp, borderMode=cv2.BORDER_REFLECT)

    def labels(self, k: int) -> np.ndarray:
        """(H, W) int: 1 on the foreground, 0 on the background, at frame k."""
        return self._warp(self._mask, self.fg_shift(k), cv2.INTER_NEAREST).astype(int)

    def frame(self, k: int) -> Frame:
        """Frame k."""
        bg = self._warp(self._bg, self.bg_shift(k), cv2.INTER_LINEAR)
        fg = self._warp(self._fg, self.fg_shift(k), cv2.INTER_LINEAR)
        lab = self.labels(k)
        grey = np.where(lab == 1, fg, bg)
        z_fg = self.z_fg if self.fg_depth is None else self.fg_depth(k)
        depth = np.where(lab == 1, z_fg, self.z_bg).astype(np.float32)
        if self.noise > 0:
            grey = grey + self._noise_rng.normal(0.0, self.noise, grey.shape)
            depth = depth + (1.5e-3 * depth**2 * self._noise_rng.normal(size=depth.shape)).astype(
                np.float32
            )
        if self.invalid_rect is not None:
            x0, y0, x1, y1 = self.invalid_rect
            depth[y0:y1, x0:x1] = np.nan
        grey8 = np.clip(np.rint(grey), 0, 255).astype(np.uint8)
        rgb = np.repeat(grey8[:, :, None], 3, axis=2)
        return Frame(k, 0.1 * k, rgb, depth, INTRINSICS)

    def true_pixels(self, pixels0: np.ndarray, k0: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Where pixels (N, 2) seen at frame k0 are at frame k, and their labels (N,) at k0."""
        lab = self.labels(k0)
        cols = np.clip(np.rint(pixels0[:, 0]).astype(int), 0, INTRINSICS.width - 1)
        rows = np.clip(np.rint(pixels0[:, 1]).astype(int), 0, INTRINSICS.height - 1)
        part = lab[rows, cols]
        out = np.empty_like(pixels0, dtype=float)
        for p, shift in ((0, self.bg_shift), (1, self.fg_shift)):
            d = np.subtract(shift(k), shift(k0))
            out[part == p] = pixels0[part == p] + d
        return out, part


def test_planes_move_exactly_as_told():
    planes = Planes(fg_shift=lambda k: (2.5 * k, -1.0 * k))
    f0, f2 = planes.frame(0), planes.frame(2)
    g0, g2 = f0.rgb[:, :, 0].astype(float), f2.rgb[:, :, 0].astype(float)
    # Inside the rectangle, frame 2 is frame 0 moved by (5, -2) pixels.
    assert np.abs(g2[200:260, 260:380] - g0[202:262, 255:375]).mean() < 1.0
    # The background does not move; depth follows the rectangle.
    assert np.array_equal(g2[10:60, 10:100], g0[10:60, 10:100])
    assert f2.depth[240, 300] == 1.0 and f2.depth[20, 20] == 2.0
