"""Where a scene's moving parts lose their features: per frame, each part's pixels (all, and
trackable by level 1), its features by owner (static body, free, moving bodies) and the
moving bodies' sizes, traced against the renderer's ground truth.

The benchmark matches a body to a part by its features at the last frame, or, for a body with
none then (a door that ends edge-on, kept in the model out of view), by the features it held
before; this trace tells a part followed until it was lost from a part that was in view and not
founded.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/part_trace.py --seed 7 [--scene random] \
        [--frames 300] [--every 5]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    from omip_py.config import Config
    from omip_py.levels.features_depth import trackable_mask
    from omip_py.models import se3
    from omip_py.pipeline import Tracker
    from omip_py.synth import SynthOptions, render_scene, scene_truth
    from omip_py.synth.scenes import get_scene

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="random")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--every", type=int, default=5)
    args = parser.parse_args(argv)
    options = SynthOptions(frames=args.frames, seed=args.seed)
    truth = scene_truth(args.scene, options)
    config = Config()
    if args.scene == "random":
        print(get_scene("random", args.seed).description)
    parts = [j.child for j in truth.joints]
    tracker = Tracker(config)
    print("frame  part  angle  px  trackable  features  static  free  in bodies  | bodies")
    for frame, ft in render_scene(args.scene, options):
        est = tracker.step(frame)
        k = est.frame_index
        if k % args.every and k != args.frames - 1:
            continue
        f = est.features
        h, w = ft.labels.shape
        u = np.clip(np.round(f.pixels[:, 0]).astype(int), 0, w - 1)
        v = np.clip(np.round(f.pixels[:, 1]).astype(int), 0, h - 1)
        label = ft.labels[v, u]
        owner = np.array([est.bodies.feature_body.get(int(i), -1) for i in f.ids], int)
        trackable = trackable_mask(frame.depth, config.features) > 0
        sizes = {b.id: len(b.feature_ids) for b in est.bodies.bodies if not b.static}
        for p in parts:
            on = label == p
            angle = np.degrees(se3.rotation_angle(truth.T_c0_part[p, k]))
            print(f"{k:5d}  {p:4d}  {angle:5.1f}  {int((ft.labels == p).sum()):6d}  "
                  f"{int(((ft.labels == p) & trackable).sum()):9d}  {int(on.sum()):8d}  "
                  f"{int((on & (owner == 0)).sum()):6d}  {int((on & (owner < 0)).sum()):4d}  "
                  f"{int((on & (owner > 0)).sum()):9d}  | {sizes}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
