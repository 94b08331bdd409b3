"""The ``omip-py batch`` sub-command: ``run`` over many recordings on a Dask cluster."""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import TYPE_CHECKING, TextIO

from omip_py.commands.run import StatusLine, add_run_options, config_from_args
from omip_py.errors import UsageError

if TYPE_CHECKING:
    from omip_py.batch import BatchProgress, BatchResult


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``omip-py batch``."""
    parser.add_argument(
        "inputs", metavar="INPUT", nargs="+",
        help="recordings, folders searched for recordings, or .txt files listing them",
    )
    parser.add_argument("--out", metavar="DIR", required=True,
                        help="the batch folder: DIR/<name>/ per recording, DIR/summary.csv "
                        "and DIR/summary.json")
    parser.add_argument("--glob", metavar="PATTERN",
                        help="in folders, only the recordings whose name or relative path "
                        "matches (e.g. '*drawer*', 'kitchen/*.bag')")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="processes of the local cluster, one thread each (default: the "
                        "cores)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on the existing Dask cluster of this scheduler "
                        "(tcp://host:8786); its workers must see the inputs and DIR under the "
                        "same paths")
    parser.add_argument("--resume", action="store_true",
                        help="skip the recordings an earlier batch into DIR finished with the "
                        "same settings")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress and no summary; errors only")
    run = parser.add_argument_group("run options", "as for omip-py run, applied to every "
                                    "recording")
    add_run_options(run)
    run.add_argument("--rgb-topic", metavar="TOPIC", help="colour image topic")
    run.add_argument("--depth-topic", metavar="TOPIC", help="depth image topic")
    run.add_argument("--info-topic", metavar="TOPIC",
                     help="CameraInfo topic of the colour camera")
    run.add_argument("--intrinsics", metavar="FX,FY,CX,CY",
                     help="camera intrinsics in pixels, for recordings without CameraInfo")


def run(args: argparse.Namespace) -> int:
    """Run every recording and write the batch folder; returns the exit code (0, 1 or 130).

    Raises:
        UsageError: bad option values.
        BatchError: Dask is missing, the scheduler is unreachable, or no recording was found.
    """
    from omip_py.batch import RunOptions, connect, run_batch
    from omip_py.io import parse_intrinsics

    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be at least 1")
    if args.workers is not None and args.scheduler:
        raise UsageError("--workers sizes a local cluster; an existing cluster (--scheduler) "
                         "has its own workers")
    config = config_from_args(args)
    options = RunOptions(
        plots=not args.no_plots, video=args.video, start=args.start, duration=args.duration,
        max_frames=args.max_frames, rgb_topic=args.rgb_topic, depth_topic=args.depth_topic,
        info_topic=args.info_topic, intrinsics=parse_intrinsics(args.intrinsics),
    )
    inputs, out = list(args.inputs), args.out
    client = None
    if args.scheduler:
        # the workers of a remote cluster do not share this shell's folder
        inputs, out = [os.path.abspath(p) for p in inputs], os.path.abspath(out)
        client = connect(args.scheduler)
    progress = None if args.quiet else ProgressLine(sys.stderr)
    try:
        result = run_batch(inputs, out, config, client, options=options, workers=args.workers,
                           resume=args.resume, glob=args.glob,
                           on_progress=progress.update if progress else None)
    except KeyboardInterrupt:
        if progress:
            progress.done()
        print(f"omip-py batch: interrupted; the finished results and the summary are in {out}/"
              " (--resume goes on from there)", file=sys.stderr)
        return 130
    finally:
        if client is not None:
            client.close()
    if progress:
        progress.done()
    if not args.quiet:
        print(report(result))
    return result.exit_code


class ProgressLine(StatusLine):
    """The batch's progress on one terminal line; a log line per finished recording otherwise."""

    def __init__(self, stream: TextIO) -> None:
        super().__init__(stream)
        self.last = ""

    def update(self, p: BatchProgress) -> None:
        """Show a progress report."""
        line = (f"batch: {p.finished}/{p.total} done" + (f" ({p.skipped} skipped)"
                if p.skipped else "") + f", {p.failed} failed, {p.running} running, "
                f"{p.per_minute:.1f} recordings/min")
        if line == self.last:
            return
        self.last = line
        self.show(line, max(100, len(line)))


def report(result: BatchResult) -> str:
    """The lines printed at the end of a batch: the failures, the counts, where the summary is."""
    lines = []
    for row in result.rows:
        if row["status"] == "failed":
            lines.append(f"failed (exit {row['exit_code']}): {row['input']}: {row['message']}")
    counts = {s: sum(r["status"] == s for r in result.rows) for s in ("ok", "failed", "skipped")}
    if lines:
        lines.append("")
    lines.append(f"{len(result.rows)} recordings: {counts['ok']} ok, {counts['failed']} failed, "
                 f"{counts['skipped']} skipped, in {_duration(result.wall_s)}")
    lines.append(f"summary in {result.out_dir / 'summary.csv'} and "
                 f"{result.out_dir / 'summary.json'}")
    return "\n".join(lines)


def _duration(seconds: float) -> str:
    return time.strftime("%H:%M:%S", time.gmtime(seconds)) if seconds >= 60 else \
        f"{seconds:.1f} s"
