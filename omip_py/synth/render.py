"""RGB-D rendering of the synthetic scenes by ray casting (open3d RaycastingScene, CPU only).

Each frame the scene's boxes are posed in the current camera frame and one ray per pixel is cast
through the pixel's centre, ``((u - cx) / fx, (v - cy) / fy, 1)`` (OpenCV convention, so
``CameraIntrinsics.backproject`` of a pixel and its depth gives the hit point exactly; the hit
distance along that ray is the depth z itself). Colour comes from a band-limited, tileable noise
texture mapped onto every face at a fixed scale in the face's own coordinates (one ``cv2.remap`` per
frame from the hit's triangle and barycentric coordinates), so the texture moves exactly with its
part and has corners for Shi-Tomasi at every scale from 1 to 10 cm (from 4 cm on the moving
parts); faces are shaded by a fixed light so that turning parts change brightness as real ones
do; the colour image is blurred by the camera's point-spread function (``OPTICS_SIGMA_PX``), as a
real camera's is.

'kinect' noise: depth noise sigma = 1.5e-3 z^2 m correlated over a few pixels, millimetre
quantisation, holes in the shadow beside depth edges and at grazing angles, depth outside
[min_range_m, max_range_m] invalid; Gaussian colour noise. Every random draw comes from a
generator seeded by (seed, frame).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from omip_py.estimator import Frame
from omip_py.synth.kinematics import SceneMotion, Timeline, scene_motion
from omip_py.synth.options import SynthOptions
from omip_py.synth.scenes import ROOM_BOXES, Box, SceneSpec, get_scene
from omip_py.synth.truth import NO_LABEL, OCCLUDER_LABEL, SceneTruth, truth_from_motion

__all__ = ["FrameTruth", "Renderer", "render_scene"]

#: Texture scale: metres per texel.
TEXEL_M = 0.0025
#: Texture tile size in texels (the pattern repeats every TILE * TEXEL_M = 2.56 m).
TILE = 1024
#: Depth noise of a structured-light sensor: sigma = DEPTH_SIGMA_Z2 * z^2 (m).
DEPTH_SIGMA_Z2 = 1.5e-3
#: Correlation length (Gaussian sigma, pixels) of the depth noise.
DEPTH_NOISE_CORRELATION_PX = 1.5
#: Relative depth jump between neighbouring pixels that counts as a depth edge.
EDGE_JUMP = 0.03
#: Cosine of the incidence angle below which the sensor returns no depth.
GRAZING_COS = 0.12
#: Standard deviation of the colour noise (levels of 255).
COLOR_SIGMA = 2.5
#: Standard deviation (pixels) of the camera's blur (optics and demosaicing) applied to the colour
#: image. Point-sampled at pixel centres, the texture's sharp edges alias: a part moving half a
#: pixel changed its image by more than a translation does, and LK residuals of correct tracks on
#: the drawer were 9.6 grey levels (median; static surfaces 0) against 3.0 with a 1-pixel blur.
OPTICS_SIGMA_PX = 1.0
#: Renderings averaged over a frame's exposure with motion blur (the frame's own and earlier).
MOTION_BLUR_SAMPLES = 4

_PART_TINTS = np.array(
    [
        [0.95, 0.92, 0.85],  # static: warm grey
        [1.00, 0.88, 0.35],  # yellow
        [0.60, 0.95, 1.00],  # cyan
        [0.70, 1.00, 0.65],  # green
        [1.00, 0.75, 0.95],  # pink
    ]
)
_HAND_TINT = np.array([1.0, 0.78, 0.62])
# Texture contrast (darkest, brightest fraction of the tint): moving parts have the strongest,
# so that their corners are the strongest in view; the room the weakest; skin is smooth.
_CONTRAST_MOVING = (0.05, 1.0)
_CONTRAST_CARCASS = (0.22, 0.90)
_CONTRAST_ROOM = (0.28, 0.85)
_CONTRAST_HAND = (0.55, 0.90)
#: Finest detail (m) of the pattern on the moving parts and the hand: the room's pattern (finest
#: detail 1 cm at 640x480) stretched to it; at 640x480, blobs 4-24 cm instead of 1-6 cm. On the
#: room's fine pattern a corner detector finds a corner every minimum distance, everywhere; a
#: feature tracker that spreads its features evenly in 3D (as level 1 does, by neighbour counts)
#: then favours the surfaces seen at a slant -- floor, tops -- over the fronts of drawers and
#: doors, which face the camera. The coarser pattern has fewer, strong corners, each with fewer
#: neighbours, so that the fronts get their share of the features (at 640x480 with 300 features,
#: 48-82 on the fronts of the drawer, the cabinet's drawer and door and the chain's box at frame 0,
#: instead of 19-43 with the room's pattern). Fixed in metres, as a real object's pattern is: at
#: 320x240, where the room's pattern is coarser to stay above the pixel scale, it is stretched
#: less.
MOVING_MIN_WAVELENGTH_M = 0.04
# Barycentric distance to a triangle's edge below which a hit may be on the edge (and tie with
# the triangle across it): far above the rounding of embree's barycentrics, far below a pixel.
_EDGE_BARY = 1e-4
_LIGHT_W = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one rendered frame.

    Attributes:
        index: frame index.
        labels: (H, W) int16: part index, ``NO_LABEL`` (-1) where no surface was hit,
            ``OCCLUDER_LABEL`` (-2) on the hand.
        depth: (H, W) float32 exact depth (m) before noise, NaN where no surface was hit.
    """

    index: int
    labels: np.ndarray
    depth: np.ndarray


