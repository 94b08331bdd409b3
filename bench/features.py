"""Speed of level 1 against bare Shi-Tomasi + pyramidal LK on the same 640x480 frames.

For each feature count, runs side by side on every frame (interleaved, so both see the same
machine load):

- ``tracker``: ``FeatureTracker.correct`` (masks, LK with the predicted initial flow, the
  forward-backward check, the off-prediction re-track, robust depth, covariances, density policy
  and top-up detection), fed static predictions (every feature predicted where it was), so that
  moving parts go through the re-track;
- ``bare``: ``cv2.calcOpticalFlowPyrLK`` of the previous frame's corners into the frame, then
  ``cv2.goodFeaturesToTrack`` for a fresh set, same window, pyramid and detector settings.

Both include the RGB-to-grey conversion. Prints ms per frame (mean and median) and the ratio.

Usage:
    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/features.py [--frames 60] [--source planes]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Iterator  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from omip_py.config import FeaturesConfig  # noqa: E402
from omip_py.estimator import FeaturePrediction, Frame  # noqa: E402
from omip_py.levels.features import FeatureTracker  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def plane_frames(n: int) -> Iterator[Frame]:
    """Textured planes (tests/test_features_planes.py): a rectangle sliding over a wall."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_features_planes import Planes

    planes = Planes(
        fg_shift=lambda k: (3.0 * k, 1.0 * k), bg_shift=lambda k: (0.3 * k, 0.0), noise=3.0
    )
    for k in range(n):
        yield planes.frame(k)


def scene_frames(name: str, n: int) -> Iterator[Frame]:
    """Frames of a synthetic scene rendered by omip_py.synth."""
    from omip_py.synth import SynthOptions, render_scene

    for k, (frame, _truth) in enumerate(render_scene(name, SynthOptions())):
        if k >= n:
            break
        yield frame


class Bare:
    """Bare GFTT + LK: track the last corners, then detect a fresh set."""

    def __init__(self, config: FeaturesConfig) -> None:
        self.c = config
        self.grey: np.ndarray | None = None
        self.points: np.ndarray | None = None

    def step(self, frame: Frame) -> int:
        c = self.c
        grey = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)
        tracked = 0
        if self.grey is not None and self.points is not None and len(self.points):
            _, status, _ = cv2.calcOpticalFlowPyrLK(
                self.grey,
                grey,
                self.points,
                None,
                winSize=(c.lk_window_px, c.lk_window_px),
                maxLevel=c.lk_pyramid_levels,
            )
            tracked = int(status.sum())
        self.points = cv2.goodFeaturesToTrack(
            grey, c.max_features, c.quality_level, c.min_distance_px, blockSize=c.block_size
        )
        self.grey = grey
        return tracked


def run(frames: list[Frame], config: FeaturesConfig) -> dict[str, float]:
    tracker, bare = FeatureTracker(config), Bare(config)
    t_ours, t_bare, alive, off = [], [], [], []
    prediction = None
    for frame in frames:
        t0 = time.perf_counter()
        fs = tracker.correct(frame, prediction)
        t1 = time.perf_counter()
        bare.step(frame)
        t2 = time.perf_counter()
        t_ours.append(t1 - t0)
        t_bare.append(t2 - t1)
        alive.append(len(fs))
        off.append(int(fs.off_prediction.sum()))
        cov = np.repeat((1e-6 * np.eye(3))[None], len(fs), axis=0)
        prediction = FeaturePrediction(fs.ids, fs.points, cov)
    # The first frame (detection only) and the warm-up are not representative.
    ours, base = np.array(t_ours[2:]) * 1e3, np.array(t_bare[2:]) * 1e3
    return {
        "ours_mean": ours.mean(),
        "ours_median": float(np.median(ours)),
        "bare_mean": base.mean(),
        "bare_median": float(np.median(base)),
        "ratio": ours.mean() / base.mean(),
        "alive": float(np.mean(alive)),
        "off": float(np.mean(off)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--source", default="planes", help="'planes' or a synthetic scene name")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    if args.source == "planes":
        frames = list(plane_frames(args.frames))
    else:
        frames = list(scene_frames(args.source, args.frames))
    h, w = frames[0].depth.shape
    print(f"source {args.source}: {len(frames)} frames {w}x{h}, cv2 threads 1")
    print(
        f"{'features':>8} {'tracker ms (mean/med)':>22} {'bare ms (mean/med)':>20} "
        f"{'ratio':>6} {'alive':>6} {'off-pred':>8}"
    )
    for n, min_distance in ((300, 8.0), (2000, 5.0)):
        r = run(frames, FeaturesConfig(max_features=n, min_distance_px=min_distance))
        print(
            f"{n:>8} {r['ours_mean']:>12.2f} / {r['ours_median']:<7.2f} "
            f"{r['bare_mean']:>10.2f} / {r['bare_median']:<7.2f} {r['ratio']:>6.2f} "
            f"{r['alive']:>6.0f} {r['off']:>8.1f}"
        )


if __name__ == "__main__":
    main()
