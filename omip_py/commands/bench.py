"""The ``omip-py bench`` sub-command: accuracy and speed over the synthetic scene suite, the
randomised suite (``--seeds N``) and scene folders with ground truth (``--external DIR``).

Every scene is rendered into a ROS1 bag first and read back, so frames/s include decoding (and
the batch refinement at the end). The recordings carry no TF: the headline rows estimate the
camera; for the moving-camera runs a separate row, labelled ``tf``, gives the pipeline the true
camera poses. BLAS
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
                        help="named scenes to run (default: all of omip-py synth --list)")
    parser.add_argument("--frames", type=int, default=300, help="frames per scene (default 300)")
    parser.add_argument("--width", type=int, default=640, help="image width (default 640)")
    parser.add_argument("--height", type=int, default=480, help="image height (default 480)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the named scenes' renderings")
    parser.add_argument("--appearance", choices=("classic", "even", "random"), default="classic",
                        help="look of the named scenes (see omip-py synth --appearance)")
    parser.add_argument("--seeds", type=int, default=0, metavar="N",
                        help="also run the randomised suite: the 'random' scene family over N "
                        "seeds (from --first-seed)")
    parser.add_argument("--first-seed", type=int, default=0, metavar="S",
                        help="first seed of the randomised suite (default 0)")
    parser.add_argument("--random-camera", choices=("static", "moving", "sweep"),
                        default="static", help="camera of the randomised suite (default static)")
    parser.add_argument("--declared-static", action="store_true",
                        help="add a row per static-camera named scene run with --static-camera "
                        "(the headline row estimates the camera)")
    parser.add_argument("--external", metavar="DIR",
                        help="also run every scene folder under DIR (gt.json, labels.npz and a "
                        "recording) and score it")
    parser.add_argument("--no-named", action="store_true",
                        help="skip the named scenes (run only --seeds / --external)")
    parser.add_argument("--no-moving", action="store_true",
                        help="skip the moving-camera runs of drawer and door")
    parser.add_argument("--no-tf", action="store_true",
                        help="skip the TF rows (moving camera given its true poses)")
    parser.add_argument("--no-ablation", action="store_true",
                        help="skip the ablation of the predictions fed down")
    parser.add_argument("--no-speed", action="store_true",
                        help="skip the speed table (pipeline against bare OpenCV)")
    parser.add_argument("--keep", metavar="DIR",
                        help="render into DIR and keep the recordings (default: a temporary one)")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print its tables; returns the exit code."""
    if any(os.environ.get(v) != "1" for v in _THREAD_VARS):
        env = {**os.environ, **dict.fromkeys(_THREAD_VARS, "1")}
        os.execve(sys.executable, [sys.executable, "-m", "omip_py", *sys.argv[1:]], env)

    import cv2

    from omip_py.errors import UsageError
    from omip_py.synth import list_scenes

    cv2.setNumThreads(1)
    if args.seeds < 0:
        raise UsageError(f"--seeds must be at least 0, got {args.seeds}")
    scenes = args.scenes or list_scenes()
    tmp = None
    if args.keep:
        root = Path(args.keep)
        root.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="omip-bench-")
        root = Path(tmp.name)
    try:
        if not args.no_named:
            _named_suite(root, scenes, args)
        if args.seeds:
            _random_suite(root, args)
        if args.external:
            _external_suite(root, args.external)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return 0


#: Scenes run with a moving camera too, and the moving-camera modes.
_MOVING_SCENES = ("drawer", "door")
_MOVING_MODES = ("moving", "sweep")


def _named_suite(root: Path, scenes: list[str], args: argparse.Namespace) -> None:
    """The named scenes with the camera estimated (the headline), the TF rows beside them."""
    from omip_py.benchmark import evaluate_scene, format_reports, with_pipeline
    from omip_py.config import Config

    cases = [(s, "static", False) for s in scenes]
    if args.declared_static:
        cases += [(s, "static", "declared") for s in scenes]
    if not args.no_moving:
        for mode in _MOVING_MODES:
            for s in (s for s in _MOVING_SCENES if s in scenes):
                cases.append((s, mode, False))
                if not args.no_tf:
                    cases.append((s, mode, True))
    reports = []
    for scene, camera, tf in cases:
        declared = tf == "declared"
        tf = tf is True
        config = with_pipeline(Config(), static_camera=True) if declared else Config()
        rec = _render(root, scene, camera, args, args.seed, tf=tf)
        report = evaluate_scene(scene, config=config, recording=rec, tf=tf)
        reports.append(report)
        print(format_reports([report]), flush=True)
    print("\n" + summary_table(reports, f"named scenes ({args.appearance} look, "
                                        f"seed {args.seed})"))
    if not args.no_speed:
        first = _render(root, cases[0][0], cases[0][1], args, args.seed)
        print("\n" + _ratio_table(first, args))
    if not args.no_ablation:
        rows = []
        for scene in [s for s in _MOVING_SCENES if s in scenes]:
            rec = _render(root, scene, "static", args, args.seed)
            for label, cfg in (
                ("full", Config()),
                ("no predictions down", with_pipeline(
                    Config(), use_joint_prediction=False, use_feature_prediction=False)),
            ):
                rows.append((scene, label, evaluate_scene(scene, config=cfg, recording=rec)))
        print("\n" + _ablation_table(rows))