@dataclass(frozen=True)
class _Hits:
    """First hits of a grid of rays.

    Attributes:
        z: (H, W) float32 hit distance (the depth), inf where nothing was hit.
        tri: (H, W) index of the triangle hit, T (the number of triangles) where none; uint8
            (intp with more than 255 triangles).
        bary: (H, W, 2) float32 barycentric coordinates of the hit on its triangle.
    """

    z: np.ndarray
    tri: np.ndarray
    bary: np.ndarray

    def copy(self) -> _Hits:
        return _Hits(self.z.copy(), self.tri.copy(), self.bary.copy())


@dataclass(frozen=True)
class _Look:
    """A rendering's look as a whole: texel sampling, camera blur, lighting and exposure drift.

    Attributes:
        point_sampled: texels point-sampled (nearest) rather than interpolated.
        optics_sigma_px: standard deviation of the camera's blur (0: none).
        light_turn_rad: the light's turn about the vertical over the recording.
        exposure_amp: relative amplitude of the exposure drift.
        exposure_period_s, exposure_phase: its period and phase.
    """

    point_sampled: bool
    optics_sigma_px: float
    light_turn_rad: float
    exposure_amp: float
    exposure_period_s: float
    exposure_phase: float

    @staticmethod
    def classic() -> _Look:
        return _Look(False, OPTICS_SIGMA_PX, 0.0, 0.0, 1.0, 0.0)

    @staticmethod
    def draw(seed: int) -> _Look:
        """A random look: half the renderings point-sampled, a blur from none to the classic
        one, the light turning up to 20 degrees, the exposure drifting up to 8 %."""
        rng = np.random.default_rng([seed, 14])
        return _Look(
            point_sampled=bool(rng.integers(2)),
            optics_sigma_px=float(rng.choice([0.0, 0.5, OPTICS_SIGMA_PX])),
            light_turn_rad=float(np.radians(rng.uniform(-20.0, 20.0))),
            exposure_amp=float(rng.uniform(0.0, 0.08)),
            exposure_period_s=float(rng.uniform(2.0, 8.0)),
            exposure_phase=float(rng.uniform(0.0, 2 * np.pi)),
        )

    def light(self, u: float) -> np.ndarray:
        """The light's direction (3,) in W at normalised time u."""
        if self.light_turn_rad == 0.0:
            return _LIGHT_W
        a = self.light_turn_rad * u
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ _LIGHT_W

    def exposure(self, t: float) -> float:
        """The exposure gain t seconds after the first frame (1 at t = 0)."""
        if self.exposure_amp == 0.0:
            return 1.0
        w = 2 * np.pi / self.exposure_period_s
        return 1.0 + self.exposure_amp * (np.sin(w * t + self.exposure_phase)
                                          - np.sin(self.exposure_phase))


#: Texture kinds of a random look, in the order of the atlas's tiles.
TEXTURE_KINDS = ("fine noise", "coarse blocks", "stripes", "near-uniform with marks",
                 "wood grain")


def _smooth_noise(rng: np.random.Generator, sigma_texels: float) -> np.ndarray:
    """Tileable, unit-variance Gaussian-filtered noise (TILE, TILE)."""
    f = np.fft.fftfreq(TILE)
    r2 = f[:, None] ** 2 + f[None, :] ** 2
    spec = np.exp(-2 * (np.pi * sigma_texels) ** 2 * r2) * np.exp(
        2j * np.pi * rng.random((TILE, TILE)))
    n = np.real(np.fft.ifft2(spec))
    return (n - n.mean()) / n.std()


