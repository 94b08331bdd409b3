"""Reading pose-track text files: one pose (or position) of a part per line.

Format (docs/contract.md, "Pose tracks"): whitespace- or comma-separated numbers, ``#`` starts a
comment, blank lines are skipped. A line is ``x y z`` (positions only) or ``x y z qx qy qz qw``,
optionally after a leading timestamp column; extra trailing columns are ignored. The first data
line decides: 7 or more pose columns make a 6-DoF track, 3 to 6 a positions-only track.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omip_py.errors import InputError

__all__ = ["PoseTrack", "read_pose_track", "parse_pose_track"]

_SPLIT = re.compile(r"[,\s]+")


@dataclass(frozen=True)
class PoseTrack:
    """A pose track as read from a file.

    Attributes:
        data: (N, 7) rows ``x y z qx qy qz qw`` or (N, 3) rows ``x y z``.
        stamps: (N,) timestamps in seconds, or None when the file has none.
        line_numbers: (N,) 1-based line number of each row in the file.
        source: where it was read from.
    """

    data: np.ndarray
    stamps: np.ndarray | None
    line_numbers: np.ndarray
    source: str

    @property
    def positions_only(self) -> bool:
        """True for a 3-DoF track."""
        return self.data.shape[1] == 3


def parse_pose_track(text: str, stamps: bool = False, source: str = "<text>") -> PoseTrack:
    """Parse the text of a pose track.

    Args:
        text: the file's content.
        stamps: the first column of every line is a timestamp.
        source: name used in error messages.

    Returns:
        The PoseTrack.

    Raises:
        InputError: a line is not numbers, has too few columns, a quaternion is not a unit
            quaternion, timestamps do not increase, or fewer than 3 poses are given.
    """
    rows: list[list[float]] = []
    lines: list[int] = []
    width: int | None = None
    lead = 1 if stamps else 0
    for number, raw in enumerate(text.splitlines(), start=1):
        content = raw.split("#", 1)[0].strip().strip(",")
        if not content:
            continue
        fields = [f for f in _SPLIT.split(content) if f]
        try:
            values = [float(f) for f in fields]
        except ValueError as err:
            raise InputError(
                f"{source}, line {number}: not a list of numbers: {raw.strip()!r}"
            ) from err
        n_pose = len(values) - lead
        if width is None:
            if n_pose < 3:
                raise InputError(
                    f"{source}, line {number}: a pose needs at least 3 columns (x y z)"
                    + (" after the timestamp" if stamps else "")
                    + f", found {len(values)}"
                )
            width = 7 if n_pose >= 7 else 3
        if n_pose < width:
            raise InputError(
                f"{source}, line {number}: expected {width + lead} columns like the first pose "
                f"line, found {len(values)}"
            )
        if not all(np.isfinite(values[: lead + width])):
            raise InputError(f"{source}, line {number}: holds a non-finite number")
        if width == 7:
            qn = float(np.linalg.norm(values[lead + 3 : lead + 7]))
            if abs(qn - 1.0) > 0.1:
                raise InputError(
                    f"{source}, line {number}: columns 4-7 (qx qy qz qw) are not a unit "
                    f"quaternion (norm {qn:.3g}); positions-only tracks have 3 columns"
                )
        rows.append(values[: lead + width])
        lines.append(number)
    if len(rows) < 3:
        raise InputError(f"{source}: a pose track needs at least 3 poses, found {len(rows)}")
    arr = np.array(rows, dtype=float)
    t = arr[:, 0].copy() if stamps else None
    if t is not None:
        bad = np.nonzero(np.diff(t) <= 0)[0]
        if bad.size:
            raise InputError(
                f"{source}, line {lines[bad[0] + 1]}: timestamp {t[bad[0] + 1]!r} does not "
                f"increase on the previous one"
            )
    return PoseTrack(arr[:, lead:], t, np.array(lines), source)


def read_pose_track(path: str | Path, stamps: bool = False) -> PoseTrack:
    """Read a pose-track file (see the module docstring for the format).

    Args:
        path: the file.
        stamps: the first column is a timestamp (s).

    Returns:
        The PoseTrack.

    Raises:
        InputError: the file is missing or unreadable, or its content is not a pose track.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError as err:
        raise InputError(f"pose track {path} does not exist") from err
    except IsADirectoryError as err:
        raise InputError(f"pose track {path} is a directory, not a text file") from err
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"pose track {path} cannot be read as text: {err}") from err
    return parse_pose_track(text, stamps=stamps, source=str(path))
