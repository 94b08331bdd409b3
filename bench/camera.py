"""The moving-camera scenes with the camera's motion estimated (the renderer's true poses, TF,
ignored), against the acceptance bar; and the camera pose error at the last frame.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/camera.py [--scenes drawer door] \
        [--seeds 0 1 2] [--frames 300]
"""

from __future__ import annotations

import argparse

import numpy as np

from omip_py.benchmark import evaluate_run, with_pipeline
from omip_py.config import Config
from omip_py.models import se3
from omip_py.pipeline import Tracker
from omip_py.synth import SynthOptions, render_scene, scene_truth


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", nargs="+", default=["drawer", "door"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args(argv)
    print("| scene | seed | type | axis deg (online) | pos mm | value err | latency | "
          "camera err mm / deg | bar |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    config = with_pipeline(Config(), use_tf=False)
    for seed in args.seeds:
        for scene in args.scenes:
            opts = SynthOptions(frames=args.frames, seed=seed, camera="moving")
            tracker = Tracker(config)
            estimates, labels, T_true = [], None, np.eye(4)
            for frame, ft in render_scene(scene, opts, tf=True):
                estimates.append(tracker.step(frame))
                labels = ft.labels
                assert frame.T_world_camera is not None
                T_true = frame.T_world_camera
            assert labels is not None
            result = tracker.finish()
            report = evaluate_run(scene_truth(scene, opts), estimates, result, labels, 0.0)
            dt, dr = se3.pose_error(result.camera_pose, T_true)
            for j in report.joints:
                value = "-" if j.value_err is None else (
                    f"{1e3 * j.value_err:.1f} mm" if j.true_type == "prismatic"
                    else f"{np.degrees(j.value_err):.2f} deg")
                axis = "-" if j.axis_err_deg is None else f"{j.axis_err_deg:.2f}"
                online = "-" if j.axis_err_online_deg is None else f"{j.axis_err_online_deg:.2f}"
                pos = "-" if j.axis_pos_err_mm is None else f"{j.axis_pos_err_mm:.1f}"
                lat = "-" if j.latency_frames is None else str(j.latency_frames)
                print(f"| {scene} | {seed} | {j.est_type} | {axis} ({online}) | {pos} | {value} | "
                      f"{lat} | {1e3 * dt:.1f} / {np.degrees(dr):.2f} | "
                      f"{'pass' if report.passed else 'FAIL'} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
