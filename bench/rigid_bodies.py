"""Speed of level 2: milliseconds per frame for 1, 3 and 10 moving bodies at 300 features.

Synthetic feature tracks (static background plus N moving boxes, structured-light depth noise) go
through ``RigidBodyLevel.correct`` and ``predict`` with the AVPED segmenter seeding the bodies;
only the level's own calls are timed. Run::

    OPENBLAS_NUM_THREADS=1 python bench/rigid_bodies.py [--frames 90] [--bodies 1 3 10]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from omip_py.estimator import CameraIntrinsics, FeatureSet  # noqa: E402
from omip_py.levels.rigid_bodies import RigidBodyLevel  # noqa: E402
from omip_py.models import se3  # noqa: E402

INTRINSICS = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
FPS = 30.0
ONSET = 5


def _scene(n_bodies: int, n_points: int, seed: int):
    """Body-frame points (N, 3), part label (N,), and per part a function frame -> T_c0_part."""
    rng = np.random.default_rng(seed)
    n_static = n_points - n_points * n_bodies // (n_bodies + 2) if n_bodies < 10 else 100
    per_body = (n_points - n_static) // n_bodies
    n_static = n_points - per_body * n_bodies
    pts = [rng.uniform([-1.0, -0.7, 2.0], [1.0, 0.7, 2.1], size=(n_static, 3))]
    motions = [lambda k: np.eye(4)]
    cols = int(np.ceil(np.sqrt(n_bodies)))
    for b in range(n_bodies):
        cx = -0.6 + 1.2 * (b % cols + 0.5) / cols
        cy = -0.45 + 0.9 * (b // cols + 0.5) / cols
        half = 0.45 / cols
        lo, hi = [cx - half, cy - half * 0.6, 1.40], [cx + half, cy + half * 0.6, 1.50]
        pts.append(rng.uniform(lo, hi, size=(per_body, 3)))
        # every body a motion of its own: a slide along a random direction or a hinge along a
        # random axis through one of its edges
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        if b % 2 == 0:
            twist = np.concatenate([np.zeros(3), axis * rng.uniform(0.004, 0.008)])
        else:
            hinge = np.array([lo[0], lo[1], 1.45])
            twist = np.concatenate([axis, -np.cross(axis, hinge)]) * np.radians(
                rng.uniform(1.0, 2.0)
            )
        motions.append(lambda k, tw=twist: se3.exp(tw * max(0, k - ONSET)))
    labels = np.concatenate([np.full(len(p), i) for i, p in enumerate(pts)])
    return np.concatenate(pts), labels, motions


def _frame(k: int, local: np.ndarray, labels: np.ndarray, motions, rng) -> FeatureSet:
    pts = np.empty_like(local)
    for i, motion in enumerate(motions):
        m = labels == i
        pts[m] = se3.transform_points(motion(k), local[m])
    z = pts[:, 2]
    cov = np.zeros((len(z), 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = (0.3 * z / INTRINSICS.fx) ** 2
    cov[:, 2, 2] = (1.5e-3 * z**2) ** 2
    pts = pts + rng.standard_normal(pts.shape) * np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    ids = np.arange(len(pts), dtype=np.int64)
    none = np.zeros(0, np.int64)
    return FeatureSet(
        k, k / FPS, ids, INTRINSICS.project(pts), pts, cov, np.full(len(ids), k),
        np.zeros(len(ids), bool), ids if k == 0 else none, none,
    )


def bench(n_bodies: int, frames: int, n_points: int = 300, seed: int = 0) -> dict:
    """Time the level over a synthetic sequence.

    Returns:
        dict with the bodies found at the end, mean and 95th-percentile ms per frame over all
        frames and over the frames after every body was born.
    """
    local, labels, motions = _scene(n_bodies, n_points, seed)
    rng = np.random.default_rng(seed + 1)
    level = RigidBodyLevel(static_camera=True)
    times, counts = [], []
    for k in range(frames):
        fs = _frame(k, local, labels, motions, rng)
        t0 = time.perf_counter()
        bs = level.correct(fs, None)
        level.predict((k + 1) / FPS)
        times.append(1e3 * (time.perf_counter() - t0))
        counts.append(len(bs.bodies) - 1)
    times = np.array(times)
    full = np.flatnonzero(np.array(counts) >= n_bodies)
    tracking = times[full[0]:] if len(full) else times[-1:]
    return {
        "bodies": n_bodies,
        "found": counts[-1],
        "first_frame_all_born": int(full[0]) if len(full) else None,
        "ms_mean": float(times.mean()),
        "ms_p95": float(np.percentile(times, 95)),
        "ms_tracking_mean": float(tracking.mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=90)
    parser.add_argument("--bodies", type=int, nargs="+", default=[1, 3, 10])
    args = parser.parse_args()
    print("bodies found all_born_at ms/frame(mean) ms/frame(p95) ms/frame(tracking all)")
    for n in args.bodies:
        r = bench(n, args.frames)
        print(
            f"{r['bodies']:6d} {r['found']:5d} {str(r['first_frame_all_born']):>11s} "
            f"{r['ms_mean']:14.1f} {r['ms_p95']:13.1f} {r['ms_tracking_mean']:22.1f}"
        )


if __name__ == "__main__":
    main()
