"""Scenes rendered by another renderer: pybullet's TinyRenderer, in the scene-folder layout of
``omip-py bench --external`` (``NAME.bag``, ``gt.json``, ``labels.npz``).

The project's own renderer drew every scene its estimator was tuned on. This script draws more
of them with an independent one: point-sampled block textures (3-8 cm on the room, 1.5-4 cm on
the furniture, as in the two external scenes), its own rasteriser and lighting, and a
Kinect-like depth noise added here. One articulated part per scene, its kind, share of the
image (3-20 %), textures and motion drawn from the seed: a side-hinged door, a sliding pane, a
drawer, a bottom-hinged door or a lid; static camera, no TF. Then::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/tiny_scenes.py --out /tmp/tiny --seeds 10
    OPENBLAS_NUM_THREADS=1 .venv/bin/omip-py bench --no-named --no-speed --no-ablation \\
        --external /tmp/tiny

Needs pybullet (``.venv/bin/python -m pip install pybullet==3.2.7``), which the package does not
depend on.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

KINDS = ("door", "sliding pane", "drawer", "bottom-hinged door", "lid")
W, H, FX = 640, 480, 525.0
CX, CY = (W - 1) / 2.0, (H - 1) / 2.0
NEAR, FAR = 0.1, 8.0


def _texture(rng: np.random.Generator, folder: Path, name: str, extent_m: float,
             block_m: tuple[float, float]) -> Path:
    """A PNG of random grey blocks ``block_m`` wide (a range) over a face ``extent_m`` wide (the
    renderer maps the whole image on every face), contrast and mean drawn from ``rng``."""
    import cv2

    n = int(np.clip(round(extent_m / rng.uniform(*block_m)), 4, 256))
    lo = float(rng.uniform(0.05, 0.5))
    hi = lo + float(rng.uniform(0.25, 0.95)) * (1.0 - lo)
    blocks = rng.uniform(lo, hi, (n, n))
    tint = rng.uniform(0.8, 1.0, 3)
    img = np.clip(blocks[..., None] * tint[None, None] * 255.0, 0, 255).astype(np.uint8)
    img = cv2.resize(img, (1024, 1024), interpolation=cv2.INTER_NEAREST)
    path = folder / f"{name}.png"
    cv2.imwrite(str(path), img)
    return path


def _box(p, half: np.ndarray, pos: np.ndarray, tex: int) -> int:
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half.tolist())
    body = p.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, basePosition=pos.tolist())
    p.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1])
    return body


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _quat(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat().tolist()  # x, y, z, w


#: Per kind: the part's width and height (a lid's depth) ranges (m), and its thickness.
_SIZES = {
    "door": ((0.4, 0.7), (0.8, 1.6), 0.02),
    "sliding pane": ((0.5, 0.9), (0.3, 0.5), 0.015),
    "drawer": ((0.3, 0.6), (0.15, 0.3), 0.02),
    "bottom-hinged door": ((0.4, 0.7), (0.3, 0.5), 0.02),
    "lid": ((0.4, 0.7), (0.3, 0.5), 0.02),
}


def _scene(seed: int):
    """The scene drawn from ``seed``: the kind, the share of the image the part covers, its
    size and the height of its carcass."""
    rng = np.random.default_rng([seed, 31])
    kind = KINDS[seed % len(KINDS)]
    share = float(rng.uniform(0.03, 0.20))
    (w_lo, w_hi), (h_lo, h_hi), thickness = _SIZES[kind]
    w, h = rng.uniform(w_lo, w_hi), rng.uniform(h_lo, h_hi)
    # A lid lies flat (its second extent is its depth); the other parts stand.
    size = np.array([w, h, thickness]) if kind == "lid" else np.array([w, thickness, h])
    base_z = float(rng.uniform(0.3, 0.8))
    return rng, kind, share, size, base_z


def render(seed: int, out: Path, frames: int) -> str:
    """Render scene ``seed`` into ``out/<name>/``; returns the name."""
    import cv2
    import pybullet as p

    from omip_py.estimator import CameraIntrinsics, Frame
    from omip_py.io.writer import write_recording

    rng, kind, share, size, base_z = _scene(seed)
    name = f"tiny_{seed:02d}_{kind.replace(' ', '_').replace('-', '_')}"
    folder = out / name
    folder.mkdir(parents=True, exist_ok=False)
    client = p.connect(p.DIRECT)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            texdir = Path(tmp)
            # Blocks as in the external scenes: 3-8 cm on the room, 1.5-4 cm on the furniture.
            extents = (6.0, 6.0, 6.0, 0.8, float(max(size)), 0.8)
            blocks = [(0.03, 0.08)] * 3 + [(0.015, 0.04)] * 3
            tex = [p.loadTexture(str(_texture(rng, texdir, f"t{i}", e, b)))
                   for i, (e, b) in enumerate(zip(extents, blocks, strict=True))]
            # The room: floor, back wall, side wall; the carcass the part sits in.
            _box(p, np.array([3.0, 3.0, 0.01]), np.array([0.0, 0.0, -0.01]), tex[0])
            _box(p, np.array([3.0, 0.01, 1.5]), np.array([0.0, 0.6, 1.5]), tex[1])
            _box(p, np.array([0.01, 3.0, 1.5]), np.array([-1.6, 0.0, 1.5]), tex[2])
            if kind == "lid":
                carcass_centre = np.array([0.0, 0.25, base_z / 2])
                carcass = np.array([size[0] / 2, size[1] / 2, base_z / 2])
            else:
                ch = size[2] / 2 + 0.05
                carcass_centre = np.array([0.0, 0.3, base_z + ch])
                carcass = np.array([size[0] / 2 + 0.08, 0.28, ch + 0.03])
            _box(p, carcass, carcass_centre, tex[3])
            # The part, at rest, and its joint (world frame: x right, y into the room, z up).
            if kind == "lid":
                rest = np.array([0.0, 0.25, base_z + size[2] / 2])
                hinge_point = np.array([0.0, 0.25 + size[1] / 2, base_z + size[2]])
                axis, jtype, final = np.array([1.0, 0.0, 0.0]), "revolute", rng.uniform(0.7, 1.3)
            else:
                rest = np.array([0.0, carcass_centre[1] - carcass[1] - size[1] / 2,
                                 carcass_centre[2]])
                if kind == "door":
                    hinge_point = rest + np.array([-size[0] / 2, -size[1] / 2, 0.0])
                    axis, jtype, final = np.array([0.0, 0.0, 1.0]), "revolute", rng.uniform(
                        0.8, 1.4)
                elif kind == "bottom-hinged door":
                    hinge_point = rest + np.array([0.0, -size[1] / 2, -size[2] / 2])
                    axis, jtype, final = np.array([1.0, 0.0, 0.0]), "revolute", rng.uniform(
                        0.6, 1.2)
                elif kind == "drawer":
                    hinge_point = rest
                    axis, jtype, final = np.array([0.0, -1.0, 0.0]), "prismatic", rng.uniform(
                        0.15, 0.3)
                else:
                    hinge_point = rest
                    axis, jtype, final = np.array([0.0, 0.0, 1.0]), "prismatic", rng.uniform(
                        0.12, 0.25)
            part = _box(p, size / 2, rest, tex[4])
            # The camera: in front of the part, raised, a little to one side.
            az = float(rng.uniform(-0.5, 0.5))
            el = float(rng.uniform(0.15, 0.6))
            # As far away as makes the part's face cover ``share`` of the image at rest (a lid
            # is seen from above at the elevation), within 0.8-3 m.
            if kind == "lid":
                area = size[0] * size[1] * math.sin(el)
            else:
                area = size[0] * size[2] * math.cos(el) * math.cos(az)
            dist = float(np.clip(FX * math.sqrt(area / (share * W * H)), 0.8, 3.0))
            target = rest + rng.uniform(-0.05, 0.05, 3)
            eye = target + dist * np.array(
                [math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)])
            fwd = (target - eye) / np.linalg.norm(target - eye)
            right = np.cross(fwd, [0.0, 0.0, 1.0])
            right /= np.linalg.norm(right)
            down = np.cross(fwd, right)
            R_wc = np.stack([right, down, fwd], axis=1)  # optical camera axes in the world
            view = p.computeViewMatrix(eye.tolist(), target.tolist(), (-down).tolist())
            fov = math.degrees(2 * math.atan(H / 2 / FX))
            proj = p.computeProjectionMatrixFOV(fov, W / H, NEAR, FAR)
            onset = int(rng.integers(15, 35))
            span = int(0.55 * frames)
            values = []
            for k in range(frames):
                s = min(max((k - onset) / span, 0.0), 1.0)
                values.append(float(final) * 0.5 * (1 - math.cos(math.pi * s)))
            # Revolute parts open out of their carcass, towards the camera side (-y): a side
            # door and a lid turn negatively about their axes, a bottom-hinged door positively.
            sign = 1.0 if kind == "bottom-hinged door" else -1.0

            def pose(v: float) -> tuple[np.ndarray, np.ndarray]:
                if jtype == "revolute":
                    R = _rot(axis, sign * v)
                    return R, hinge_point + R @ (rest - hinge_point)
                return np.eye(3), rest + v * axis

            def to_cam(x: np.ndarray) -> np.ndarray:
                return (x - eye) @ R_wc

            intr = CameraIntrinsics(FX, FX, CX, CY, W, H)
            label_frames = [k for k in range(frames) if k % 10 == 0 or k == frames - 1]
            labels = []
            noise = np.random.default_rng([seed, 32])
            bright = float(noise.uniform(0, 2 * math.pi))

            def frames_iter():
                for k in range(frames):
                    R, t = pose(values[k])
                    p.resetBasePositionAndOrientation(part, t.tolist(), _quat(R))
                    _, _, rgba, zbuf, seg = p.getCameraImage(W, H, view, proj,
                                                             renderer=p.ER_TINY_RENDERER)
                    rgba = np.reshape(rgba, (H, W, 4)).astype(np.float32)
                    zbuf = np.reshape(zbuf, (H, W)).astype(np.float64)
                    seg = np.reshape(seg, (H, W))
                    z = FAR * NEAR / (FAR - (FAR - NEAR) * zbuf)
                    z[zbuf >= 1.0 - 1e-9] = np.nan
                    sigma = 1.2e-3 + 1.9e-3 * (np.nan_to_num(z, nan=0.4) - 0.4) ** 2
                    dz = z + noise.standard_normal(z.shape) * sigma
                    big = np.nan_to_num(z, nan=1e3).astype(np.float32)
                    k3 = np.ones((3, 3), np.uint8)
                    edge = (cv2.dilate(big, k3) - cv2.erode(big, k3)) > 0.05 * big
                    drop = (edge & (noise.random(z.shape) < 0.7)) | (noise.random(z.shape) < 0.01)
                    dz[drop | (dz > 4.0)] = np.nan
                    gain = 1.0 + 0.03 * math.sin(2 * math.pi * k / frames + bright)
                    rgb = rgba[..., :3] * gain + noise.standard_normal((H, W, 1)) * 3.0
                    rgb = np.clip(rgb, 0, 255).astype(np.uint8)
                    if k in label_frames:
                        labels.append(np.where(seg == part, 1, 0).astype(np.uint8))
                    yield Frame(k, k / 30.0, rgb, dz.astype(np.float32), intr)

            write_recording(folder / f"{name}.bag", frames_iter(), "ros1", compressed=True,
                            rgb_topic="/camera/rgb/image_rect_color")
            R_last, t_last = pose(values[-1])
            if jtype == "revolute":
                # the point of the hinge at the child's middle
                point = to_cam(hinge_point + np.dot(t_last - hinge_point, axis) * axis)
            else:
                point = to_cam(t_last)  # the child's centre
            axis_cam = axis @ R_wc
            gt = {
                "scene": name, "n_frames": frames, "fps": 30.0, "width": W, "height": H,
                "fx": FX, "fy": FX, "cx": CX, "cy": CY,
                "frame": "camera0 (optical frame of the first camera frame)",
                "parts": ["static", "part"], "ignore_label": 255,
                "stamps": [k / 30.0 for k in range(frames)],
                "camera": [np.eye(4).tolist()] * frames,
                "joints": [{
                    "parent": "static", "child": "part", "type": jtype, "onset": onset,
                    "unit": "rad" if jtype == "revolute" else "m", "values": values,
                    "axis": axis_cam.tolist(), "point": point.tolist(),
                }],
                "kind": kind, "distance_m": dist, "share_drawn": share,
            }
            (folder / "gt.json").write_text(json.dumps(gt))
            np.savez_compressed(folder / "labels.npz", frames=np.array(label_frames),
                                labels=np.stack(labels), parts=np.array(["static", "part"]),
                                ignore=np.int64(255))
    finally:
        p.disconnect(client)
    return name


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=150)
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        print(render(seed, out, args.frames), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
