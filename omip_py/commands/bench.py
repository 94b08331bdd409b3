"""The `omip-py bench` sub-command."""

from __future__ import annotations

import argparse

from omip_py.errors import UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the sub-command's arguments."""
    parser.add_argument("args", nargs="*")


def run(args: argparse.Namespace) -> int:
    """Run the sub-command; returns the exit code."""
    raise UsageError("'omip-py bench' is not available in this build yet")
