"""Level 3 on the real articulation logs of ``data/articulation_logs`` (types known, axes not).

Each log is a track of a real part opened by a robot (see the folder's README). The label is the
joint type; the geometry is checked against fits of the whole path: a line for a drawer, a circle
arc for a door.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omip_py.config import JointsConfig

__all__ = ["LOGS_DIR", "LogReport", "expected_type", "list_logs", "evaluate_log", "format_logs"]

LOGS_DIR = Path(__file__).resolve().parent.parent / "data" / "articulation_logs"

_FOLDER_TYPES = {
    "drawer": "prismatic",
    "left_door": "revolute",
    "right_door": "revolute",
    "dishwasher": "revolute",
}
_FILE_TYPES = {"door": "revolute", "drawer": "prismatic"}


def list_logs(root: Path = LOGS_DIR) -> list[Path]:
    """Every log of the folder: the ``*/NNN.log`` position tracks, then the 6-DoF ``*.txt``."""
    return sorted(root.glob("*/*.log")) + sorted(root.glob("*.txt"))


def expected_type(path: Path) -> str:
    """The true joint type of a log (from its folder, or its name for the top-level files)."""
    if path.parent.name in _FOLDER_TYPES:
        return _FOLDER_TYPES[path.parent.name]
    return _FILE_TYPES[path.stem]


@dataclass(frozen=True)
class LogReport:
    """The estimate on one log against fits of its whole path.

    Attributes:
        name: ``folder/file``; expected, online, refined: joint types (refined None if not run).
        n: poses; positions_only: 3-DoF log.
        line_rms_m: RMS distance of the positions from the estimated axis line (prismatic) or
            from the best line (revolute, for reference).
        radius_m: distance of the last position from the estimated axis (revolute) / None.
        fit_radius_m: radius of the circle fitted to the whole path (revolute) / None.
        swept_deg: estimated swept angle (revolute, range of the joint value) / None.
        fit_swept_deg: swept angle of the fitted circle (revolute) / None.
        travel_m: estimated travel (prismatic) / None; fit_travel_m: the path's extent along
            the fitted line.
        axis_vs_fit_deg: angle between the estimated axis and the fitted line direction or
            circle normal (6-DoF revolute logs: the axis of the rotation from first to last pose).
        frames_to_right: first frame from which the type stays right.
        us_per_frame: microseconds of the joint level per pose (online, refinement excluded).
    """

    name: str
    expected: str
    online: str
    refined: str | None
    n: int
    positions_only: bool
    line_rms_m: float
    radius_m: float | None
    fit_radius_m: float | None
    swept_deg: float | None
    fit_swept_deg: float | None
    travel_m: float | None
    fit_travel_m: float | None
    axis_vs_fit_deg: float
    frames_to_right: int | None
    us_per_frame: float


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = abs(float(np.dot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.rad2deg(np.arccos(min(c, 1.0))))


def _line_rms(points: np.ndarray, a: np.ndarray, c: np.ndarray) -> float:
    X = points - c
    return float(np.sqrt(np.mean(np.sum((X - np.outer(X @ a, a)) ** 2, axis=1))))


def evaluate_log(path: Path, refine: bool = True, config: JointsConfig | None = None) -> LogReport:
    """Run ``estimate_track`` on a log and compare it with fits of the whole path."""
    from omip_py.io.pose_track import read_pose_track
    from omip_py.levels.joints import estimate_track
    from omip_py.models.joint_models import fit_circle, fit_line

    track = read_pose_track(path)
    t0 = time.perf_counter()
    est = estimate_track(track.data, track.stamps, config, refine=False)
    seconds = time.perf_counter() - t0
    refined = None
    if refine and est.online.type in ("prismatic", "revolute"):
        refined = estimate_track(track.data, track.stamps, config, refine=True).refined
    expected = expected_type(path)
    types = [js.joints[0].type for js in est.joint_sets]
    wrong = [k for k, t in enumerate(types) if t != expected]
    right_from = None if types[-1] != expected else (wrong[-1] + 1 if wrong else 0)
    pts = track.data[:, :3]
    la, lc, _ = fit_line(pts)
    n_c, _, r_fit, ang, _ = fit_circle(pts)
    joint = refined or est.online
    radius = swept = travel = fit_travel = fit_r = fit_sw = None
    if joint.type == "revolute":
        d = pts[-1] - joint.point
        radius = float(np.linalg.norm(d - np.dot(d, joint.axis) * joint.axis))
        swept = float(np.rad2deg(joint.range[1] - joint.range[0]))
        fit_r, fit_sw = float(r_fit), float(np.rad2deg(np.ptp(ang)))
        if est.positions_only:
            axis_err = _angle_deg(joint.axis, n_c)
        else:
            # With orientations, the axis is the one of the rotation from the first pose to the
            # last (a circle through noisy positions of a short lever is poorly defined).
            from omip_py.levels.joints import track_poses
            from omip_py.models import se3

            T = track_poses(track.data[[0, -1]])
            axis_err = _angle_deg(joint.axis, se3.log(T[1] @ se3.inverse(T[0]))[:3])
        line_rms = _line_rms(pts, la, lc)
    else:
        axis = joint.axis if joint.axis is not None else la
        travel = float(joint.range[1] - joint.range[0]) if joint.axis is not None else None
        s = (pts - lc) @ la
        fit_travel = float(np.ptp(s))
        axis_err = _angle_deg(axis, la)
        line_rms = _line_rms(pts, axis, pts.mean(axis=0))
    return LogReport(
        name=f"{path.parent.name}/{path.name}" if path.parent != LOGS_DIR else path.name,
        expected=expected,
        online=est.online.type,
        refined=None if refined is None else refined.type,
        n=len(pts),
        positions_only=est.positions_only,
        line_rms_m=line_rms,
        radius_m=radius,
        fit_radius_m=fit_r,
        swept_deg=swept,
        fit_swept_deg=fit_sw,
        travel_m=travel,
        fit_travel_m=fit_travel,
        axis_vs_fit_deg=axis_err,
        frames_to_right=right_from,
        us_per_frame=1e6 * seconds / len(pts),
    )


def _f(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def format_logs(reports: list[LogReport]) -> str:
    """A text table of LogReports."""
    head = (
        f"{'log':20s} {'n':>4s} {'true':>9s} {'online':>9s} {'refined':>9s} {'right@':>6s} "
        f"{'line_rms':>8s} {'radius':>6s} {'fit_r':>6s} {'swept':>6s} {'fit_sw':>6s} "
        f"{'travel':>6s} {'fit_tr':>6s} {'ax-fit':>6s} {'us/fr':>6s}"
    )
    rows = [head]
    for r in reports:
        rows.append(
            f"{r.name:20s} {r.n:4d} {r.expected:>9s} {r.online:>9s} {r.refined or '-':>9s} "
            f"{_f(r.frames_to_right, 'd'):>6s} {r.line_rms_m * 1000:6.1f}mm "
            f"{_f(r.radius_m, '.3f'):>6s} {_f(r.fit_radius_m, '.3f'):>6s} "
            f"{_f(r.swept_deg, '.1f'):>6s} {_f(r.fit_swept_deg, '.1f'):>6s} "
            f"{_f(r.travel_m, '.3f'):>6s} {_f(r.fit_travel_m, '.3f'):>6s} "
            f"{r.axis_vs_fit_deg:6.2f} {r.us_per_frame:6.0f}"
        )
    ok = sum(r.online == r.expected and (r.refined in (None, r.expected)) for r in reports)
    rows.append(f"types right: {ok}/{len(reports)}")
    return "\n".join(rows)
