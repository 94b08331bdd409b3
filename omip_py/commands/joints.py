"""The `omip-py joints` sub-command: joint type and axis from a pose track of one part."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the sub-command's arguments."""
    parser.add_argument(
        "track",
        metavar="TRACK",
        help="text file, one pose a line: 'x y z' or 'x y z qx qy qz qw' (extra columns ignored)",
    )
    parser.add_argument(
        "--out", metavar="DIR", help="output folder (default ./omip_out/<track name>/)"
    )
    parser.add_argument(
        "--stamps", action="store_true", help="the first column of every line is a timestamp (s)"
    )
    parser.add_argument(
        "--no-refine", action="store_true", help="report the online estimate, skip refinement"
    )
    parser.add_argument("--config", metavar="TOML", help="settings file (its [joints] table)")


def run(args: argparse.Namespace) -> int:
    """Run the sub-command; returns the exit code.

    Raises:
        InputError: the track is missing, unparsable or too short (exit code 2).
        ConfigError: the settings file is invalid.
    """
    from omip_py import __version__
    from omip_py.config import Config, config_to_dict, load_config
    from omip_py.io.pose_track import read_pose_track
    from omip_py.levels.joints import estimate_track
    from omip_py.output.result import (
        body_to_dict,
        joint_to_dict,
        result_document,
        write_json_atomic,
    )

    t0 = time.perf_counter()
    config = load_config(args.config) if args.config else Config()
    track = read_pose_track(args.track, stamps=args.stamps)
    est = estimate_track(
        track.data, track.stamps, config.joints, refine=not args.no_refine
    )
    wall = time.perf_counter() - t0
    n = track.data.shape[0]
    joint = est.refined or est.online
    last = est.joint_sets[-1]
    bodies = _bodies(track.data, n, est.positions_only)
    out = Path(args.out) if args.out else Path("omip_out") / Path(args.track).stem
    doc = result_document(
        input_path=args.track,
        complete=True,
        frames_processed=n,
        frame="track",
        camera_pose=np.eye(4),
        warnings=[],
        version=__version__,
        config=config_to_dict(config),
        seed=0,
        bodies=[body_to_dict(b, n - 1) for b in bodies],
        joints=[joint_to_dict(joint, est.online)],
        tree_root=0,
        tree_edges=last.tree_edges,
        timing={"wall_s": round(wall, 4), "fps": round(n / wall, 1) if wall > 0 else None},
        track={
            "positions_only": est.positions_only,
            "noise": {
                "rotation_deg": float(np.rad2deg(est.noise[0])),
                "position_m": float(est.noise[1]),
            },
            "refined": est.refined is not None,
        },
    )
    write_json_atomic(out / "result.json", doc)
    print(_summary(joint, est.positions_only, n, out / "result.json"))
    return 0


def _bodies(data: np.ndarray, n: int, positions_only: bool):
    """Body 0 (the reference) and body 1 (the track) at the last pose."""
    from omip_py.estimator import BodyState
    from omip_py.levels.joints import track_poses

    pose = track_poses(data[-1:])[0]
    empty = np.zeros(0, np.int64)
    ref = BodyState(0, np.eye(4), np.zeros(6), np.zeros((6, 6)), np.zeros((6, 6)), empty,
                    np.zeros(3), 0, static=True)
    part = BodyState(1, pose, np.zeros(6), np.zeros((6, 6)), np.zeros((6, 6)), empty,
                     data[-1, :3].copy(), 0)
    return [ref, part]


def _summary(joint, positions_only: bool, n: int, path: Path) -> str:
    kind = "positions" if positions_only else "poses"
    lines = [f"{n} {kind}: {joint.type} (p = {joint.probabilities[joint.type]:.3f})"]
    if joint.axis is not None:
        unit = "rad" if joint.type == "revolute" else "m"
        lines.append(
            "axis [" + ", ".join(f"{v:+.4f}" for v in joint.axis) + "]"
            + " point [" + ", ".join(f"{v:+.4f}" for v in joint.point) + "]"
            + f" value {joint.value:.4f} {unit}"
        )
    lines.append(f"wrote {path}")
    return "\n".join(lines)
