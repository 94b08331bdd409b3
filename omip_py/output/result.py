"""result.json (schema ``omip-py/result/1``): building the document and writing it atomically."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from omip_py.estimator import BodyState, JointState

__all__ = [
    "SCHEMA",
    "write_json_atomic",
    "write_text_atomic",
    "to_jsonable",
    "joint_to_dict",
    "body_to_dict",
    "result_document",
]

SCHEMA = "omip-py/result/1"


def to_jsonable(value: Any) -> Any:
    """Plain JSON types of numpy arrays, scalars, tuples and dicts; NaN and inf become None."""
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    return value


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write text to ``path`` via a temporary file in the same folder and a rename.

    A reader never sees a half-written file; an interrupted write leaves the old file in place.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically (see ``write_text_atomic``)."""
    write_text_atomic(path, json.dumps(to_jsonable(obj), indent=2) + "\n")


def _round(values: Any, digits: int = 6) -> Any:
    if values is None:
        return None
    arr = np.asarray(values, dtype=float)
    return np.round(arr, digits).tolist() if arr.ndim else round(float(arr), digits)


def _geometry(joint: JointState) -> dict[str, Any]:
    return {
        "axis": _round(joint.axis),
        "point": _round(joint.point),
        "value": _round(joint.value),
    }


def joint_to_dict(joint: JointState, online: JointState | None = None) -> dict[str, Any]:
    """The JOINT object of result.json and timeline.jsonl.

    Args:
        joint: the reported estimate (batch-refined when refinement ran).
        online: the online filter's own estimate of the same pair, reported under ``online``;
            defaults to ``joint`` itself (no refinement).
    """
    online = joint if online is None else online
    return {
        "parent": int(joint.parent),
        "child": int(joint.child),
        "type": joint.type,
        "probabilities": {k: round(float(v), 6) for k, v in joint.probabilities.items()},
        **_geometry(joint),
        "range": _round(list(joint.range)),
        "axis_std_deg": _round(joint.axis_std_deg, 4),
        "point_std_m": _round(joint.point_std_m, 6),
        "in_tree": bool(joint.in_tree),
        "online": _geometry(online),
    }


def body_to_dict(body: BodyState, last_frame: int) -> dict[str, Any]:
    """The body object of result.json."""
    return {
        "id": int(body.id),
        "static": bool(body.static),
        "n_features": int(len(body.feature_ids)),
        "first_frame": int(body.first_frame),
        # a body lost from view was last measured before the run's last frame
        "last_frame": int(last_frame if body.in_view or body.last_seen < 0 else body.last_seen),
        "pose": _round(body.pose),
        "centroid": _round(body.centroid),
        "observed": bool(body.observed),
        "in_view": bool(body.in_view),
    }


def result_document(
    *,
    input_path: str,
    complete: bool,
    frames_processed: int,
    frame: str,
    camera_pose: np.ndarray,
    warnings: Iterable[str],
    version: str,
    config: Mapping[str, Any],
    seed: int,
    bodies: list[dict[str, Any]],
    joints: list[dict[str, Any]],
    tree_root: int | None,
    tree_edges: Iterable[tuple[int, int]],
    timing: Mapping[str, Any],
    **extra: Any,
) -> dict[str, Any]:
    """The whole result.json document, fields in the order of docs/contract.md; ``extra`` is
    appended."""
    doc = {
        "schema": SCHEMA,
        "input": input_path,
        "complete": bool(complete),
        "frames_processed": int(frames_processed),
        "frame": frame,
        "camera_pose": _round(camera_pose),
        "warnings": list(warnings),
        "version": version,
        "config": to_jsonable(dict(config)),
        "seed": int(seed),
        "bodies": bodies,
        "joints": joints,
        "tree": {"root": tree_root, "edges": [[int(p), int(c)] for p, c in tree_edges]},
        "timing": to_jsonable(dict(timing)),
    }
    doc.update(to_jsonable(extra))
    return doc
