"""The `omip-py info` sub-command: what a recording holds and which topics `run` would read."""

from __future__ import annotations

import argparse
import json
import os
import sys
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
    from omip_py.io.recording import TopicChoiceError

    try:
        with open_from_args(args) as rec:
            desc = rec.describe()
    except TopicChoiceError as err:
        # Run could not choose its topics: the listing still tells the user what to name.
        listing = dict(err.listing, error=str(err))
        _print(json.dumps(listing, indent=2) if args.json else format_listing(listing))
        raise
    _print(json.dumps(desc, indent=2) if args.json else format_description(desc))
    return 0


def _print(text: str) -> None:
    try:
        print(text)
        sys.stdout.flush()
    except BrokenPipeError:
        # The reader of the output (e.g. `| head`) has gone: not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _topic_rows(topics: list[dict[str, Any]]) -> list[str]:
    """The topic table; the RealSense SDK's many option topics are summed up per sensor."""
    rows = [("topic", "type", "count", "rate", "encoding", "size")]
    options: dict[str, int] = {}
    for t in topics:
        name = t["name"]
        if "/option/" in name and name.startswith("/device_"):
            sensor = name.split("/option/")[0]
            options[sensor] = options.get(sensor, 0) + 1
            continue
        size = t.get("resolution")
        rows.append((
            name, t["type"], str(t["count"]),
            f"{t['rate_hz']:.2f} Hz" if t.get("rate_hz") else "-",
            t.get("encoding") or "",
            f"{size[0]}x{size[1]}" if size else "",
        ))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(widths[i]) for i, c in enumerate(r)).rstrip() for r in rows]
    for sensor, n in options.items():
        lines.append(f"{sensor}/option/...  ({n} topics: the sensor's settings)")
    return lines


def format_listing(listing: dict[str, Any]) -> str:
    """The topics of a recording whose colour/depth topics could not be chosen, and why."""
    lines = [f"input:      {listing['input']} ({listing['format']})",
             f"duration:   {listing['duration_s']:.3f} s", ""]
    lines.extend(_topic_rows(listing["topics"]))
    lines.append("")
    lines.append(f"run cannot choose its topics: {listing['error']}")
    return "\n".join(lines)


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
    if desc.get("distortion"):
        lines.append(f"distortion: {desc['distortion']}")
    if desc.get("streams"):
        lines.append("")
        lines.append("RealSense streams:")
        for st in desc["streams"]:
            size = st.get("resolution")
            lines.append(
                f"  {st['stream']:12s} {st.get('encoding') or '':8s} "
                f"{f'{size[0]}x{size[1]}' if size else '':10s}"
                f"{_fps(st):8s}"
                f"  {('used as ' + st['used_as']) if st.get('used_as') else 'not used'}")
    lines.append("")
    lines.extend(_topic_rows(desc["topics"]))
    chosen = desc["chosen"]
    lines.append("")
    lines.append("run would read:")
    lines.append(f"  colour:      {chosen['rgb']}")
    lines.append(f"  depth:       {chosen['depth']}")
    lines.append(f"  camera info: {chosen['info'] or '(given with --intrinsics)'}")
    lines.append(f"  camera pose: {', '.join(chosen['tf']) or 'none (estimated from the scene)'}")
    reg = desc.get("depth_registration")
    if reg:
        t = ", ".join(f"{v * 1e3:.1f}" for v in reg["translation_m"])
        lines.append(f"  registration: depth camera fx={reg['intrinsics']['fx']:.1f} "
                     f"{reg['intrinsics']['width']}x{reg['intrinsics']['height']} registered "
                     f"into the colour camera; extrinsic t = ({t}) mm, "
                     f"{reg['rotation_deg']:.2f} deg, from {reg['source']}")
    for note in desc.get("notes", []):
        if any(k in note for k in ("preferred", "pairing:", "depth units:")):
            lines.append(f"  - {note}")
    if desc["warnings"]:
        lines.append("")
        lines.append("warnings:")
        lines.extend(f"  - {w}" for w in desc["warnings"])
    return "\n".join(lines)


def _fps(stream: dict[str, Any]) -> str:
    return f"{stream['fps']:g} fps" if stream.get("fps") else ""
