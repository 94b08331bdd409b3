"""The ``omip-py live`` sub-command: ``run`` on a live RGB-D camera until Ctrl-C."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``omip-py live``."""
    from omip_py.commands.run import add_run_options

    parser.add_argument("--device", metavar="ID",
                        help="serial number of the RealSense camera (default: the first found)")
    parser.add_argument("--out", metavar="DIR",
                        help="output folder (default ./omip_out/live-<date>-<time>/)")
    add_run_options(parser)
    parser.add_argument("--quiet", action="store_true",
                        help="no progress and no summary; errors only")


def run(args: argparse.Namespace) -> int:
    """Track the camera until Ctrl-C, then write the outputs; returns the exit code.

    Raises:
        InputError: no camera or no library to reach one (exit code 2; names what is missing).
        UsageError: an option that a live camera cannot honour (``--start``).
    """
    from omip_py.commands.run import Progress, config_from_args, summary
    from omip_py.errors import UsageError
    from omip_py.io.live import open_sensor
    from omip_py.live import run_live

    if args.start is not None:
        raise UsageError("--start skips the beginning of a recording; a live camera has none")
    config = config_from_args(args)
    sensor = open_sensor(args.device)
    out = Path(args.out) if args.out else Path("omip_out") / time.strftime("live-%Y%m%d-%H%M%S")
    progress = None if args.quiet else Progress(sys.stderr)
    if progress:
        progress.message(f"omip-py: tracking {sensor.name}; Ctrl-C stops")
    result = run_live(sensor, config, out_dir=out, plots=not args.no_plots, video=args.video,
                      max_frames=args.max_frames, duration=args.duration,
                      on_frame=progress.frame if progress else None)
    if progress:
        progress.done()
    if not args.quiet:
        print(summary(result))
        print(f"\nresults in {out}/")
    return 0
