"""Accuracy measures of an estimate against ground truth (used by the tests and the benchmark).

The measures are the ones of the acceptance bar:
- axis direction error is sign-invariant (an axis and its opposite are the same line);
- axis position error is the distance from the true axis point nearest the child's centroid to
  the estimated axis line;
- a body is matched to the true part most of its features lie on; a tree joint is spurious when
  its child's features do not mostly lie on a true moving part (an occluder is no part).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "axis_error_deg",
    "axis_position_error",
    "nearest_point_on_line",
    "BodyMatch",
    "match_bodies",
]


def axis_error_deg(axis_est: np.ndarray, axis_true: np.ndarray) -> float:
    """Angle (degrees, in [0, 90]) between two axis lines' directions, sign-invariant."""
    a = np.asarray(axis_est, float)
    b = np.asarray(axis_true, float)
    c = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))))


def nearest_point_on_line(
    point: np.ndarray, line_point: np.ndarray, axis: np.ndarray
) -> np.ndarray:
    """The point (3,) of the line (line_point, axis) nearest ``point``."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    p0 = np.asarray(line_point, float)
    return p0 + a * float((np.asarray(point, float) - p0) @ a)


def axis_position_error(
    true_point: np.ndarray,
    true_axis: np.ndarray,
    child_centroid: np.ndarray,
    est_point: np.ndarray,
    est_axis: np.ndarray,
) -> float:
    """Distance (m) from the true axis point nearest the child's centroid to the estimated line."""
    q = nearest_point_on_line(child_centroid, true_point, true_axis)
    on_est = nearest_point_on_line(q, est_point, est_axis)
    return float(np.linalg.norm(q - on_est))


@dataclass(frozen=True)
class BodyMatch:
    """The true part an estimated body lies on.

    Attributes:
        body: the body id.
        part: the label of the part most of its labelled features lie on (-1 when none).
        fraction: the share of its labelled features on that part.
        n_labelled: how many of its features had a label.
    """

    body: int
    part: int
    fraction: float
    n_labelled: int


def match_bodies(
    feature_body: Mapping[int, int],
    feature_label: Mapping[int, int],
    ignore_labels: Sequence[int] = (),
) -> dict[int, BodyMatch]:
    """Match every body to the true part most of its features lie on.

    Args:
        feature_body: feature id -> body id.
        feature_label: feature id -> true part label (from the ground-truth label image at the
            feature's pixel); features without a label are left out.
        ignore_labels: labels that count as "no part" (background outside every part).

    Returns:
        body id -> BodyMatch.
    """
    per_body: dict[int, Counter] = {}
    for fid, body in feature_body.items():
        if fid not in feature_label:
            continue
        per_body.setdefault(body, Counter())[feature_label[fid]] += 1
    out = {}
    for body, counts in per_body.items():
        n = sum(counts.values())
        label, k = max(((lab, c) for lab, c in counts.items() if lab not in ignore_labels),
                       key=lambda t: (t[1], -t[0]), default=(-1, 0))
        out[body] = BodyMatch(body, int(label), k / n if n else 0.0, n)
    return out
