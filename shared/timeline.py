"""Sensor-time history of robot poses, shared by the stages that need the pose at a stamp.

Poses are interpolated between the two samples that bracket the stamp (linear in translation,
spherical-linear in rotation); outside that, the nearest sample is used when it lies within the
tolerance. All times are the messages' sensor stamps.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from .messages import Pose
from .schemas import Transform


def slerp(q0: np.ndarray, q1: np.ndarray, a: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (x, y, z, w), shortest arc."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    dot = float(q0 @ q1)
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly parallel: normalised lerp is exact to rounding
        q = q0 + a * (q1 - q0)
    else:
        theta = math.acos(min(dot, 1.0))
        q = (math.sin((1 - a) * theta) * q0 + math.sin(a * theta) * q1) / math.sin(theta)
    return q / np.linalg.norm(q)


def interpolate_pose(t: float, s0: float, p0: Transform, s1: float, p1: Transform) -> Transform:
    """Pose at ``t`` between samples at ``s0 <= t <= s1``: lerp translation, slerp rotation."""
    a = 0.0 if s1 <= s0 else min(max((t - s0) / (s1 - s0), 0.0), 1.0)
    t0, t1 = np.asarray(p0.translation), np.asarray(p1.translation)
    q = slerp(np.asarray(p0.rotation), np.asarray(p1.rotation), a)
    return Transform(translation=tuple(t0 + a * (t1 - t0)), rotation=tuple(q))


class PoseHistory:
    """Poses kept for ``horizon_s`` of sensor time behind the newest one."""

    def __init__(self, tolerance_s: float = 0.05, horizon_s: float = 5.0):
        self.tolerance_s = tolerance_s
        self.horizon_s = horizon_s
        self._stamps: list[float] = []
        self._poses: list[Transform] = []

    def add(self, pose: Pose) -> None:
        i = bisect.bisect_right(self._stamps, pose.stamp)
        self._stamps.insert(i, pose.stamp)
        self._poses.insert(i, pose.pose)
        cut = bisect.bisect_left(self._stamps, self._stamps[-1] - self.horizon_s)
        if cut:
            del self._stamps[:cut], self._poses[:cut]

    @property
    def newest_stamp(self) -> float | None:
        return self._stamps[-1] if self._stamps else None

    def at(self, stamp: float) -> Transform | None:
        """The pose at ``stamp``, or None when no sample brackets it or lies within tolerance."""
        s = self._stamps
        if not s:
            return None
        i = bisect.bisect_left(s, stamp)
        if i < len(s) and abs(s[i] - stamp) <= 1e-9:
            return self._poses[i]
        if 0 < i < len(s):
            return interpolate_pose(stamp, s[i - 1], self._poses[i - 1], s[i], self._poses[i])
        j = 0 if i == 0 else len(s) - 1
        return self._poses[j] if abs(s[j] - stamp) <= self.tolerance_s else None

    def matrix_at(self, stamp: float) -> np.ndarray | None:
        pose = self.at(stamp)
        return None if pose is None else pose.matrix()
