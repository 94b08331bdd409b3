"""Pairing colour and depth messages by stamp in a bounded reorder buffer, and a small TF buffer.

Messages arrive in log-time order while pairing uses header stamps, which may be out of order or
repeated. Each stream keeps a sorted buffer; the oldest colour image is paired once ``reorder``
newer images of both streams are buffered, so memory stays bounded by the buffer size whatever the
length of the recording.
"""

from __future__ import annotations

import bisect
import itertools
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["PairCounts", "StampPairer", "TfBuffer"]


@dataclass
class PairCounts:
    """What the pairer dropped or fixed, for the warnings of a recording."""

    reordered: dict[str, int] = field(default_factory=lambda: {"colour": 0, "depth": 0})
    duplicates: dict[str, int] = field(default_factory=lambda: {"colour": 0, "depth": 0})
    late: dict[str, int] = field(default_factory=lambda: {"colour": 0, "depth": 0})
    unpaired: dict[str, int] = field(default_factory=lambda: {"colour": 0, "depth": 0})

    def warnings(self, tolerance: float) -> list[str]:
        """One line per kind of event that happened."""
        out = []
        for stream in ("colour", "depth"):
            if n := self.reordered[stream]:
                out.append(f"{n} {stream} images arrived out of stamp order and were reordered")
            if n := self.duplicates[stream]:
                out.append(f"{n} {stream} images repeated an earlier stamp and were dropped")
            if n := self.late[stream]:
                out.append(f"{n} {stream} images arrived too far out of order to be reordered "
                           "and were dropped")
        if n := self.unpaired["colour"]:
            out.append(f"{n} colour images had no depth image within {tolerance * 1e3:.0f} ms "
                       "and were skipped")
        return out


class StampPairer:
    """Pairs colour and depth items by nearest stamp within ``tolerance`` seconds.

    Args:
        tolerance: the largest stamp difference of a pair (s).
        reorder: how many places an item may arrive out of stamp order and still be sorted in.
        capacity: the most items a buffer holds before the oldest is forced out.
    """

    def __init__(self, tolerance: float = 0.02, reorder: int = 5, capacity: int = 32) -> None:
        self.tolerance = tolerance
        self.reorder = reorder
        self.capacity = capacity
        self.counts = PairCounts()
        self._buf: dict[str, list[tuple[float, int, Any]]] = {"colour": [], "depth": []}
        self._last_in: dict[str, float] = {"colour": -np.inf, "depth": -np.inf}
        self._done: dict[str, float] = {"colour": -np.inf, "depth": -np.inf}
        self._seq = itertools.count()
        # Stamps recently taken out of each buffer, to tell a repeat from a late arrival.
        self._recent: dict[str, deque[float]] = {"colour": deque(maxlen=capacity),
                                                 "depth": deque(maxlen=capacity)}

    def push(self, stream: str, stamp: float, item: Any) -> None:
        """Add a colour or depth item (``stream`` is ``"colour"`` or ``"depth"``)."""
        buf = self._buf[stream]
        if stamp <= self._done[stream]:
            key = "duplicates" if stamp in self._recent[stream] else "late"
            getattr(self.counts, key)[stream] += 1
            return
        i = bisect.bisect_left(buf, (stamp, -1))
        if i < len(buf) and buf[i][0] == stamp:
            self.counts.duplicates[stream] += 1
            return
        if stamp < self._last_in[stream]:
            self.counts.reordered[stream] += 1
        self._last_in[stream] = max(self._last_in[stream], stamp)
        buf.insert(i, (stamp, next(self._seq), item))

    def pop(self, final: bool = False) -> list[tuple[float, Any, float, Any]]:
        """The pairs (colour stamp, colour item, depth stamp, depth item) now settled, oldest
        first. With ``final`` everything left is settled (end of the recording)."""
        colour, depth = self._buf["colour"], self._buf["depth"]
        out = []
        while len(depth) > self.capacity:
            self._drop_depth(0)
        while colour:
            stamp = colour[0][0]
            # Settled once `reorder` newer images of each stream are in: an image displaced by
            # fewer places than that can no longer arrive for this stamp.
            newer_depth = len(depth) - bisect.bisect_right(depth, (stamp + self.tolerance,
                                                                   np.inf))
            ready = final or len(colour) > self.capacity or (
                len(colour) > self.reorder and newer_depth >= self.reorder)
            if not ready:
                break
            _, _, item = colour.pop(0)
            self._done["colour"] = stamp
            self._recent["colour"].append(stamp)
            j = self._nearest(depth, stamp)
            if j is None or abs(depth[j][0] - stamp) > self.tolerance or not self._mutual(
                    colour, depth[j][0], stamp):
                self.counts.unpaired["colour"] += 1
                continue
            d_stamp, _, d_item = depth[j]
            for _ in range(j):
                self._drop_depth(0)
            depth.pop(0)
            self._done["depth"] = d_stamp
            self._recent["depth"].append(d_stamp)
            out.append((stamp, item, d_stamp, d_item))
        return out

    def _drop_depth(self, i: int) -> None:
        stamp = self._buf["depth"].pop(i)[0]
        self._done["depth"] = max(self._done["depth"], stamp)
        self._recent["depth"].append(stamp)
        self.counts.unpaired["depth"] += 1

    @staticmethod
    def _nearest(buf: list[tuple[float, int, Any]], stamp: float) -> int | None:
        if not buf:
            return None
        i = bisect.bisect_left(buf, (stamp, -1))
        cands = [k for k in (i - 1, i) if 0 <= k < len(buf)]
        return min(cands, key=lambda k: abs(buf[k][0] - stamp))

    @staticmethod
    def _mutual(colour: list[tuple[float, int, Any]], d_stamp: float, stamp: float) -> bool:
        """True unless a later colour image is strictly nearer to that depth image."""
        return not colour or abs(colour[0][0] - d_stamp) >= abs(stamp - d_stamp)