@lru_cache(maxsize=2)
def _texture_atlas(seed: int) -> np.ndarray:
    """The tiles (len(TEXTURE_KINDS) * TILE, TILE) float32 in [0, 1] of a random look, one per
    kind of ``TEXTURE_KINDS``, stacked along the rows; every tile is tileable."""
    rng = np.random.default_rng([seed, 15])
    tiles = [_texture(seed, 0.01)]
    # Coarse blocks: rectangles of random grey, 2-8 cm, in rows offset like bricks.
    cell = int(rng.integers(8, 33))
    grid = rng.random((TILE // cell + 1, TILE // cell + 1))
    yy, xx = np.mgrid[0:TILE, 0:TILE]
    shift = (yy // cell % 2) * (cell // 2)
    tiles.append(grid[yy // cell, ((xx + shift) // cell) % grid.shape[1]])
    # Stripes: a square-ish wave along one axis (period 4-16 cm), a little noise on it.
    period = TILE / int(rng.integers(16, 64))
    stripes = 0.5 + 0.5 * np.tanh(3.0 * np.sin(2 * np.pi * xx / period))
    tiles.append(0.85 * stripes + 0.15 * (0.5 + 0.2 * _smooth_noise(rng, 3.0)))
    # Near-uniform: faint shading and a few small dark marks (dots and short strokes).
    plain = 0.75 + 0.03 * _smooth_noise(rng, 40.0)
    for _ in range(int(rng.integers(20, 80))):
        cy, cx = rng.integers(0, TILE, 2)
        ry, rx = rng.integers(2, 6), rng.integers(2, 18)
        ys, xs = np.ogrid[-ry:ry + 1, -rx:rx + 1]
        blob = (ys / ry) ** 2 + (xs / rx) ** 2 <= 1.0
        rows, cols = (cy + np.arange(-ry, ry + 1)) % TILE, (cx + np.arange(-rx, rx + 1)) % TILE
        plain[np.ix_(rows, cols)] = np.where(blob, rng.uniform(0.0, 0.4),
                                             plain[np.ix_(rows, cols)])
    tiles.append(plain)
    # Wood grain: long rings along x, warped by smooth noise, with fine fibres.
    warp = _smooth_noise(rng, 60.0)
    rings = np.sin(2 * np.pi * (yy / (TILE / int(rng.integers(20, 60))) + 1.5 * warp))
    fibres = _smooth_noise(rng, 1.5)
    wood = 0.5 + 0.35 * np.tanh(1.5 * rings) + 0.08 * fibres
    tiles.append(wood)
    atlas = np.concatenate([np.clip(t, 0.0, 1.0) for t in tiles], axis=0)
    return atlas.astype(np.float32)


@lru_cache(maxsize=4)
def _texture(seed: int, min_wavelength_m: float) -> np.ndarray:
    """A tileable texture (TILE, TILE) float32 in [0, 1]: sharp-edged blobs 1-6 cm across.

    Band-pass noise (flat spectrum between ``min_wavelength_m`` and 6 cm, plus a weaker 1/f part
    up to 30 cm) pushed towards black and white by a tanh, so that blob edges meet at corners
    everywhere; the band's lower end keeps the pattern above the pixel scale, so that it does not
    alias as surfaces move.
    """
    rng = np.random.default_rng([seed, 6])
    f = np.fft.fftfreq(TILE) / TEXEL_M  # cycles per metre
    r = np.hypot(f[:, None], f[None, :])
    lo, hi = 1.0 / 0.06, 1.0 / min_wavelength_m
    amp = np.exp(-((r / hi) ** 6)) * (1.0 - np.exp(-((r / lo) ** 2)))
    # A weaker 1/f component at 6-30 cm makes every neighbourhood look different from the next.
    amp += 0.35 * np.exp(-((r / lo) ** 2)) * (r > 1.0 / 0.3) * lo / np.maximum(r, 1e-6)
    spec = amp * np.exp(2j * np.pi * rng.random((TILE, TILE)))
    noise = np.real(np.fft.ifft2(spec))
    noise = (noise - noise.mean()) / noise.std()
    return (0.5 + 0.5 * np.tanh(2.0 * noise)).astype(np.float32)


def _box_faces(box: Box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """24 vertices (24, 3), 12 triangles (12, 3) and per-vertex face coordinates (24, 2) in m."""
    c, h = box.center, box.half
    verts, tris, coords = [], [], []
    for axis in range(3):
        a, b = [i for i in range(3) if i != axis]
        for sign in (-1.0, 1.0):
            base = len(verts)
            corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
            for sa, sb in corners:
                p = np.empty(3)
                p[axis] = sign
                p[a], p[b] = sa, sb
                verts.append(c + p * h)
                coords.append([(sa + 1) * h[a], (sb + 1) * h[b]])
            # Outward winding: the normal of (v0, v1, v2) must point along sign * e_axis.
            n = np.cross(verts[base + 1] - verts[base], verts[base + 2] - verts[base])
            if n[axis] * sign > 0:
                tris += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
            else:
                tris += [[base, base + 2, base + 1], [base, base + 3, base + 2]]
    return np.array(verts), np.array(tris), np.array(coords)


class Renderer:
    """Renders one scene frame by frame; holds the mesh, texture and rays.

    Args:
        scene: the scene.
        options: the rendering options.
        motion: the scene's motion at the frames of ``options`` (computed if None).
        tf: give each Frame the true camera pose ``T_c0_ck`` as ``T_world_camera`` (the TF of a
            recording); off by default, so that a run on the frames estimates the camera.
    """

    def __init__(self, scene: SceneSpec, options: SynthOptions, motion: SceneMotion | None = None,
                 tf: bool = False):
        import open3d as o3d

        self._o3d = o3d
        self.scene = scene
        self.options = options
        self.tf = tf
        self.motion = motion or scene_motion(scene, options)
        # The finest texture detail spans at least 4 pixels at 1.2 m.
        min_wavelength = max(0.01, 4 * 1.2 / min(options.fx, options.fy))
        self.appearance = "random" if scene.randomised else options.appearance
        self.look = _Look.draw(options.seed) if self.appearance == "random" else _Look.classic()
        self._min_wavelength = min_wavelength
        moving_scale = max(1.0, MOVING_MIN_WAVELENGTH_M / min_wavelength)
        rng = np.random.default_rng([options.seed, 7])
        look_rng = np.random.default_rng([options.seed, 13])
        verts, tris, tex, owner, tint, contrast, box_of, group, row = [], [], [], [], [], [], [], \
            [], []
        P = len(scene.parts)
        boxes = [(i, j, b, i) for i, p in enumerate(scene.parts) for j, b in enumerate(p.boxes)]
        boxes += [(OCCLUDER_LABEL, 0, b, P) for b in scene.hand_boxes]
        boxes += [(OCCLUDER_LABEL, 0, b, P + 1 + c)
                  for c, arm in enumerate(scene.crossers) for b in arm.boxes]
        for lab, j, box, grp in boxes:
            v, t, uv = _box_faces(box)
            # Each face gets its own random place in the tile, so faces do not look alike.
            offsets = np.repeat(rng.uniform(0, TILE, (6, 2)), 4, axis=0)
            tris.append(t + sum(len(x) for x in verts))
            verts.append(v)
            shade = rng.uniform(0.95, 1.05, (6, 1))
            owner.append(np.full(len(t), lab))
            group.append(np.full(len(t), grp))
            box_of.append(np.full(len(t), len(box_of)))
            if self.appearance == "random" and lab != OCCLUDER_LABEL:
                # Every surface draws its look from one distribution, moving or not.
                kind = int(look_rng.integers(len(TEXTURE_KINDS)))
                scale = float(np.exp(look_rng.uniform(np.log(0.5), np.log(4.0))))
                lo = float(look_rng.uniform(0.03, 0.6))
                c = (lo, lo + float(look_rng.uniform(0.08, 0.95)) * (1.0 - lo))
                base = look_rng.uniform(0.35, 1.0, 3)
                tex.append(uv / (TEXEL_M * scale) + offsets)
                row.append(np.full(len(t), kind * TILE, np.float32))
            else:
                # Classic: moving parts and the hand wear a coarser pattern (see
                # MOVING_MIN_WAVELENGTH_M) unless the look is 'even'.
                coarse = lab != 0 and (self.appearance == "classic" or lab == OCCLUDER_LABEL)
                scale = moving_scale if coarse else 1.0
                tex.append(uv / (TEXEL_M * scale) + offsets)
                base = _HAND_TINT if lab == OCCLUDER_LABEL else _PART_TINTS[lab % len(_PART_TINTS)]
                if lab == OCCLUDER_LABEL:
                    c = _CONTRAST_HAND
                elif lab != 0:
                    c = _CONTRAST_MOVING if self.appearance == "classic" else _CONTRAST_CARCASS
                else:
                    c = _CONTRAST_ROOM if j < len(ROOM_BOXES) else _CONTRAST_CARCASS
                # Skin in a random look: its texture is the smooth first kind's.
                row.append(np.zeros(len(t), np.float32))
            tint.append(np.repeat(np.asarray(base)[None] * shade, 2, axis=0))
            contrast.append(np.tile(c, (len(t), 1)))
        self.vertices = np.concatenate(verts)  # (V, 3) at rest, in W (hand: in its frame)
        self.triangles = np.concatenate(tris).astype(np.uint32)  # (T, 3)
        self.tex = np.concatenate(tex).astype(np.float32)  # (V, 2) texel coordinates
        self.tri_owner = np.concatenate(owner).astype(np.int16)  # (T,)
        self.tri_tint = np.concatenate(tint).astype(np.float32)  # (T, 3)
        tri_contrast = np.concatenate(contrast).astype(np.float32)  # (T, 2) darkest, brightest
        self.vertex_owner = np.zeros(len(self.vertices), dtype=np.int64)
        self.vertex_owner[self.triangles.reshape(-1)] = np.repeat(self.tri_owner, 3)
        # Which pose moves a vertex: a part's (0..P-1), the hand's (P), a crossing arm's (P+1..).
        tri_group = np.concatenate(group).astype(np.int64)
        self.vertex_group = np.zeros(len(self.vertices), dtype=np.int64)
        self.vertex_group[self.triangles.reshape(-1)] = np.repeat(tri_group, 3)
        self._tri_group = tri_group
        self._tri_row = np.append(np.concatenate(row), np.float32(0.0)).astype(np.float32)
        # Per-triangle tables, each with one extra entry at the end for "no hit": texel
        # coordinates of corner 0 and the edges to corners 1 and 2 (6, T + 1), one row per
        # coordinate so that a pixel's texel coordinate is built from contiguous gathers; colour
        # at texture 0 and its gain to texture 1 (T + 1, 6), levels of 255.
        t_tex = self.tex[self.triangles]
        T = len(self.triangles)
        self._tri_tex = np.zeros((6, T + 1), np.float32)
        self._tri_tex[0:2, :-1] = t_tex[:, 0].T
        self._tri_tex[2:4, :-1] = (t_tex[:, 1] - t_tex[:, 0]).T
        self._tri_tex[4:6, :-1] = (t_tex[:, 2] - t_tex[:, 0]).T
        self._tri_colour = np.zeros((T + 1, 6), np.float32)
        self._tri_colour[:-1, 0:3] = self.tri_tint * tri_contrast[:, :1] * 250.0
        gain = tri_contrast[:, 1:] - tri_contrast[:, :1]
        self._tri_colour[:-1, 3:6] = self.tri_tint * gain * 250.0
        self._tri_colour[-1, 0:3] = 30.0
        self._tri_label = np.append(self.tri_owner, np.int16(NO_LABEL))
        # Triangle indices of the pixels fit a byte up to 21 boxes (every scene has fewer), where
        # a gather from a per-triangle table is a cv2.LUT.
        self._index_dtype = np.uint8 if T + 1 <= 256 else np.intp
        self._noise = _NoisePool(options.height, options.width, options.seed)
        W, H = options.width, options.height
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        rays = np.zeros((H, W, 6), dtype=np.float32)
        rays[..., 3] = (u - options.cx) / options.fx
        rays[..., 4] = (v - options.cy) / options.fy
        rays[..., 5] = 1.0
        self._rays_np = rays
        self._rays = o3d.core.Tensor(rays)
        self._inv_ray_norm = (1.0 / np.linalg.norm(rays[..., 3:], axis=2)).astype(np.float32)
        self._T_ck_w = np.linalg.inv(self.motion.T_w_ck)
        # Box of each triangle, for the outlines of the boxes in an image.
        box_dtype = np.uint8 if len(box_of) < 255 else np.uint16
        self._tri_box = np.append(np.concatenate(box_of), np.iinfo(box_dtype).max).astype(box_dtype)
        self._static_tris = np.nonzero(self.tri_owner == 0)[0]
        self._static_vertices = np.unique(self.triangles[self._static_tris])
        # Motion blur: renderers of the same scene at earlier moments of each frame's exposure.
        self._shutter: list[Renderer] = []
        if options.motion_blur > 0:
            still = replace(options, motion_blur=0.0)
            tl = self.motion.timeline
            duration = max(float(tl.stamps[-1] - tl.stamps[0]), 1e-9)
            for j in range(1, MOTION_BLUR_SAMPLES):
                back = options.motion_blur * j / (MOTION_BLUR_SAMPLES - 1) / options.rate_hz
                sub = Timeline(tl.stamps - back, tl.slots, np.clip(tl.u - back / duration, 0, 1))
                self._shutter.append(Renderer(scene, still, scene_motion(scene, still, sub)))
        self._static_hits: _Hits | None = None
        self._static_key: np.ndarray | None = None
        self._last_static_vertices: np.ndarray | None = None

    @property
    def texture(self) -> np.ndarray:
        """The texture image (a tile, or the random look's atlas of tiles), made when first
        needed."""
        if self.appearance == "random":
            return _texture_atlas(self.options.seed)
        return _texture(self.options.seed, self._min_wavelength)

    @property
    def n_frames(self) -> int:
        return len(self.motion.timeline.stamps)

    def truth(self) -> SceneTruth:
        """The scene's ground truth for these options."""
        return truth_from_motion(self.scene, self.options, self.motion)

    def _posed_mesh(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (V, 3) in camera k and the indices of the triangles present."""
        m = self.motion
        n_parts, n_cross = len(self.scene.parts), len(self.scene.crossers)
        poses = np.empty((n_parts + 1 + n_cross, 4, 4))
        poses[:n_parts] = self._T_ck_w[k][None] @ m.T_w_part[:, k]
        poses[n_parts] = self._T_ck_w[k] @ m.T_w_hand[k]
        present = np.ones(len(poses), dtype=bool)
        present[n_parts] = m.hand_present[k]
        if n_cross:
            poses[n_parts + 1:] = self._T_ck_w[k][None] @ m.T_w_crossers[:, k]
            present[n_parts + 1:] = m.crossers_present[:, k]
        P = poses[self.vertex_group]
        v = np.einsum("vij,vj->vi", P[:, :3, :3], self.vertices) + P[:, :3, 3]
        return v, np.nonzero(present[self._tri_group])[0]

    def _cast(self, verts: np.ndarray, tris: np.ndarray, rays: np.ndarray | None = None) -> _Hits:
        """The first hits of rays (..., 6) (every pixel's if None) with triangles ``tris`` (N,).

        ``tris`` index ``self.triangles``; the hits name them by that index (T where nothing
        was hit).
        """
        o3d = self._o3d
        rc = o3d.t.geometry.RaycastingScene()
        rc.add_triangles(
            o3d.core.Tensor(verts.astype(np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(self.triangles[tris])),
        )
        rays = self._rays if rays is None else o3d.core.Tensor(np.ascontiguousarray(rays))
        hit = rc.cast_rays(rays)
        tri = self._global_index(hit["primitive_ids"].numpy(), tris)
        return _Hits(hit["t_hit"].numpy(), tri, hit["primitive_uvs"].numpy())

    def _global_index(self, prim: np.ndarray, tris: np.ndarray) -> np.ndarray:
        """Triangle indices into ``self.triangles`` (T: none) of open3d's primitive ids of a
        scene made of triangles ``tris`` (its INVALID_ID where nothing was hit)."""
        local = np.minimum(prim, len(tris)).astype(self._index_dtype)
        if len(tris) == len(self.triangles) and np.array_equal(tris, np.arange(len(tris))):
            return local
        return _gather(np.append(tris, len(self.triangles)).astype(self._index_dtype), local)

    def _hits(self, verts: np.ndarray, tri_idx: np.ndarray) -> _Hits:
        """The first hit of every pixel's ray with the triangles ``tri_idx`` posed at ``verts``.

        With a moving camera: one cast of the faces turned towards the camera
        (``_front_faces``). While the static part stands still in the camera, its hits are cast
        once and each frame casts only the other triangles (moving parts, hand), in the pixels
        of their projected bounding box, keeping the nearer hit. A ray's hit distance and
        barycentric coordinates on a triangle do not depend on the other triangles in the
        scene; where two triangles may be hit at the same distance -- a static and a moving one
        at exactly the same depth, a shared edge, boxes touching -- the full scene decides
        (``_recast_ties``), as it would have. (Coplanar overlapping faces within one of the two
        casts, which the scenes do not have, would be decided by that cast.) Measured on every
        scene, static camera, with and without the hand, 60 frames each: the full cast's hits
        at every pixel.
        """
        if self.options.camera == "moving":
            return self._cast(verts, self._front_faces(verts, tri_idx))
        static_v = verts[self._static_vertices]
        if self._static_key is None or not np.array_equal(static_v, self._static_key):
            previous, self._last_static_vertices = self._last_static_vertices, static_v
            self._static_hits = self._static_key = None
            if previous is None or not np.array_equal(static_v, previous):
                return self._cast(verts, tri_idx)
            # At rest in two frames running: likely to stay so.
            self._static_hits = self._cast(verts, self._static_tris)
            self._static_key = static_v
        moving = tri_idx[self.tri_owner[tri_idx] != 0]
        out = self._static_hits.copy()
        box = self._pixel_box(verts[np.unique(self.triangles[moving])]) if len(moving) else None
        if box is None:
            self._recast_ties(verts, tri_idx, out, np.zeros(out.z.shape, dtype=bool))
            return out
        rows, cols = box
        m = self._cast(verts, moving, self._rays_np[rows, cols])
        z = out.z[rows, cols]
        tie = (m.z == z) & np.isfinite(z)
        nearer = m.z < z
        np.copyto(z, m.z, where=nearer)
        np.copyto(out.tri[rows, cols], m.tri, where=nearer)
        np.copyto(out.bary[rows, cols], m.bary, where=nearer[..., None])
        suspect = np.zeros(out.z.shape, dtype=bool)
        suspect[rows, cols] = tie
        self._recast_ties(verts, tri_idx, out, suspect)
        return out

    def _front_faces(self, verts: np.ndarray, tri_idx: np.ndarray) -> np.ndarray:
        """The triangles of ``tri_idx`` that face the camera (or lie edge-on to it), and every
        triangle of a box the camera is inside.

        A ray from a camera outside a closed box meets one of the box's faces that turn towards
        the camera before any that turn away: the nearest hit is the same without the latter,
        except where a face turned away coincides with another box's face (either may then win,
        as in the full cast, where the order of the BVH decides), and at a box's outline, where a
        ray grazes its edge (2 pixels in 280 frames of the scenes differed from the full cast).
        Half the triangles: about a third less casting time for a moving camera.
        """
        tv = verts[self.triangles[tri_idx]]
        n = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
        # Outward normals: the camera (the origin) is in front of a face when n . v0 < 0.
        facing = np.einsum("ti,ti->t", n, tv[:, 0]) <= 1e-9 * np.linalg.norm(n, axis=1)
        box = self._tri_box[tri_idx].astype(np.intp)
        inside = np.bincount(box, weights=facing, minlength=box.max() + 1) == 0
        return tri_idx[facing | inside[box]]

    def _recast_ties(self, verts: np.ndarray, tri_idx: np.ndarray, hits: _Hits,
                     suspect: np.ndarray) -> None:
        """Cast the full scene again, in place, where a cast of part of it may have kept another
        of two triangles hit at the same distance than the full scene keeps.

        Which of two such triangles a cast keeps depends on the order in which its BVH visits
        them. Two triangles are hit at the same point where they share an edge (the hit is on an
        edge of its triangle) or where boxes touch or cross (beside another box in the image);
        pixels at the image's border have neighbours out of view, so they are cast again too.

        Args:
            verts, tri_idx: the posed mesh and its triangles present.
            hits: the hits to correct.
            suspect: (H, W) bool, further pixels to cast again.
        """
        import cv2

        ids = _gather(self._tri_box, hits.tri)
        kernel = np.ones((3, 3), np.uint8)
        # Constant borders unlike every id: border pixels are cast again.
        lo = cv2.erode(ids, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        hi = cv2.dilate(ids, kernel, borderType=cv2.BORDER_CONSTANT,
                        borderValue=int(np.iinfo(ids.dtype).max))
        suspect |= lo != hi
        b = hits.bary
        edge = np.minimum(np.minimum(b[..., 0], b[..., 1]), 1.0 - b[..., 0] - b[..., 1])
        suspect |= (edge < _EDGE_BARY) & np.isfinite(hits.z)
        v, u = np.nonzero(suspect)
        full = self._cast(verts, tri_idx, self._rays_np[v, u])
        hits.z[v, u], hits.tri[v, u], hits.bary[v, u] = full.z, full.tri, full.bary

    def _pixel_box(self, points: np.ndarray) -> tuple[slice, slice] | None:
        """Rows and columns of the pixels whose rays can meet the convex hull of points (N, 3)
        in the camera frame: all pixels if a point is not in front of the camera, None if the
        box misses the image."""
        opts = self.options
        H, W = opts.height, opts.width
        if points[:, 2].min() <= 1e-6:
            return slice(0, H), slice(0, W)
        u = points[:, 0] / points[:, 2] * opts.fx + opts.cx
        v = points[:, 1] / points[:, 2] * opts.fy + opts.cy
        # One pixel of margin on every side covers the rounding of the hits on the hull's edges.
        c0, c1 = max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 2, W)
        r0, r1 = max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 2, H)
        if c0 >= c1 or r0 >= r1:
            return None
        return slice(r0, r1), slice(c0, c1)

    def render(self, k: int) -> tuple[Frame, FrameTruth]:
        """Render frame k: the Frame and its FrameTruth."""
        import cv2

        opts = self.options
        rgb, z, tri, plane, valid = self._shade(k)
        if self._shutter:
            # Motion blur: the colour averaged over the exposure; depth and labels at its end.
            for sub in self._shutter:
                rgb += sub._shade(k)[0]
            rgb *= np.float32(1.0 / (1 + len(self._shutter)))
        labels = _gather(self._tri_label, tri)
        depth_true = np.where(valid, z, np.float32(np.nan))

        if opts.noise == "kinect":
            rng = np.random.default_rng([opts.seed, 5, k])
            cos_inc = _gather(plane, tri)
            cos_inc *= self._inv_ray_norm
            with np.errstate(divide="ignore", invalid="ignore"):
                cos_inc /= z
            depth = _kinect_depth(depth_true, cos_inc, opts, self._noise, rng)
            rgb += self._noise.normal(rgb.shape, rng) * np.float32(COLOR_SIGMA)
            np.maximum(rgb, 0.0, out=rgb)
        else:
            depth = depth_true.copy()
        rgb8 = cv2.convertScaleAbs(rgb)  # rounds and saturates at 255
        frame = Frame(
            index=k,
            stamp=float(self.motion.timeline.stamps[k]),
            rgb=rgb8,
            depth=depth,
            intrinsics=opts.intrinsics,
            T_world_camera=self.motion.T_c0_ck[k] if self.tf else None,
        )
        return frame, FrameTruth(k, labels, depth_true)

    def _shade(self, k: int) -> tuple[np.ndarray, ...]:
        """The noise-free colour (H, W, 3) float32 of frame k, with the hits' depth z (H, W),
        triangle indices (H, W), per-triangle plane offsets (T + 1,) and the hit mask (H, W)."""
        import cv2

        verts, tri_idx = self._posed_mesh(k)
        hits = self._hits(verts, tri_idx)
        z, tri, bary = hits.z, hits.tri, hits.bary
        valid = np.isfinite(z)

        # Per-triangle normals in camera k give the shading, and the planes' offsets the
        # incidence angle: on a plane n.X = c, a pixel's hit X = z d has cos = |c| / (z |d|).
        tv = verts[self.triangles]
        n = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        light_ck = self._T_ck_w[k][:3, :3] @ self.look.light(float(self.motion.timeline.u[k]))
        shade = 0.55 + 0.45 * np.clip(n @ light_ck, 0.0, 1.0)
        colour = self._tri_colour.copy()
        colour[:-1] *= shade[:, None]
        plane = np.zeros(len(colour), np.float32)
        plane[:-1] = np.abs(np.einsum("ti,ti->t", n, tv[:, 0]))

        # Texel coordinates at the hits, reduced to the tile (exactly: x - TILE * floor(x / TILE)
        # for x >= 0 only drops whole tiles), so that remap wraps only at the tile's edges: the
        # same texels and weights, on remap's fast path.
        shape = z.shape
        tx = np.empty((2,) + shape, np.float32)
        tmp = np.empty(shape, np.float32)
        for c in range(2):
            t = tx[c]
            _gather(self._tri_tex[2 + c], tri, out=t)
            t *= bary[..., 0]
            t += _gather(self._tri_tex[c], tri, out=tmp)
            _gather(self._tri_tex[4 + c], tri, out=tmp)
            tmp *= bary[..., 1]
            t += tmp
            np.multiply(t, np.float32(1.0 / TILE), out=tmp)
            np.floor(tmp, out=tmp)
            np.maximum(tmp, 0.0, out=tmp)
            tmp *= np.float32(TILE)
            t -= tmp
        if self.appearance == "random":
            tx[1] += _gather(self._tri_row, tri, out=tmp)
        interpolation = cv2.INTER_NEAREST if self.look.point_sampled else cv2.INTER_LINEAR
        grey = cv2.remap(self.texture, tx[0], tx[1], interpolation, borderMode=cv2.BORDER_WRAP)
        tri3 = cv2.merge([tri] * 3) if tri.dtype == np.uint8 else tri
        rgb = _gather(colour[:, 3:6], tri3)
        rgb *= cv2.merge([grey] * 3)
        rgb += _gather(colour[:, 0:3], tri3)
        if self.look.optics_sigma_px > 0:
            rgb = cv2.GaussianBlur(rgb, (0, 0), self.look.optics_sigma_px)
        stamps = self.motion.timeline.stamps
        gain = self.look.exposure(float(stamps[k] - stamps[0]))
        if gain != 1.0:
            rgb *= np.float32(gain)
        return rgb, z, tri, plane, valid

    def __iter__(self) -> Iterator[tuple[Frame, FrameTruth]]:
        for k in range(self.n_frames):
            yield self.render(k)


class _NoisePool:
    """Pre-drawn noise; each frame reads it at a seeded random offset.

    Drawing a million fresh numbers a frame costs more than the ray casting; a pool twice the size
    of a frame read at a random offset gives noise no estimator can tell from fresh. Depth noise
    is spatially correlated over a few pixels, as a structured-light sensor's is (it matches
    windows of the projected pattern); that also keeps compressed depth images small.
    """

    def __init__(self, height: int, width: int, seed: int):
        import cv2

        rng = np.random.default_rng([seed, 8])
        size = height * width * 3
        self._gauss = rng.standard_normal(2 * size, dtype=np.float32)
        self._unif = rng.random(2 * size, dtype=np.float32)
        field = rng.standard_normal((2 * height, 2 * width), dtype=np.float32)
        field = cv2.GaussianBlur(field, (0, 0), DEPTH_NOISE_CORRELATION_PX,
                                 borderType=cv2.BORDER_REFLECT)
        self._depth_field = field / field.std()

    def _take(self, pool: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator):
        n = int(np.prod(shape))
        start = int(rng.integers(0, len(pool) - n + 1))
        return pool[start:start + n].reshape(shape)

    def normal(self, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
        return self._take(self._gauss, shape, rng)

    def uniform(self, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
        return self._take(self._unif, shape, rng)

    def depth_field(self, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
        """Unit-variance, spatially correlated noise (H, W)."""
        h, w = shape
        y0 = int(rng.integers(0, self._depth_field.shape[0] - h + 1))
        x0 = int(rng.integers(0, self._depth_field.shape[1] - w + 1))
        return self._depth_field[y0:y0 + h, x0:x0 + w]


def _gather(table: np.ndarray, index: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``table[index]``: a per-triangle table (N,) or (N, C) read at an index image.

    Args:
        table: (N,) or (N, C) values.
        index: (H, W) or (M,) indices; uint8 (then N <= 256) or intp. With a (N, C) table a
            uint8 index has C channels (H, W, C), all equal.
        out: (H, W) or (H, W, C) array of the table's dtype to write into, or None.

    Returns:
        (H, W) or (H, W, C) values.
    """
    import cv2

    if index.dtype != np.uint8:
        return np.take(table, index[..., 0] if index.ndim == 3 else index, axis=0, out=out)
    lut = np.zeros((256,) + table.shape[1:], table.dtype)
    lut[:len(table)] = table
    if table.ndim == 2:
        lut = lut.reshape(256, 1, table.shape[1])
    return cv2.LUT(index, lut, dst=out)


def _kinect_depth(z: np.ndarray, cos_inc: np.ndarray, opts: SynthOptions, pool: _NoisePool,
                  rng: np.random.Generator) -> np.ndarray:
    """Structured-light depth (H, W) float32 from exact depth (NaN where no hit)."""
    import cv2

    zf = np.nan_to_num(z, nan=0.0)
    noise = pool.depth_field(z.shape, rng) * np.float32(DEPTH_SIGMA_Z2)
    out = np.rint((zf + noise * zf * zf) * 1000.0) / np.float32(1000.0)
    # The projector's shadow: pixels beside a nearer surface (a neighbour more than EDGE_JUMP * z
    # nearer, or no surface at all) return no depth, as do most pixels on the nearer side's rim.
    big = np.where(np.isfinite(z), z, 1e3).astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    zmin = cv2.erode(big, kernel)
    zmax = cv2.dilate(big, kernel)
    far_side = (big - zmin) > EDGE_JUMP * zmin
    near_side = (zmax - big) > EDGE_JUMP * big
    shadow = cv2.dilate(far_side.astype(np.uint8), np.ones((1, 3), np.uint8)).astype(bool)
    draw = pool.uniform(z.shape, rng)
    holes = (shadow & (draw < 0.9)) | (near_side & (draw < 0.4))
    # Grazing surfaces return nothing; nearly grazing ones are patchy.
    holes |= cos_inc < GRAZING_COS
    holes |= (cos_inc < 2 * GRAZING_COS) & (draw < 0.5)
    holes |= ~np.isfinite(z) | (out < opts.min_range_m) | (out > opts.max_range_m)
    out[holes] = np.nan
    return out.astype(np.float32)


def render_scene(name: str, options: SynthOptions | None = None, *, tf: bool = False
                 ) -> Iterator[tuple[Frame, FrameTruth]]:
    """Render a synthetic scene frame by frame.

    Args:
        name: one of ``list_scenes()``.
        options: rendering options; defaults if None.
        tf: give each Frame the true camera pose (see ``Renderer``).

    Returns:
        An iterator of (Frame, FrameTruth), one per frame. ``Frame.T_world_camera`` is the true
        camera pose ``T_c0_ck`` with ``tf`` (the identity throughout for a static camera), else
        None.

    Raises:
        UsageError: unknown scene.
    """
    options = options or SynthOptions()
    return iter(Renderer(get_scene(name, options.seed), options, tf=tf))
