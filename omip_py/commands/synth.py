"""The `omip-py synth` sub-command: render a synthetic articulated scene with its ground truth."""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

from omip_py.errors import UsageError

_FORMATS = ("ros1", "mcap", "sqlite3", "tum")
_BY_SUFFIX = {".bag": "ros1"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the sub-command's arguments."""
    parser.add_argument("scene", nargs="?", help="the scene to render (see --list)")
    parser.add_argument("--list", action="store_true", help="list the scenes and exit")
    parser.add_argument("--out", help="the recording to write: a .bag file (ros1) or a folder "
                        "(mcap, sqlite3, tum); the ground truth goes to OUT.truth/")
    parser.add_argument("--format", choices=_FORMATS,
                        help="recording format (default: ros1 for a .bag path, else required)")
    parser.add_argument("--frames", type=int, default=300, help="number of frames (default 300)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random choice")
    parser.add_argument("--camera", choices=("static", "moving", "sweep"), default="static",
                        help="a static camera, one drifting a few cm and degrees (moving), or "
                        "one moved 15 cm and turned 10 degrees over the recording (sweep)")
    parser.add_argument("--noise", choices=("kinect", "none"), default="kinect",
                        help="structured-light depth and colour noise, or exact images")
    parser.add_argument("--width", type=int, default=640, help="image width (default 640)")
    parser.add_argument("--height", type=int, default=480, help="image height (default 480)")
    parser.add_argument("--focal", type=float, default=None,
                        help="focal length in pixels (default 525 * width / 640)")
    parser.add_argument("--hand", action="store_true",
                        help="add an occluding hand that reaches for the moving part's handle")
    parser.add_argument("--drop-frames", type=float, default=0.0, metavar="FRACTION",
                        help="fraction of the 30 Hz slots dropped (default 0)")
    parser.add_argument("--compressed", action="store_true",
                        help="bags: JPEG colour and compressedDepth PNG topics (much smaller)")
    parser.add_argument("--label-every", type=int, default=10, metavar="N",
                        help="store a label image every N frames, and the last (default 10)")
    parser.add_argument("--appearance", choices=("classic", "even", "random"), default=None,
                        help="the surfaces' look: classic (the named scenes' own: moving parts "
                        "wear a coarser, stronger pattern), even (one pattern for every part), "
                        "random (per surface a random texture kind, scale and contrast, and "
                        "random sampling, blur, lighting and exposure drift)")
    parser.add_argument("--randomise", action="store_true",
                        help="the same as --appearance random")
    parser.add_argument("--motion-blur", type=float, default=0.0, metavar="SHARE",
                        help="motion blur: the share of the frame interval the shutter stays "
                        "open (0 to 1; default 0, none)")
    parser.add_argument("--tf", action="store_true",
                        help="write the true camera pose on /tf (TUM: groundtruth.txt); without "
                        "it a recording carries no camera motion and a run estimates it")
    parser.add_argument("--force", action="store_true",
                        help="replace OUT and OUT.truth if they exist")


def run(args: argparse.Namespace) -> int:
    """Render the scene into a recording plus ground truth; returns the exit code.

    Raises:
        UsageError: a bad option, an unknown scene, or an existing output without --force.
    """
    from omip_py.synth.scenes import RANDOM_KINDS, get_scene, list_scenes, scene_families

    if args.list:
        for name in list_scenes():
            print(f"{name:8s}  {get_scene(name).description}")
        for name in scene_families():
            print(f"{name:8s}  a family: per --seed, one moving part of a random kind "
                  f"({', '.join(RANDOM_KINDS)}), size, distance and look")
        return 0
    if not args.scene:
        raise UsageError("name a scene to render (omip-py synth --list shows them)")
    if not args.out:
        raise UsageError("--out PATH is required: the recording to write")
    scene = get_scene(args.scene, args.seed)
    out = Path(args.out)
    fmt = args.format or _BY_SUFFIX.get(out.suffix)
    if fmt is None:
        raise UsageError(f"cannot tell the format of {out} from its name; pass --format "
                         f"({', '.join(_FORMATS)})")
    if fmt == "ros1" and out.suffix != ".bag":
        raise UsageError(f"a ros1 recording is a .bag file; {out} does not end in .bag")
    if args.label_every < 1:
        raise UsageError(f"--label-every must be at least 1, got {args.label_every}")
    options = _options(args)
    _make_room(out, args.force)
    n, seconds = _write(scene, options, out, fmt, args.compressed, args.label_every, args.tf)
    print(f"wrote {out} ({fmt}, {n} frames, {args.width}x{args.height}, "
          f"{_size(out) / 1e6:.1f} MB) and its ground truth {out}.truth/ "
          f"in {seconds:.1f} s", file=sys.stderr)
    return 0


def _options(args: argparse.Namespace):
    from omip_py.synth.options import SynthOptions

    focal = args.focal if args.focal is not None else 525.0 * args.width / 640.0
    return SynthOptions(
        frames=args.frames, seed=args.seed, width=args.width, height=args.height,
        fx=focal, fy=focal, camera=args.camera, noise=args.noise, hand=args.hand,
        drop_frames=args.drop_frames, appearance=_appearance(args),
        motion_blur=getattr(args, "motion_blur", 0.0),
    )


def _appearance(args: argparse.Namespace) -> str:
    appearance = getattr(args, "appearance", None)
    if getattr(args, "randomise", False):
        if appearance not in (None, "random"):
            raise UsageError(f"--randomise and --appearance {appearance} contradict each other")
        return "random"
    return appearance or "classic"


def _make_room(out: Path, force: bool) -> None:
    from omip_py.synth.truth import truth_dir

    targets = [p for p in (out, truth_dir(out)) if p.exists()]
    if targets and not force:
        raise UsageError(f"{targets[0]} exists already; remove it or pass --force")
    for p in targets:
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()
    if not out.parent.exists():
        raise UsageError(f"the folder {out.parent} of --out does not exist")


def _write(scene, options, out: Path, fmt: str, compressed: bool, every: int, tf: bool = False
           ) -> tuple[int, float]:
    """Render and write the recording, the label images and truth.json; (frames, seconds)."""
    from omip_py.io import write_recording
    from omip_py.synth.render import Renderer
    from omip_py.synth.truth import truth_dir, write_labels, write_truth

    renderer = Renderer(scene, options, tf=tf)
    n = renderer.n_frames
    tdir = truth_dir(out)
    label_frames: list[int] = []
    t0 = time.perf_counter()

    def frames():
        for frame, ft in renderer:
            k = frame.index
            if k % every == 0 or k == n - 1:
                write_labels(tdir, k, ft.labels)
                label_frames.append(k)
            if k % 50 == 0 and k:
                print(f"  rendered {k}/{n} frames", file=sys.stderr)
            yield frame

    try:
        write_recording(out, frames(), fmt, compressed=compressed, tf=tf)
        truth = renderer.truth()
        write_truth(out, replace(truth, label_frames=tuple(label_frames)))
    except BaseException:
        for p in (out, tdir):
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            elif p.exists():
                p.unlink()
        raise
    return n, time.perf_counter() - t0


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
