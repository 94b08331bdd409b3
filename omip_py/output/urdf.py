"""model.urdf: the kinematic tree as URDF.

One link per body (``body_<id>``; body 0 is ``static``), one joint per tree edge: ``fixed`` for
rigid, ``prismatic``/``revolute`` with the estimated axis and observed range as limits, and
``floating`` for a body whose only link is disconnected (it hangs from the root, as URDF needs a
tree). Geometry is expressed in the reference configuration, the first processed frame, where every
body frame coincides with camera0: the joint origin of a revolute joint sits on its axis (the
reported point), that of a prismatic joint at the child's centroid, and the axis is given in the
parent link's frame.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from omip_py.estimator import JointState
from omip_py.models import se3
from omip_py.output.result import write_text_atomic

__all__ = ["urdf_string", "write_urdf"]

_URDF_TYPE = {"rigid": "fixed", "prismatic": "prismatic", "revolute": "revolute",
              "disconnected": "floating"}


def _link_name(body_id: int) -> str:
    return "static" if body_id == 0 else f"body_{body_id}"


def _fmt(values: Sequence[float]) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def urdf_string(
    body_ids: Sequence[int],
    joints: Sequence[JointState],
    reference_poses: Mapping[int, np.ndarray],
    name: str = "omip_model",
) -> str:
    """The URDF document of the kinematic tree.

    Args:
        body_ids: every body to make a link for; 0 is the root.
        joints: the joints of the tree edges (``in_tree``) with geometry in camera0 at the last
            frame; other joints are ignored.
        reference_poses: body id -> ``T_c0_b`` (4, 4) at the last frame, used to carry the axes of
            joints with a moving parent back into the reference configuration.
        name: the robot name.

    Returns:
        The URDF XML text.
    """
    robot = ET.Element("robot", name=name)
    for bid in sorted(set(body_ids) | {0}):
        ET.SubElement(robot, "link", name=_link_name(bid))
    has_parent: set[int] = set()
    # joint origins are the link frames: a child's frame sits at its joint origin, so
    # a grandchild's origin is relative to that.
    link_origin: dict[int, np.ndarray] = {0: np.zeros(3)}
    tree = sorted((j for j in joints if j.in_tree), key=lambda j: (j.parent, j.child))
    pending = list(tree)
    while pending:
        progressed = False
        for j in list(pending):
            if j.parent not in link_origin:
                continue
            pending.remove(j)
            progressed = True
            _add_joint(robot, j, reference_poses, link_origin)
            has_parent.add(j.child)
        if not progressed:  # a parent that never joins the root: hang it from the root
            j = pending.pop(0)
            link_origin.setdefault(j.parent, np.zeros(3))
            _add_joint(robot, j, reference_poses, link_origin)
            has_parent.add(j.child)
    for bid in sorted(set(body_ids) - has_parent - {0}):
        free = JointState(parent=0, child=bid, type="disconnected",
                          probabilities={"disconnected": 1.0}, in_tree=True)
        _add_joint(robot, free, reference_poses, link_origin)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def _add_joint(
    robot: ET.Element,
    joint: JointState,
    reference_poses: Mapping[int, np.ndarray],
    link_origin: dict[int, np.ndarray],
) -> None:
    kind = _URDF_TYPE.get(joint.type, "floating")
    el = ET.SubElement(robot, "joint", name=f"joint_{joint.parent}_{joint.child}", type=kind)
    ET.SubElement(el, "parent", link=_link_name(joint.parent))
    ET.SubElement(el, "child", link=_link_name(joint.child))
    origin = np.zeros(3)
    if kind in ("prismatic", "revolute") and joint.axis is not None and joint.point is not None:
        # carry geometry from camera0 at the last frame into the parent's reference frame
        T_c0_p = reference_poses.get(joint.parent, np.eye(4))
        T_p_c0 = se3.inverse(T_c0_p)
        axis = T_p_c0[:3, :3] @ np.asarray(joint.axis, float)
        point = se3.transform_points(T_p_c0, np.asarray(joint.point, float)[None])[0]
        origin = point
        ET.SubElement(el, "axis", xyz=_fmt(axis / np.linalg.norm(axis)))
        lo, hi = (float(v) for v in joint.range)
        ET.SubElement(el, "limit", lower=f"{min(lo, 0.0):.6g}", upper=f"{max(hi, 0.0):.6g}",
                      effort="0", velocity="0")
    link_origin[joint.child] = origin
    rel = origin - link_origin.get(joint.parent, np.zeros(3))
    ET.SubElement(el, "origin", xyz=_fmt(rel), rpy="0 0 0")


def write_urdf(path: str | Path, *args, **kwargs) -> None:
    """Write ``urdf_string(*args, **kwargs)`` to ``path`` atomically."""
    write_text_atomic(path, urdf_string(*args, **kwargs))
