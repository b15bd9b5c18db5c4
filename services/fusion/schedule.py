"""When the corrected costmap is published, and from which inputs: fusion's sensor-time clock.

The costmap is published at ``publish_rate_hz`` ticks of sensor time (SPEC: 5 Hz). A tick ``T``
is composed once every input up to ``T`` is known, so that the same inputs give the same maps
whatever order the network delivered them in:

* the patch clock (stamp of the newest ``PatchSet``) decides: the patch service publishes one set
  per processed frame, after the frame's sensors, so a set stamped ``t`` means everything up to
  ``t`` is in. Tick ``T`` uses the newest set stamped ``<= T`` and the scans stamped ``<= T``.
* fail-safe (ours, the paper leaves it open): when the sensor clock runs more than
  ``patch_silence_s`` ahead of the patch clock, or the node reports the patch service gone
  (``set_patch_link(False)``: no live token, or no heartbeat within its wall-clock timeout), the
  patch stream is taken as silent; ticks follow the sensor clock, REMOVE patches are dropped at
  once (never clear an obstacle on stale information) and ADD/EXTEND patches are kept until their
  own ``expires_at``.

Scans are held until their tick so that a scan newer than ``T`` never leaks into tick ``T``.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from navpatch.shared.grid import Region
from navpatch.shared.messages import Costmap, LidarScan, PatchSet, RegionMsg
from navpatch.shared.schemas import Action
from navpatch.shared.service import Rejected

from .core import FusionCore

PoseLookup = Callable[[float], np.ndarray | None]
"""Sensor time -> 4x4 map_from_base, or None when no pose is known close enough."""

MAX_TICKS_PER_ADVANCE = 50
"""A clock jump longer than this many ticks publishes only the newest ones (no burst)."""


@dataclass
class _Scan:
    stamp: float
    points: np.ndarray  # lidar frame
    base_from_lidar: np.ndarray


class FusionSchedule:
    """Pure tick logic around a ``FusionCore``; the node feeds it and publishes what it returns."""

    def __init__(self, core: FusionCore, pose_at: PoseLookup, patch_silence_s: float | None = None):
        self.core = core
        self.pose_at = pose_at
        self.rate_hz = core.config.publish_rate_hz
        self.patch_silence_s = patch_silence_s or core.config.patch_silence_s
        self.patch_link_up = True
        self.next_tick: int | None = None
        self.seq = 0
        self.patch_clock = -math.inf
        self.sensor_clock = -math.inf
        self._sets: list[PatchSet] = []
        self._scans: list[_Scan] = []
        self._applied: PatchSet | None = None
        self._applied_failsafe = False
        self._applied_key: tuple | None = None
        self._regions: dict[tuple, Region] = {}  # decoded regions of the applied set, by key
        self.counters: Counter[str] = Counter()

    # inputs --------------------------------------------------------------------------------

    def add_scan(self, scan: LidarScan) -> list[Costmap]:
        if self.next_tick is not None and scan.stamp < (self.next_tick - 1) / self.rate_hz:
            raise Rejected("stamp_out_of_order", f"scan {scan.stamp:.3f} older than the last tick")
        stamps = [s.stamp for s in self._scans]
        i = bisect.bisect_right(stamps, scan.stamp)
        self._scans.insert(i, _Scan(scan.stamp, scan.points, scan.extrinsic.matrix()))
        return self.add_sensor_time(scan.stamp)

    def add_patch_set(self, ps: PatchSet) -> list[Costmap]:
        if ps.stamp < self.patch_clock:
            detail = f"patch set {ps.stamp:.3f} older than {self.patch_clock:.3f}"
            raise Rejected("stamp_out_of_order", detail)
        stamps = [s.stamp for s in self._sets]
        self._sets.insert(bisect.bisect_right(stamps, ps.stamp), ps)
        self.patch_clock = max(self.patch_clock, ps.stamp)
        return self._advance()

    def add_sensor_time(self, stamp: float) -> list[Costmap]:
        self.sensor_clock = max(self.sensor_clock, stamp)
        return self._advance()

    def set_patch_link(self, up: bool) -> list[Costmap]:
        """The node's wall-clock view of the patch service (tokens and heartbeats); when it goes
        down, the ticks due on the sensor clock are composed at once, without REMOVE."""
        if up != self.patch_link_up:
            self.counters["patch_link_lost" if not up else "patch_link_restored"] += 1
        self.patch_link_up = up
        return self._advance()

    # ticking -------------------------------------------------------------------------------

    @property
    def patches_silent(self) -> bool:
        stale = self.sensor_clock - self.patch_clock > self.patch_silence_s
        return stale or not self.patch_link_up

    def _advance(self) -> list[Costmap]:
        silent = self.patches_silent
        clock = self.sensor_clock if silent else self.patch_clock
        if not math.isfinite(clock):
            return []
        last = math.floor(clock * self.rate_hz + 1e-9)
        if self.next_tick is None:
            self.next_tick = last
        if last < self.next_tick:
            return []
        first = max(self.next_tick, last - MAX_TICKS_PER_ADVANCE + 1)
        self.counters["ticks_skipped"] += first - self.next_tick
        out = [self._compose(k / self.rate_hz, silent) for k in range(first, last + 1)]
        self.next_tick = last + 1
        return out

    def _compose(self, tick: float, failsafe: bool) -> Costmap:
        self._integrate_scans(tick)
        self._apply_patches(tick, failsafe)
        costs = self.core.compose(tick)
        msg = Costmap(
            stamp=tick,
            frame_id=self.core.grid.frame_id,
            seq=self.seq,
            grid=self.core.grid,
            data=costs,
            n_patches=self.core.n_patches,
        )
        self.seq += 1
        return msg

    def _integrate_scans(self, tick: float) -> None:
        n = bisect.bisect_right([s.stamp for s in self._scans], tick + 1e-9)
        ready, self._scans = self._scans[:n], self._scans[n:]
        for scan in ready:
            map_from_base = self.pose_at(scan.stamp)
            if map_from_base is None:
                self.counters["scan_without_pose"] += 1
                continue
            self.core.update_scan(scan.points, map_from_base @ scan.base_from_lidar, scan.stamp)
            self.counters["scans_integrated"] += 1

    def _apply_patches(self, tick: float, failsafe: bool) -> None:
        """Apply the newest set stamped <= ``tick``.

        The patch service publishes a new set per processed frame, nearly always with the same
        patches: a set whose patches (action and cells) equal the applied ones changes nothing,
        and a region already decoded is not decoded again (measured: 100 regions took 15 ms a
        tick at 2000 x 2000, ``bench_fusion``)."""
        i = bisect.bisect_right([s.stamp for s in self._sets], tick + 1e-9) - 1
        current = self._sets[i] if i >= 0 else None
        if i > 0:
            del self._sets[:i]  # older sets can never be the newest <= a later tick
        if current is self._applied and failsafe == self._applied_failsafe and not failsafe:
            return
        patches = [] if current is None or not self.core.config.apply_patches else current.patches
        if failsafe:
            patches = [p for p in patches if p.action is not Action.REMOVE and p.expires_at > tick]
        keys = [_region_key(p.region) for p in patches]
        applied_key = tuple(zip([p.action for p in patches], keys, strict=True))
        self._applied, self._applied_failsafe = current, failsafe
        self.counters["remove_applied"] = sum(p.action is Action.REMOVE for p in patches)
        if applied_key == self._applied_key:
            return
        pairs = list(zip(keys, patches, strict=True))
        regions = {k: self._regions.get(k) or p.region.to_region() for k, p in pairs}
        self.core.set_patches([(p.action, regions[k]) for k, p in pairs])
        self._regions, self._applied_key = regions, applied_key


def _region_key(msg: RegionMsg) -> tuple:
    """A region message's cells as a hashable key (its lattice box and its index bytes)."""
    return (msg.resolution_m, msg.i0, msg.j0, msg.width, msg.height, msg.indices.tobytes())
