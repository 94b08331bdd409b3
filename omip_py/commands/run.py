"""The ``omip-py run`` sub-command: the main job, with progress, summary and output folder."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from omip_py.config import Config
    from omip_py.pipeline import FrameEstimate, Result


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``omip-py run``."""
    from omip_py.io import add_input_arguments

    add_input_arguments(parser, optional=True)
    parser.add_argument("--out", metavar="DIR",
                        help="output folder (default ./omip_out/<input name>/)")
    parser.add_argument("--print-config", action="store_true",
                        help="print every setting with its default and meaning as TOML, and exit")
    add_run_options(parser)
    parser.add_argument("--quiet", action="store_true",
                        help="no progress and no summary; errors only")


def add_run_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """Register the options that shape a run (``omip-py run`` and each task of ``batch``)."""
    parser.add_argument("--config", metavar="FILE.toml",
                        help="settings file (see omip-py run --print-config)")
    parser.add_argument("--static-camera", action="store_true",
                        help="the camera does not move: skip the camera-motion estimate")
    parser.add_argument("--no-tf", action="store_true",
                        help="ignore the recording's camera poses (TF) and estimate the camera's "
                             "motion from the static scene")
    parser.add_argument("--start", type=float, metavar="S",
                        help="skip the first S seconds of the recording")
    parser.add_argument("--duration", type=float, metavar="S", help="process S seconds only")
    parser.add_argument("--max-frames", type=int, metavar="N", help="process N frames at most")
    parser.add_argument("--no-refine", action="store_true",
                        help="report the online estimates, without batch refinement")
    parser.add_argument("--no-plots", action="store_true",
                        help="do not write overlay.png and joints.png")
    parser.add_argument("--video", action="store_true",
                        help="also write overlay.mp4: every frame with its features coloured by "
                             "body, the joint axes and values, and the tree in a corner")


def config_from_args(args: argparse.Namespace) -> Config:
    """The configuration that the run options of ``add_run_options`` ask for.

    Raises:
        ConfigError: the settings file is missing or invalid.
        UsageError: ``--max-frames`` or ``--duration`` is not positive.
    """
    from omip_py.config import Config, load_config
    from omip_py.errors import UsageError

    if args.max_frames is not None and args.max_frames <= 0:
        raise UsageError("--max-frames must be a positive number of frames")
    if args.duration is not None and args.duration <= 0:
        raise UsageError("--duration must be a positive number of seconds")
    config = load_config(args.config) if args.config else Config()
    if args.static_camera:
        config = dataclasses.replace(
            config, pipeline=dataclasses.replace(config.pipeline, static_camera=True)
        )
    if args.no_tf:
        config = dataclasses.replace(
            config, pipeline=dataclasses.replace(config.pipeline, use_tf=False)
        )
    if args.no_refine:
        config = dataclasses.replace(
            config, joints=dataclasses.replace(config.joints, refine=False)
        )
    return config


def run(args: argparse.Namespace) -> int:
    """Run the pipeline on the input and write the output folder; returns the exit code."""
    from omip_py.config import config_toml
    from omip_py.io import parse_intrinsics
    from omip_py.pipeline import run as run_pipeline
    from omip_py.pipeline import sample_path

    config = config_from_args(args)
    if args.print_config:
        sys.stdout.write(config_toml(config))
        return 0

    input_path = Path(args.input) if args.input else sample_path()
    out = Path(args.out) if args.out else Path("omip_out") / _input_name(input_path)
    progress = None if args.quiet else Progress(sys.stderr)
    if progress:
        progress.message(f"omip-py: reading {input_path}")
    try:
        result = run_pipeline(
            input_path, config, out_dir=out, plots=not args.no_plots, video=args.video,
            start=args.start, duration=args.duration, max_frames=args.max_frames,
            on_frame=progress.frame if progress else None,
            rgb_topic=args.rgb_topic, depth_topic=args.depth_topic, info_topic=args.info_topic,
            intrinsics=parse_intrinsics(args.intrinsics),
        )
    except KeyboardInterrupt:
        if progress:
            progress.done()
        print(f"omip-py run: interrupted; partial results (marked incomplete) in {out}/",
              file=sys.stderr)
        return 130
    if progress:
        progress.done()
        for w in result.warnings:
            print(f"warning: {w}", file=sys.stderr)
    if not args.quiet:
        print(summary(result))
        print(f"\nresults in {out}/")
    return 0


def _input_name(path: Path) -> str:
    name = path.name.rstrip("/") or path.resolve().name
    for suffix in (".bag", ".mcap", ".db3"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return name or "input"


class StatusLine:
    """One line rewritten in place on a terminal; a plain log line each time otherwise."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.tty = stream.isatty()

    def show(self, line: str, width: int) -> None:
        """Show ``line`` (cut and padded to ``width`` on a terminal)."""
        if self.tty:
            self.stream.write("\r" + line[:width].ljust(width))
            self.stream.flush()
        else:
            print(line, file=self.stream)

    def done(self) -> None:
        """End the line."""
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


class Progress(StatusLine):
    """A one-line progress display on a terminal; plain log lines every second otherwise."""

    def __init__(self, stream: TextIO) -> None:
        super().__init__(stream)
        self.t0 = time.perf_counter()
        self.n = 0
        self.last_print = 0.0

    def message(self, text: str) -> None:
        print(text, file=self.stream)

    def frame(self, est: FrameEstimate) -> None:
        self.n += 1
        now = time.perf_counter()
        if now - self.last_print < (0.2 if self.tty else 2.0):
            return
        self.last_print = now
        fps = self.n / max(now - self.t0, 1e-9)
        tree = [j for j in est.joints.joints if j.in_tree]
        joints = ", ".join(
            f"{j.parent}-{j.child} {j.type} {j.probabilities.get(j.type, 0):.2f}" for j in tree
        ) or "none yet"
        line = (f"frame {est.frame_index:5d}  {fps:5.1f} fps  bodies {len(est.bodies.bodies)}"
                f"  joints: {joints}")
        self.show(line, 160)


def summary(result: Result) -> str:
    """The table printed at the end of a run: bodies, then joints."""
    lines = [
        f"{result.frames_processed} frames, {result.timing.get('fps') or 0:.1f} frames/s"
        + ("" if result.complete else "  (INCOMPLETE)"),
        "",
        "bodies:   id  features  first frame",
    ]
    for b in result.bodies:
        lines.append(f"          {b.id:2d}  {len(b.feature_ids):8d}  {b.first_frame:11d}"
                     + ("  static" if b.static else "")
                     + ("" if b.in_view else f"  out of view since frame {b.last_seen + 1}"))
    lines.append("")
    lines.append("joints:   pair   type          prob   axis                      value    tree")
    if not result.joints:
        lines.append("          (none: no moving body was found)")
    for j in result.joints:
        axis = "-" if j.axis is None else "[" + ", ".join(f"{a:+.3f}" for a in j.axis) + "]"
        unit = "rad" if j.type == "revolute" else "m"
        value = f"{j.value:.3f} {unit}" if j.type in ("revolute", "prismatic") else "-"
        lines.append(
            f"          {j.parent}-{j.child:<4d} {j.type:12s}  {j.probabilities.get(j.type, 0):.2f}"
            f"   {axis:24s}  {value:9s} {'yes' if j.in_tree else ''}"
        )
    return "\n".join(lines)
