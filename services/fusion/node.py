"""Fusion service: composes the corrected costmap from the static map, LiDAR and active patches.

Inputs feed a ``FusionSchedule`` (pure); every costmap it returns is published reliably (BLOCK:
a map must arrive). The static map is loaded once at start from ``FusionConfig.map_yaml``.
"""

from __future__ import annotations

from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Costmap, LidarScan, PatchSet, Pose
from navpatch.shared.service import Service
from navpatch.shared.timeline import PoseHistory

from .config import FusionConfig
from .core import FusionCore
from .schedule import FusionSchedule


class FusionNode(Service):
    name = "fusion"

    def __init__(self, bus: Bus, keys: Keys, config: FusionConfig, **kw):
        super().__init__(bus, keys, **kw)
        self.poses = PoseHistory()
        self.schedule = FusionSchedule(FusionCore(config), self.poses.matrix_at)
        self.out = self.output(keys.costmap, reliable=True)
        self.on(keys.patch_set, PatchSet, self._feed(self.schedule.add_patch_set), capacity=256)
        self.on(keys.lidar, LidarScan, self._feed(self.schedule.add_scan), capacity=16)
        self.on(keys.pose, Pose, self.on_pose, capacity=256)

    def on_pose(self, pose: Pose) -> None:
        self.poses.add(pose)
        self._publish(self.schedule.add_sensor_time(pose.stamp))

    def _feed(self, add):
        def handler(msg) -> None:
            self._publish(add(msg))

        return handler

    def _publish(self, costmaps: list[Costmap]) -> None:
        for cm in costmaps:
            self.last_stamp = cm.stamp
            self.out.put(cm)

    def extra_counters(self) -> dict[str, int]:
        return dict(self.schedule.counters)
