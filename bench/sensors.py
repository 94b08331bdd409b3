"""Recordings as sensors make them, against the same scene recorded the easy way: the joints of a
RealSense-layout bag with unaligned depth (a depth camera of its own, registered on reading)
against the registered bag, and of a distorted rendering (CameraInfo.D honoured, or ignored)
against the undistorted one.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/sensors.py [--scenes drawer door] \
        [--seeds 1 2] [--frames 90]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from omip_py.benchmark import with_pipeline
from omip_py.config import Config
from omip_py.io import write_recording
from omip_py.io.sensor_writer import write_two_camera_recording
from omip_py.pipeline import run
from omip_py.synth import SynthOptions, scene_truth
from omip_py.synth.sensor import render_distorted, render_two_cameras

LENS = ("plumb_bob", [-0.25, 0.08, 0.001, -0.001, 0.0])


def _angle(a: np.ndarray | None, b: np.ndarray | None) -> float | None:
    if a is None or b is None:
        return None
    return float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


def _joint(path: Path, config: Config) -> tuple[str | None, np.ndarray | None, float]:
    t0 = time.perf_counter()
    tree = run(path, config).tree_joints()
    wall = time.perf_counter() - t0
    return (tree[0].type, tree[0].axis, wall) if tree else (None, None, wall)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", nargs="+", default=["drawer", "door"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--frames", type=int, default=90)
    args = parser.parse_args(argv)
    config = with_pipeline(Config(), static_camera=True)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians([0.5, -1.0, 0.8])).as_matrix()
    T[:3, 3] = [-0.025, 0.002, 0.004]
    print("| scene | seed | recording | type | axis deg to truth | axis deg to baseline | run s |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for scene in args.scenes:
        for seed in args.seeds:
            options = SynthOptions(frames=args.frames, seed=seed)
            truth = scene_truth(scene, options).joints[0].axis
            with tempfile.TemporaryDirectory() as tmp:
                d = Path(tmp)
                pairs = list(render_two_cameras(scene, options, (640, 480), 390.0, T))
                write_recording(d / "registered.bag", [c for c, _, _ in pairs], "ros1")
                write_two_camera_recording(d / "realsense.bag", [c for c, _, _ in pairs],
                                           [x for _, x, _ in pairs], T)
                del pairs
                write_recording(d / "undistorted.bag",
                                [f for f, _ in render_distorted(scene, options, LENS[0],
                                                                [0.0] * 5)], "ros1")
                frames = [f for f, _ in render_distorted(scene, options, *LENS)]
                write_recording(d / "distorted.bag", frames, "ros1")
                write_recording(d / "distortion-ignored.bag",
                                [replace(f, intrinsics=f.intrinsics.pinhole()) for f in frames],
                                "ros1")
                del frames
                rows = {}
                for name in ("registered", "realsense", "undistorted", "distorted",
                             "distortion-ignored"):
                    rows[name] = _joint(d / f"{name}.bag", config)
                base = {"registered": "registered", "realsense": "registered",
                        "undistorted": "undistorted", "distorted": "undistorted",
                        "distortion-ignored": "undistorted"}
                for name, (jtype, axis, wall) in rows.items():
                    to_truth = _angle(axis, truth)
                    to_base = _angle(axis, rows[base[name]][1])
                    print(f"| {scene} | {seed} | {name} | {jtype} | "
                          f"{'-' if to_truth is None else f'{to_truth:.2f}'} | "
                          f"{'-' if to_base is None else f'{to_base:.2f}'} | {wall:.1f} |",
                          flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