class TfBuffer:
    """Recent transforms of a TF tree; looks up a frame's pose in the tree's root.

    Args:
        history: transforms kept per edge (at least; trimmed in halves).
        max_gap: the largest time (s) a dynamic transform may be held or interpolated over.
    """

    def __init__(self, history: int = 400, max_gap: float = 0.1) -> None:
        self.max_gap = max_gap
        self.history = history
        self._parent: dict[str, str] = {}
        self._static: dict[str, np.ndarray] = {}
        self._stamps: dict[str, list[float]] = {}
        self._poses: dict[str, list[np.ndarray]] = {}

    def add(self, stamp: float, parent: str, child: str, T: np.ndarray, static: bool) -> None:
        """Store ``T_parent_child`` (4, 4) at ``stamp`` (s)."""
        self._parent[child] = parent
        if static:
            self._static[child] = T
            return
        stamps = self._stamps.setdefault(child, [])
        poses = self._poses.setdefault(child, [])
        i = len(stamps) if not stamps or stamp >= stamps[-1] else bisect.bisect(stamps, stamp)
        stamps.insert(i, stamp)
        poses.insert(i, T)
        if len(stamps) > 2 * self.history:
            del stamps[: self.history], poses[: self.history]

    def __bool__(self) -> bool:
        return bool(self._parent)

    def knows(self, child: str) -> bool:
        """True when a transform to ``child`` has been stored."""
        return child in self._parent

    def is_root(self, frame: str) -> bool:
        """True when ``frame`` is the parent of a stored transform and has no parent itself."""
        return frame not in self._parent and frame in self._parent.values()

    def root_of(self, frame: str) -> str:
        """The root of the tree ``frame`` hangs in (``frame`` itself when it has no parent)."""
        seen = set()
        while frame in self._parent and frame not in seen:
            seen.add(frame)
            frame = self._parent[frame]
        return frame

    def lookup(self, frame: str, stamp: float) -> np.ndarray | None:
        """The pose (4, 4) of ``frame`` in the root of its tree at ``stamp``, or None when a link
        of the chain is missing or too far from ``stamp`` in time."""
        T = np.eye(4)
        seen = set()
        while frame in self._parent:
            if frame in seen:
                return None
            seen.add(frame)
            edge = self._static.get(frame) if frame not in self._stamps else self._at(frame,
                                                                                       stamp)
            if edge is None:
                return None
            T = edge @ T
            frame = self._parent[frame]
        return T if seen else None

    def _at(self, frame: str, stamp: float) -> np.ndarray | None:
        stamps, poses = self._stamps[frame], self._poses[frame]
        i = bisect.bisect_left(stamps, stamp)
        if i < len(stamps) and stamps[i] == stamp:
            return poses[i]
        if 0 < i < len(stamps) and stamps[i] - stamps[i - 1] <= 2 * self.max_gap:
            return _interpolate(poses[i - 1], poses[i],
                                (stamp - stamps[i - 1]) / (stamps[i] - stamps[i - 1]))
        near = [k for k in (i - 1, i) if 0 <= k < len(stamps)]
        if not near:
            return None
        k = min(near, key=lambda k: abs(stamps[k] - stamp))
        return poses[k] if abs(stamps[k] - stamp) <= self.max_gap else None


def _interpolate(T0: np.ndarray, T1: np.ndarray, a: float) -> np.ndarray:
    """The pose a of the way from T0 to T1 (slerp of rotation, linear translation)."""
    from scipy.spatial.transform import Rotation, Slerp

    rots = Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]]))
    T = np.eye(4)
    T[:3, :3] = Slerp([0.0, 1.0], rots)(a).as_matrix()
    T[:3, 3] = (1 - a) * T0[:3, 3] + a * T1[:3, 3]
    return T
