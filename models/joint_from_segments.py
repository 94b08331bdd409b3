"""Batch joint determination from two segmented point sets, by trajectory-subspace intersection.

The joint reconstruction of "A multi-view stereo system for articulated motion analysis"
(seed 004, after Fayad and Aguiar, and Yan and Pollefeys): the trajectories of the points of a
rigid body are x_i(t) = M(t) [p_i; 1] with the motion M(t) = [R_t t_t] (3 x 4), so a body spans
the column space of its stacked motion matrix M (3F x 4). Two bodies share exactly the points
that move alike, [M_a, -M_b] [a; b] = 0, and the dimension k of that null space is the joint:

==========  =======================================  ==========  ======
k           shared homogeneous vectors               type        DoF
==========  =======================================  ==========  ======
4           all                                      rigid       0
3           every direction [r; 0], no point         prismatic   1
2           the axis line: [p + s u; 1]              revolute    1
1           one point [c; 1]                         spherical   3
0           none                                     free        6
==========  =======================================  ==========  ======

Each body's motion M(t) is fitted to its points by Kabsch (frame 0 to frame t, in the
coordinates of frame 0, centred on the two sets' mean so that points and directions weigh
alike), with the homogeneous row [0 0 0 1] appended once (a static body's translation column is
zero); k is the count of singular values of [M_a, -M_b] / sqrt(F) (metres rms per frame for a
unit homogeneous vector) below ``tol_m``. The revolute axis is the line of the null space (the
combination with no homogeneous part is its direction, the point is taken nearest the second
set's centroid); a prismatic axis is the principal direction of the second body's translation
relative to the first; a spherical joint's centre is the null vector's point.

The paper names two traps: outliers left by the segmentation, and planar point sets (a body
whose points are coplanar spans rank 3, and its motion is then poorly fitted): the Kabsch fit
needs non-collinear points only, and ``joint_from_segments`` reports the singular values so
that a near-threshold decision can be seen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omip_py.models.rigid_fit import kabsch_batch

__all__ = ["SegmentJoint", "motion_matrices", "joint_from_segments", "JOINT_DOF"]

JOINT_DOF = {"rigid": 0, "prismatic": 1, "revolute": 1, "spherical": 3, "free": 6}
"""Degrees of freedom of each joint type."""

_TYPE_OF_NULLITY = {4: "rigid", 3: "prismatic", 2: "revolute", 1: "spherical", 0: "free"}


@dataclass(frozen=True)
class SegmentJoint:
    """The joint between two segmented bodies.

    Attributes:
        type: "rigid", "prismatic", "revolute", "spherical" or "free".
        dof: its degrees of freedom (``JOINT_DOF``).
        axis: unit axis (3,) in the coordinates of frame 0 (prismatic, revolute), else None.
        point: a point (3,) of the axis nearest the second set's centroid (revolute), the second
            set's centroid (prismatic), the rotation centre (spherical), else None.
        nullity: dimension k of the shared subspace.
        singular_values: (8,) singular values of [M_a, -M_b] / sqrt(F), ascending (m).
    """

    type: str
    dof: int
    axis: np.ndarray | None
    point: np.ndarray | None
    nullity: int
    singular_values: np.ndarray


def motion_matrices(traj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid motions of a body from frame 0 to every frame.

    Args:
        traj: (F, N, 3) positions of N >= 3 non-collinear points.

    Returns:
        R (F, 3, 3) and t (F, 3) with traj[f] ~= traj[0] @ R[f].T + t[f].
    """
    F, N, _ = traj.shape
    return kabsch_batch(np.broadcast_to(traj[0], (F, N, 3)), traj)


def joint_from_segments(
    traj_a: np.ndarray, traj_b: np.ndarray, tol_m: float = 0.01
) -> SegmentJoint:
    """The joint between two bodies from their points' trajectories.

    Args:
        traj_a: (F, Na, 3) trajectories of the first (parent) body's points, F >= 3.
        traj_b: (F, Nb, 3) trajectories of the second (child) body's points.
        tol_m: largest rms constraint violation per frame (m) of a shared homogeneous vector.

    Returns:
        The SegmentJoint.

    Raises:
        ValueError: the sets differ in frame count, hold fewer than 3 points or 3 frames.
    """
    traj_a = np.asarray(traj_a, dtype=np.float64)
    traj_b = np.asarray(traj_b, dtype=np.float64)
    if traj_a.shape[0] != traj_b.shape[0]:
        raise ValueError(f"the sets span {traj_a.shape[0]} and {traj_b.shape[0]} frames")
    F = traj_a.shape[0]
    if F < 3 or traj_a.shape[1] < 3 or traj_b.shape[1] < 3:
        raise ValueError("each set needs at least 3 points over at least 3 frames")
    origin = np.concatenate([traj_a[0], traj_b[0]]).mean(axis=0)
    Ra, ta = motion_matrices(traj_a - origin)
    Rb, tb = motion_matrices(traj_b - origin)
    Ma = np.concatenate([Ra, ta[:, :, None]], axis=2).reshape(3 * F, 4)
    Mb = np.concatenate([Rb, tb[:, :, None]], axis=2).reshape(3 * F, 4)
    # The homogeneous row [0 0 0 1] of every pose, once: a static body's motion has a zero
    # translation column, which would otherwise leave its homogeneous coordinate free.
    h = np.zeros((1, 4))
    h[0, 3] = np.sqrt(F)
    K = np.concatenate([np.concatenate([Ma, h]), -np.concatenate([Mb, h])], axis=1) / np.sqrt(F)
    _, s, vt = np.linalg.svd(K, full_matrices=False)
    s, vt = s[::-1], vt[::-1]
    k = int(np.sum(s < tol_m))
    kind = _TYPE_OF_NULLITY[min(k, 4)]
    centroid_b = traj_b[0].mean(axis=0) - origin
    axis = point = None
    null = vt[:k, :4]
    if kind == "revolute":
        w = null[:, 3]
        u = w[1] * null[0, :3] - w[0] * null[1, :3]
        axis = u / max(np.linalg.norm(u), 1e-300)
        j = int(np.argmax(np.abs(w)))
        p = null[j, :3] / null[j, 3]
        point = p + axis * float(np.dot(centroid_b - p, axis)) + origin
    elif kind == "spherical":
        point = null[0, :3] / null[0, 3] + origin
    elif kind == "prismatic":
        # B's translation relative to A, in A's frame-0 coordinates.
        rel = np.einsum("fji,fj->fi", Ra, (tb - ta))
        rel -= rel[0]
        _, _, v = np.linalg.svd(rel - rel.mean(axis=0), full_matrices=False)
        axis = v[0] if np.dot(v[0], rel[-1]) >= 0 else -v[0]
        point = centroid_b + origin
    return SegmentJoint(kind, JOINT_DOF[kind], axis, point, k, s)
