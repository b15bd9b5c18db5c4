"""Sensor-time history of robot poses, shared by the stages that need the pose at a stamp.

Poses are interpolated between the two samples that bracket the stamp (linear in translation,
spherical-linear in rotation); outside that, the nearest sample is used when it lies within the
tolerance. All times are the messages' sensor stamps.
"""

from __future__ import annotations

import bisect

import numpy as np

from .messages import Pose
from .schemas import Transform


def slerp(q0: np.ndarray, q1: np.ndarray, f: float) -> np.ndarray:
    """Spherical-linear interpolation of unit quaternions (x, y, z, w), shortest arc."""
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + f * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(dot)
    return (np.sin((1 - f) * theta) * q0 + np.sin(f * theta) * q1) / np.sin(theta)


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
            t0, t1 = s[i - 1], s[i]
            f = (stamp - t0) / (t1 - t0)
            a, b = self._poses[i - 1], self._poses[i]
            tr = (1 - f) * np.array(a.translation) + f * np.array(b.translation)
            q = slerp(np.array(a.rotation), np.array(b.rotation), f)
            return Transform(translation=tuple(tr), rotation=tuple(q))
        j = 0 if i == 0 else len(s) - 1
        return self._poses[j] if abs(s[j] - stamp) <= self.tolerance_s else None

    def matrix_at(self, stamp: float) -> np.ndarray | None:
        pose = self.at(stamp)
        return None if pose is None else pose.matrix()
