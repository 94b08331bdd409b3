"""The `omip-py info` sub-command: what a recording holds and which topics `run` would read."""

from __future__ import annotations

import argparse
import json
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the sub-command's arguments."""
    from omip_py.io.args import add_input_arguments

    add_input_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print the description as JSON")


def run(args: argparse.Namespace) -> int:
    """Print the recording's topics, types, counts, rates, resolution and chosen topics.

    Returns:
        0; bad input raises ``InputError`` (exit code 2).
    """
    from omip_py.io.args import open_from_args

    with open_from_args(args) as rec:
        desc = rec.describe()
    print(json.dumps(desc, indent=2) if args.json else format_description(desc))
    return 0


def format_description(desc: dict[str, Any]) -> str:
    """The description of ``Recording.describe`` as a readable text table."""
    lines = [
        f"input:      {desc['input']} ({desc['format']})",
        f"duration:   {desc['duration_s']:.3f} s"
        + ("" if desc["complete"] else "  (truncated: only the readable part is counted)"),
    ]
    if "frames" in desc:
        lines.append(f"frames:     {desc['frames']}")
    w, h = desc["resolution"]
    intr = desc["intrinsics"]
    lines.append(f"resolution: {w}x{h}")
    lines.append(f"intrinsics: fx={intr['fx']:.2f} fy={intr['fy']:.2f} cx={intr['cx']:.2f} "
                 f"cy={intr['cy']:.2f}")
    rows = [("topic", "type", "count", "rate", "encoding", "size")]
    for t in desc["topics"]:
        size = t.get("resolution")
        rows.append((
            t["name"], t["type"], str(t["count"]),
            f"{t['rate_hz']:.2f} Hz" if t.get("rate_hz") else "-",
            t.get("encoding", ""),
            f"{size[0]}x{size[1]}" if size else "",
        ))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines.append("")
    for r in rows:
        lines.append("  ".join(c.ljust(widths[i]) for i, c in enumerate(r)).rstrip())
    chosen = desc["chosen"]
    lines.append("")
    lines.append("run would read:")
    lines.append(f"  colour:      {chosen['rgb']}")
    lines.append(f"  depth:       {chosen['depth']}")
    lines.append(f"  camera info: {chosen['info'] or '(given with --intrinsics)'}")
    lines.append(f"  camera pose: {', '.join(chosen['tf']) or 'none (estimated from the scene)'}")
    for note in desc.get("notes", []):
        if "preferred" in note:
            lines.append(f"  - {note}")
    if desc["warnings"]:
        lines.append("")
        lines.append("warnings:")
        lines.extend(f"  - {w}" for w in desc["warnings"])
    return "\n".join(lines)
