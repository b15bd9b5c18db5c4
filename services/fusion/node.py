"""Fusion service: composes the corrected costmap from the static map, LiDAR and active patches.

Inputs feed a ``FusionSchedule`` (pure); every costmap it returns is published reliably (BLOCK:
a map must arrive). The static map is loaded once at start from ``FusionConfig.map_yaml``.

Over a live bus the node also watches the patch service on the wall clock (``PeerWatch``: its
liveliness tokens and heartbeats, and the patch sets themselves as signs of life) and tells the
schedule when the link goes down or comes back: a killed patch service takes its REMOVE patches
with it at once, a stalled one after ``patch_heartbeat_timeout_s``.
"""

from __future__ import annotations

from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.liveness import PeerWatch
from navpatch.shared.messages import Costmap, PatchSet, Pose
from navpatch.shared.service import Service
from navpatch.shared.timeline import PoseHistory
from navpatch.shared.topics import T

from .config import FusionConfig
from .core import FusionCore
from .rays import warm_up
from .schedule import FusionSchedule


class FusionNode(Service):
    name = "fusion"

    def __init__(self, bus: Bus, keys: Keys, config: FusionConfig, **kw):
        super().__init__(bus, keys, **kw)
        warm_up()  # the compiled ray clearing, before the first scan waits for it
        self.poses = PoseHistory()
        self.schedule = FusionSchedule(FusionCore(config), self.poses.matrix_at)
        self.out = self.output_topic(T.costmap)
        self.patch_watch: PeerWatch | None = None
        if config.patch_heartbeat_timeout_s and bus.realtime:
            self.schedule.patch_link_up = False  # until a patch worker shows up
            self.patch_watch = PeerWatch(
                bus, keys, "patches", config.patch_heartbeat_timeout_s, self.on_patch_link
            )
        self.on_topic(T.patch_set, self.on_patch_set)
        self.on_topic(T.lidar, self._feed(self.schedule.add_scan))
        self.on_topic(T.pose, self.on_pose)

    async def on_start(self) -> None:
        if self.patch_watch is not None:
            self.patch_watch.start()

    async def on_stop(self) -> None:
        if self.patch_watch is not None:
            await self.patch_watch.stop()

    def on_patch_link(self, alive: frozenset[str]) -> None:
        self._publish(self.schedule.set_patch_link(bool(alive)))

    def on_patch_set(self, ps: PatchSet) -> None:
        if self.patch_watch is not None:
            self.patch_watch.touch_all()
        self._publish(self.schedule.add_patch_set(ps))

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
