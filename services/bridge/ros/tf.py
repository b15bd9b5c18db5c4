"""A small TF buffer: static and timed transforms of a frame tree, looked up at a stamp.

Like tf2: every frame has one parent; ``/tf_static`` edges hold for all time, ``/tf`` edges are
kept for ``buffer_s`` seconds and looked up at a stamp by interpolation (linear translation,
spherical rotation) between the two samples around it, or from the nearest sample within
``tolerance_s`` outside them. ``lookup(target, source, stamp)`` returns the pose of ``source`` in
``target`` (``p_target = R p_source + t``), composed along the tree through the two frames'
common ancestor; a single edge is returned as it was stored, so a round trip is exact. A frame
that is unknown, an edge too old or too new, or two frames in different trees raise
``TransformMissing``.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from navpatch.shared.schemas import Transform


class TransformMissing(LookupError):
    """No transform between two frames at the asked stamp; the message names the gap."""


def slerp(q0, q1, u: float) -> tuple[float, float, float, float]:
    """Spherical interpolation of unit quaternions (x, y, z, w), shortest arc."""
    a, b = np.asarray(q0, float), np.asarray(q1, float)
    dot = float(a @ b)
    if dot < 0:
        b, dot = -b, -dot
    if dot > 0.9995:
        q = a + u * (b - a)
    else:
        theta = math.acos(min(1.0, dot))
        q = (math.sin((1 - u) * theta) * a + math.sin(u * theta) * b) / math.sin(theta)
    q = q / np.linalg.norm(q)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def interpolate(t0: Transform, t1: Transform, u: float) -> Transform:
    tr = tuple(float(a + u * (b - a)) for a, b in zip(t0.translation, t1.translation, strict=True))
    return Transform(translation=tr, rotation=slerp(t0.rotation, t1.rotation, u))


@dataclass
class _Edge:
    parent: str
    static: bool
    stamps: list[float] = field(default_factory=list)
    values: list[Transform] = field(default_factory=list)


class TfBuffer:
    """Transforms of one frame tree (see the module doc)."""

    def __init__(self, buffer_s: float = 10.0, tolerance_s: float = 0.1):
        self.buffer_s = buffer_s
        self.tolerance_s = tolerance_s
        self._edges: dict[str, _Edge] = {}

    def set(self, parent: str, child: str, stamp: float, value: Transform, static: bool) -> None:
        """Add one transform: the pose of ``child`` in ``parent`` at ``stamp``."""
        if not parent or not child or parent == child:
            raise ValueError(f"a transform needs two different frames, got {parent!r}, {child!r}")
        edge = self._edges.get(child)
        if edge is None or edge.static != static or edge.parent != parent:
            edge = self._edges[child] = _Edge(parent, static)
        if static:
            edge.stamps, edge.values = [stamp], [value]
            return
        i = bisect.bisect_right(edge.stamps, stamp)
        if i > 0 and edge.stamps[i - 1] == stamp:
            edge.values[i - 1] = value
        else:
            edge.stamps.insert(i, stamp)
            edge.values.insert(i, value)
        cut = bisect.bisect_left(edge.stamps, edge.stamps[-1] - self.buffer_s)
        if cut:
            del edge.stamps[:cut], edge.values[:cut]

    def frames(self) -> set[str]:
        return set(self._edges) | {e.parent for e in self._edges.values()}

    def _edge_at(self, child: str, stamp: float) -> Transform:
        edge = self._edges[child]
        if edge.static:
            return edge.values[0]
        ts = edge.stamps
        i = bisect.bisect_left(ts, stamp)
        if i < len(ts) and ts[i] == stamp:
            return edge.values[i]
        if 0 < i < len(ts):
            u = (stamp - ts[i - 1]) / (ts[i] - ts[i - 1])
            return interpolate(edge.values[i - 1], edge.values[i], u)
        j = 0 if i == 0 else len(ts) - 1
        if abs(ts[j] - stamp) <= self.tolerance_s:
            return edge.values[j]
        raise TransformMissing(
            f"{edge.parent} -> {child} at {stamp:.3f}: samples span {ts[0]:.3f}..{ts[-1]:.3f}"
        )

    def _chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to the root."""
        chain = [frame]
        while chain[-1] in self._edges:
            chain.append(self._edges[chain[-1]].parent)
            if len(chain) > 64:
                raise TransformMissing(f"the frame tree above {frame!r} has a loop")
        return chain

    def lookup(self, target: str, source: str, stamp: float) -> Transform:
        """Pose of ``source`` in ``target`` at ``stamp``."""
        if target == source:
            return Transform()
        edge = self._edges.get(source)
        if edge is not None and edge.parent == target:
            return self._edge_at(source, stamp)
        for frame in (target, source):
            if frame not in self.frames():
                raise TransformMissing(f"unknown frame {frame!r}")
        up_source, up_target = self._chain(source), self._chain(target)
        common = next((f for f in up_source if f in up_target), None)
        if common is None:
            raise TransformMissing(f"{target!r} and {source!r} are not in one frame tree")
        m_common_source = self._compose(up_source[: up_source.index(common)], stamp)
        m_common_target = self._compose(up_target[: up_target.index(common)], stamp)
        return Transform.from_matrix(np.linalg.inv(m_common_target) @ m_common_source)

    def _compose(self, frames_up: list[str], stamp: float) -> np.ndarray:
        """Pose (4x4) of ``frames_up[0]`` in the parent of ``frames_up[-1]``."""
        m = np.eye(4)
        for child in frames_up:
            m = self._edge_at(child, stamp).matrix() @ m
        return m
