"""The ``omip-py bench`` sub-command: accuracy and speed over the synthetic scene suite.

Every scene is rendered into a ROS1 bag first and read back, so frames/s include decoding. BLAS
and OpenCV are held to one thread (the command re-executes itself with ``OPENBLAS_NUM_THREADS=1``
when it is not set), as the speed figures of the project are one-core figures.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``omip-py bench``."""
    parser.add_argument("--scenes", nargs="+", metavar="SCENE",
                        help="scenes to run (default: all of omip-py synth --list)")
    parser.add_argument("--frames", type=int, default=300, help="frames per scene (default 300)")
    parser.add_argument("--width", type=int, default=640, help="image width (default 640)")
    parser.add_argument("--height", type=int, default=480, help="image height (default 480)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the renderings")
    parser.add_argument("--no-moving", action="store_true",
                        help="skip the moving-camera runs of drawer and door")
    parser.add_argument("--no-ablation", action="store_true",
                        help="skip the ablation of the predictions fed down")
    parser.add_argument("--keep", metavar="DIR",
                        help="render into DIR and keep the recordings (default: a temporary one)")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print its tables; returns the exit code."""
    if any(os.environ.get(v) != "1" for v in _THREAD_VARS):
        env = {**os.environ, **dict.fromkeys(_THREAD_VARS, "1")}
        os.execve(sys.executable, [sys.executable, "-m", "omip_py", *sys.argv[1:]], env)

    import cv2

    from omip_py.benchmark import evaluate_scene, format_reports, with_pipeline
    from omip_py.config import Config
    from omip_py.synth import list_scenes

    cv2.setNumThreads(1)
    scenes = args.scenes or list_scenes()
    cases = [(s, "static") for s in scenes]
    if not args.no_moving:
        cases += [(s, "moving") for s in ("drawer", "door") if s in scenes]
    tmp = None
    if args.keep:
        root = Path(args.keep)
        root.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="omip-bench-")
        root = Path(tmp.name)
    reports = []
    try:
        for scene, camera in cases:
            rec = _render(root, scene, camera, args)
            report = evaluate_scene(scene, config=Config(), recording=rec)
            reports.append(report)
            print(format_reports([report]), flush=True)
        passed = sum(r.passed for r in reports)
        print(f"\n{passed} of {len(reports)} scene runs meet the acceptance bar")

        first = _render(root, cases[0][0], cases[0][1], args)
        print("\n" + _ratio_table(first, args))

        if not args.no_ablation:
            rows = []
            for scene in [s for s in ("drawer", "door") if s in scenes]:
                rec = _render(root, scene, "static", args)
                for label, cfg in (
                    ("full", Config()),
                    ("no predictions down", with_pipeline(
                        Config(), use_joint_prediction=False, use_feature_prediction=False)),
                ):
                    rows.append((scene, label, evaluate_scene(scene, config=cfg, recording=rec)))
            print("\n" + _ablation_table(rows))
    finally:
        if tmp is not None:
            tmp.cleanup()
    return 0


def _render(root: Path, scene: str, camera: str, args: argparse.Namespace) -> Path:
    from omip_py.cli import main

    rec = root / f"{scene}-{camera}-{args.frames}-{args.width}x{args.height}-s{args.seed}.bag"
    if not rec.exists():
        code = main(["synth", scene, "--out", str(rec), "--frames", str(args.frames),
                     "--camera", camera, "--seed", str(args.seed), "--width", str(args.width),
                     "--height", str(args.height)])
        if code:
            raise SystemExit(code)
    return rec


def _ratio_table(rec: Path, args: argparse.Namespace) -> str:
    """The whole pipeline against bare OpenCV detection + LK on the same frames, one run."""
    import cv2
    import numpy as np

    from omip_py.io import open_recording
    from omip_py.pipeline import Tracker

    n = 0
    t_decode = t_bare = t_pipe = 0.0
    tracker = Tracker()
    prev = pts = None
    with open_recording(rec) as recording:
        it = iter(recording.frames())
        while True:
            t0 = time.perf_counter()
            frame = next(it, None)
            t1 = time.perf_counter()
            if frame is None:
                break
            grey = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)
            if prev is not None and pts is not None and len(pts):
                pts, status, _ = cv2.calcOpticalFlowPyrLK(prev, grey, pts, None)
                pts = pts[status.ravel() == 1].reshape(-1, 1, 2)
            missing = 300 - (0 if pts is None else len(pts))
            if missing > 0:
                new = cv2.goodFeaturesToTrack(grey, missing, 0.01, 7)
                if new is not None:
                    pts = new if pts is None or not len(pts) else np.vstack([pts, new])
            prev = grey
            t2 = time.perf_counter()
            tracker.step(frame)
            t3 = time.perf_counter()
            t_decode += t1 - t0
            t_bare += t2 - t1
            t_pipe += t3 - t2
            n += 1
    n = max(n, 1)
    return "\n".join([
        f"== speed on {rec.name} ({n} frames, one thread)",
        f"   decoding                     {1e3 * t_decode / n:7.1f} ms/frame",
        f"   bare OpenCV GFTT + LK (300)  {1e3 * t_bare / n:7.1f} ms/frame",
        f"   omip-py pipeline             {1e3 * t_pipe / n:7.1f} ms/frame",
        f"   pipeline / bare OpenCV       {t_pipe / max(t_bare, 1e-9):7.2f}",
        f"   whole process incl. decoding {n / (t_decode + t_pipe):7.1f} frames/s",
    ])


def _ablation_table(rows) -> str:
    out = ["== ablation: predictions fed down (joint -> body, body -> feature)",
           "   scene    run                   type ok  axis deg  pos mm  lost tracks  "
           "moving bodies"]
    for scene, label, r in rows:
        j = r.joints[0] if r.joints else None
        axis = f"{j.axis_err_deg:.2f}" if j and j.axis_err_deg is not None else "-"
        pos = f"{j.axis_pos_err_mm:.1f}" if j and j.axis_pos_err_mm is not None else "-"
        out.append(f"   {scene:8s} {label:21s} {str(bool(j and j.found)):7s}  {axis:>8s}  "
                   f"{pos:>6s}  {r.lost_tracks:11d}  {r.moving_bodies:13d}")
    return "\n".join(out)
