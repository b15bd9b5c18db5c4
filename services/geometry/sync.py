"""Time synchronisation of LiDAR, depth and pose to a detection image's stamp (SPEC: sync).

Pure bookkeeping on sensor time: every message brings its ``stamp``, nothing reads a clock.
Each stream keeps a stamp-sorted history of ``buffer_s`` seconds. A detection frame at time ``t``
takes the pose interpolated at ``t`` (linear translation, quaternion slerp) and the LiDAR scan and
depth image nearest to ``t`` within ``sync_tolerance_s`` (ours: 50 ms).

When a frame is processed is decided by a rule that only looks at stamps, so a replay gives the
same result whatever the arrival interleaving of streams that share the image stamp:

* the pose is *settled* when ``t`` can be interpolated (a bracketing pair no more than
  ``pose_max_gap_s`` apart, or an exact stamp), or when the pose stream has passed ``t`` and the
  nearest pose lies within ``pose_tolerance_s``; it is *missing* when the stream has passed ``t``
  and neither holds (the frame is dropped, reason ``no_pose``);
* LiDAR / depth are settled when a sample within tolerance exists, or when that stream's newest
  stamp is already beyond ``t + sync_tolerance_s`` (the sample will not come);
* a frame is READY when the pose and every used sensor are settled (a frame without detections
  needs the pose only); it is EXPIRED (ours) when the newest stamp seen on any stream exceeds
  ``t + sync_timeout_s``: it is then processed with what exists, or dropped without a pose.

Frames leave in stamp order (ours): a frame that is not yet due holds the later ones back, for at
most ``sync_timeout_s`` of sensor time. A stamp older than its stream's newest by more than
``buffer_s`` is rejected (``stale_stamp_<stream>``); slightly late samples are inserted in order.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter
from dataclasses import dataclass
from typing import Generic, TypeVar

from navpatch.shared.messages import DepthImage, Detections, LidarScan, Pose
from navpatch.shared.schemas import Transform
from navpatch.shared.timeline import interpolate_pose

from .config import GeometryConfig

T = TypeVar("T")

STAMP_EPS_S = 1e-9
"""Slack on every stamp comparison, so that a sample exactly one tolerance away (0.15 - 0.10 in
floating point) counts as within it whatever the rounding."""


class StampedBuffer(Generic[T]):
    """Samples of one stream sorted by stamp, trimmed to ``buffer_s`` behind the newest."""

    def __init__(self, name: str, buffer_s: float):
        self.name = name
        self.buffer_s = buffer_s
        self.stamps: list[float] = []
        self.items: list[T] = []
        self.newest: float | None = None

    def __len__(self) -> int:
        return len(self.stamps)

    def push(self, stamp: float, item: T) -> str | None:
        """Insert a sample; returns a rejection reason, or None when it was stored."""
        if self.newest is not None and stamp < self.newest - self.buffer_s - STAMP_EPS_S:
            return f"stale_stamp_{self.name}"
        k = bisect.bisect_left(self.stamps, stamp)
        if k < len(self.stamps) and self.stamps[k] == stamp:
            self.items[k] = item  # a repeated stamp replaces the earlier sample
        else:
            self.stamps.insert(k, stamp)
            self.items.insert(k, item)
        self.newest = stamp if self.newest is None else max(self.newest, stamp)
        cut = bisect.bisect_left(self.stamps, self.newest - self.buffer_s)
        if cut:
            del self.stamps[:cut]
            del self.items[:cut]
        return None

    def nearest(self, t: float, tolerance_s: float) -> tuple[float, T] | None:
        """The sample nearest to ``t`` (the earlier one on a tie) if within ``tolerance_s``."""
        k = bisect.bisect_left(self.stamps, t)
        best: tuple[float, T] | None = None
        for idx in (k - 1, k):
            if 0 <= idx < len(self.stamps):
                dt = abs(self.stamps[idx] - t)
                if dt <= tolerance_s + STAMP_EPS_S and (best is None or dt < abs(best[0] - t)):
                    best = (self.stamps[idx], self.items[idx])
        return best

    def bracket(self, t: float) -> tuple[tuple[float, T] | None, tuple[float, T] | None]:
        """The latest sample at or before ``t`` and the earliest at or after it."""
        k = bisect.bisect_left(self.stamps, t)
        after = (self.stamps[k], self.items[k]) if k < len(self.stamps) else None
        if after is not None and after[0] == t:
            return after, after
        before = (self.stamps[k - 1], self.items[k - 1]) if k > 0 else None
        return before, after


@dataclass(frozen=True)
class SyncedFrame:
    """A detection frame with the sensor data taken at its stamp."""

    detections: Detections
    pose: Transform
    lidar: LidarScan | None
    depth: DepthImage | None
    expired: bool


class FrameSync:
    """Buffers of the sensor streams and the detection frames waiting for them."""

    def __init__(self, config: GeometryConfig):
        self.config = config
        self.lidar: StampedBuffer[LidarScan] = StampedBuffer("lidar", config.buffer_s)
        self.depth: StampedBuffer[DepthImage] = StampedBuffer("depth", config.buffer_s)
        self.poses: StampedBuffer[Transform] = StampedBuffer("pose", config.buffer_s)
        self.newest_detections: float | None = None
        self.pending: list[tuple[float, int, Detections]] = []
        self._seq = 0

    # input ------------------------------------------------------------------------------------

    # Each push returns why it refused the message (``stale_stamp_<stream>``), None when taken.

    def push_lidar(self, scan: LidarScan) -> str | None:
        """Buffer a LiDAR scan; the rejection reason when its stamp is stale, else None."""
        return self.lidar.push(scan.stamp, scan)

    def push_depth(self, depth: DepthImage) -> str | None:
        """Buffer a depth image; the rejection reason when its stamp is stale, else None."""
        return self.depth.push(depth.stamp, depth)

    def push_pose(self, pose: Pose) -> str | None:
        """Buffer a base_link pose in the map; the rejection reason when stale, else None."""
        return self.poses.push(pose.stamp, pose.pose)

    def push_detections(self, detections: Detections) -> str | None:
        """Queue a detection frame (it leaves through ``pop_due`` once due); the rejection
        reason when its stamp is stale, else None."""
        t = detections.stamp
        newest = self.newest_detections
        if newest is not None and t < newest - self.config.buffer_s - STAMP_EPS_S:
            return "stale_stamp_detections"
        self.newest_detections = t if newest is None else max(newest, t)
        bisect.insort(self.pending, (t, self._seq, detections))  # (t, seq) is unique
        self._seq += 1
        return None

    # lookups ----------------------------------------------------------------------------------

    def pose_at(self, t: float) -> Transform | None:
        """Pose at ``t``: interpolated across a bracketing pair, else the nearest in tolerance."""
        before, after = self.poses.bracket(t)
        if before is not None and after is not None:
            if before[0] == after[0]:
                return before[1]
            if after[0] - before[0] <= self.config.pose_max_gap_s:
                return interpolate_pose(t, before[0], before[1], after[0], after[1])
        hit = self.poses.nearest(t, self.config.pose_tolerance_s)
        return hit[1] if hit is not None else None

    def pose_status(self, t: float) -> str:
        """'settled', 'pending' or 'missing' (see the module docstring)."""
        before, after = self.poses.bracket(t)
        if after is not None and after[0] == t:
            return "settled"
        if (
            before is not None
            and after is not None
            and after[0] - before[0] <= self.config.pose_max_gap_s
        ):
            return "settled"
        newest = self.poses.newest
        if newest is None or newest < t:
            return "pending"
        if self.poses.nearest(t, self.config.pose_tolerance_s) is not None:
            return "settled"
        return "missing"

    def _sensor_settled(self, buf: StampedBuffer, used: bool, t: float) -> bool:
        if not used:
            return True
        tol = self.config.sync_tolerance_s
        if buf.nearest(t, tol) is not None:
            return True
        return buf.newest is not None and buf.newest > t + tol + STAMP_EPS_S

    def _newest_any(self) -> float:
        stamps = [self.lidar.newest, self.depth.newest, self.poses.newest, self.newest_detections]
        return max((s for s in stamps if s is not None), default=-math.inf)

    def _take(self, detections: Detections, pose: Transform, expired: bool) -> SyncedFrame:
        t, tol, cfg = detections.stamp, self.config.sync_tolerance_s, self.config
        lidar = self.lidar.nearest(t, tol) if cfg.use_lidar else None
        depth = self.depth.nearest(t, tol) if cfg.use_depth else None
        return SyncedFrame(
            detections=detections,
            pose=pose,
            lidar=lidar[1] if lidar else None,
            depth=depth[1] if depth else None,
            expired=expired,
        )

    # output -----------------------------------------------------------------------------------

    def pop_due(self, discarded: Counter[str] | None = None) -> list[SyncedFrame]:
        """Frames that are ready or expired, oldest first; frames without a pose are dropped
        (counted in ``discarded`` as ``no_pose``)."""
        discarded = Counter() if discarded is None else discarded
        out: list[SyncedFrame] = []
        newest_any = self._newest_any()
        while self.pending:
            t, _, det = self.pending[0]
            status = self.pose_status(t)
            expired = newest_any > t + self.config.sync_timeout_s + STAMP_EPS_S
            needs_sensors = bool(det.detections)
            ready = status == "settled" and (
                not needs_sensors
                or (
                    self._sensor_settled(self.lidar, self.config.use_lidar, t)
                    and self._sensor_settled(self.depth, self.config.use_depth, t)
                )
            )
            if not (ready or expired or status == "missing"):
                break
            self.pending.pop(0)
            pose = self.pose_at(t) if status != "missing" else None
            if pose is None:
                discarded["no_pose"] += 1
                continue
            out.append(self._take(det, pose, expired=not ready))
        return out

    def flush(self, discarded: Counter[str] | None = None) -> list[SyncedFrame]:
        """Every pending frame, processed with what exists (end of a stream or a replay); frames
        without a pose are dropped (counted in ``discarded`` as ``no_pose``)."""
        discarded = Counter() if discarded is None else discarded
        out: list[SyncedFrame] = []
        for t, _, det in self.pending:
            pose = self.pose_at(t)
            if pose is None:
                discarded["no_pose"] += 1
                continue
            out.append(self._take(det, pose, expired=True))
        self.pending.clear()
        return out