def _random_suite(root: Path, args: argparse.Namespace) -> None:
    """The ``random`` scene family over seeds, static camera, the camera estimated."""
    from omip_py.benchmark import evaluate_scene, format_reports
    from omip_py.config import Config
    from omip_py.synth.scenes import get_scene

    reports = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        rec = _render(root, "random", args.random_camera, args, seed)
        report = evaluate_scene("random", config=Config(), recording=rec)
        report.scene = f"random ({get_scene('random', seed).description})"
        reports.append(report)
        print(format_reports([report]), flush=True)
    print("\n" + summary_table(reports, f"randomised suite, seeds {args.first_seed}-"
                                        f"{args.first_seed + args.seeds - 1}, camera "
                                        f"{args.random_camera}"))


def _external_suite(root: Path, directory: str) -> None:
    """Every scene folder under ``directory``: ``omip-py run`` on it, then its score."""
    from omip_py.cli import main
    from omip_py.external_scenes import find_scene_folders, format_external, load_scene, score_run

    reports = []
    for folder in find_scene_folders(directory):
        scene = load_scene(folder)
        out = root / "external" / scene.name
        code = main(["run", str(scene.recording), "--out", str(out)])
        if code:
            raise SystemExit(code)
        reports.append(score_run(scene, out))
        print(format_external(reports[-1:]), flush=True)
    print("\n" + format_external(reports))


def summary_table(reports, title: str) -> str:
    """One row per run: structure right, axis errors, latency, F, fps; and the suite's totals."""
    import numpy as np

    out = [f"== summary: {title}",
           "   scene                                           camera  source           structure  "
           "axis deg  online  pos mm  value err  latency  seg F   fps   bar"]
    axes = []
    right = 0
    for r in reports:
        ok = r.spurious == 0 and all(j.found for j in r.joints) and (
            bool(r.joints) or r.moving_bodies == 0)
        right += ok
        js = r.joints or [None]
        for j in js:
            if j is not None and j.axis_err_deg is not None:
                axes.append(j.axis_err_deg)
            out.append(
                f"   {r.scene[:47]:47s} {r.camera:7s} {r.camera_source:16s} "
                f"{'right' if ok else 'wrong':9s}  "
                f"{_f(j and j.axis_err_deg, 2):>8s}  {_f(j and j.axis_err_online_deg, 2):>6s}  "
                f"{_f(j and j.axis_pos_err_mm, 1):>6s}  {_f(j and j.value_err, 3):>9s}  "
                f"{_f(j and j.latency_frames, 0):>7s}  {_f(r.f_measure, 3):>5s}  "
                f"{r.fps:5.1f}  {'PASS' if r.passed else 'FAIL'}")
    n = max(len(reports), 1)
    median = f"{np.median(axes):.2f} deg" if axes else "-"
    out.append(f"   structure right in {right} of {len(reports)} runs ({100 * right / n:.0f} %), "
               f"axis error median {median} over the {len(axes)} joints found with an axis; "
               f"{sum(r.passed for r in reports)} of {len(reports)} meet the bar")
    return "\n".join(out)


def _f(v, digits: int) -> str:
    if v is None or v is False:
        return "-"
    return f"{v:.{digits}f}" if digits else str(int(v))


def _render(root: Path, scene: str, camera: str, args: argparse.Namespace, seed: int,
            tf: bool = False) -> Path:
    from omip_py.cli import main

    look = "" if scene == "random" or args.appearance == "classic" else f"-{args.appearance}"
    rec = root / (f"{scene}-{camera}{look}-{args.frames}-{args.width}x{args.height}-s{seed}"
                  f"{'-tf' if tf else ''}.bag")
    if not rec.exists():
        extra = ["--tf"] if tf else []
        if scene != "random":
            extra += ["--appearance", args.appearance]
        code = main(["synth", scene, "--out", str(rec), "--frames", str(args.frames),
                     "--camera", camera, "--seed", str(seed), "--width", str(args.width),
                     "--height", str(args.height), *extra])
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
