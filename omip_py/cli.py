"""The omip-py command: dispatches to the sub-commands in omip_py.commands."""

from __future__ import annotations

import argparse
import importlib
import sys

from omip_py.errors import OmipError

__all__ = ["main"]

# name -> (module under omip_py.commands, one-line help)
COMMANDS = {
    "run": ("run", "estimate bodies, joints and the kinematic tree from an RGB-D recording"),
    "joints": ("joints", "joint type and axis from a pose track of one part"),
    "synth": ("synth", "render a synthetic articulated scene with ground truth"),
    "info": ("info", "topics, types, counts and rate of a recording"),
    "bench": ("bench", "accuracy and speed benchmark over the synthetic scenes"),
    "batch": ("batch", "run over many recordings on a Dask cluster, with a summary"),
    "live": ("live", "run on a live RGB-D camera (Intel RealSense) until Ctrl-C"),
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered."""
    from omip_py import __version__

    parser = argparse.ArgumentParser(
        prog="omip-py",
        description="Online estimation of articulated motion from RGB-D recordings.",
    )
    parser.add_argument("--version", action="version", version=f"omip-py {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        mod = importlib.import_module(f"omip_py.commands.{module}")
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except OmipError as err:
        print(f"omip-py {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print(f"omip-py {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
