"""Bridge service: the corrected costmap out to the robot, the robot's sensors in (the shell).

Out, for every corrected ``Costmap``:

* the navpatch ``OccupancyGrid`` on ``bridge/costmap`` (Nav2's cost-to-occupancy values);
* with ``ros.enabled``, ROS 2 CDR for Nav2 (``navpatch.services.bridge.ros.grids``): a full
  ``nav_msgs/OccupancyGrid`` or a ``map_msgs/OccupancyGridUpdate`` window as ``GridStream``
  decides (the cumulative window sent again while nothing changes, for Nav2's StaticLayer), and
  with ``ros.keepout`` the keepout mask of the active ADD/EXTEND patches (sent when
  it changes) and its ``CostmapFilterInfo`` (sent at start; every one transient-local).

In, with ``ros.ingest.enabled``: the robot's sensor topics through ``IngestCore`` onto the
pipeline's sensor keys. A bad payload (garbage or truncated CDR, unknown encoding, missing
transform or camera info) is logged and counted under ``rejected.<reason>``, never raised.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from navpatch.services.bridge.ros import grids
from navpatch.services.bridge.ros.ingest import ROLES, IngestCore, IngestError, input_routes
from navpatch.services.bridge.ros.rmw import MAP_QOS
from navpatch.services.bridge.ros.types import ROS_TIME_LIMIT_S, serialize
from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.messages import (
    Costmap,
    DepthImage,
    LidarScan,
    OccupancyGrid,
    PatchSet,
    Pose,
    RgbImage,
)
from navpatch.shared.service import Rejected, Service
from navpatch.shared.topics import T

from .config import BridgeConfig
from .convert import cost_to_occupancy
from .ros_link import RosTopic, ros_link

GRID = "nav_msgs/msg/OccupancyGrid"
UPDATE = "map_msgs/msg/OccupancyGridUpdate"
FILTER_INFO = "nav2_msgs/msg/CostmapFilterInfo"
log = logging.getLogger(__name__)


class BridgeNode(Service):
    name = "bridge"

    def __init__(self, bus: Bus, keys: Keys, config: BridgeConfig, **kw):
        super().__init__(bus, keys, **kw)
        self.config = config
        self.out = self.output_topic(T.occupancy_grid)
        self.on_topic(T.costmap, self.on_costmap)
        ros = config.ros
        self.link = ros_link(bus, ros) if ros.enabled or ros.ingest.enabled else None
        self.stream = grids.GridStream(
            ros.full_grid_period_s, ros.max_update_fraction, ros.updates, ros.update_repeat_s
        )
        self.ros_out: dict[str, Any] = {}
        self.patches: PatchSet | None = None
        self.grid = None
        self._last_mask: np.ndarray | None = None
        if ros.enabled:
            t = ros.topics
            self.ros_out["grid"] = self.link.publisher(RosTopic(t.costmap, GRID, MAP_QOS))
            if ros.updates:
                topic = RosTopic(t.costmap_updates, UPDATE, MAP_QOS)
                self.ros_out["update"] = self.link.publisher(topic)
            if ros.keepout:
                self.ros_out["mask"] = self.link.publisher(RosTopic(t.keepout_mask, GRID, MAP_QOS))
                topic = RosTopic(t.filter_info, FILTER_INFO, MAP_QOS)
                self.ros_out["info"] = self.link.publisher(topic)
                self.on_topic(T.patch_set, self.on_patch_set)
        self.ingest = IngestCore(ros.ingest) if ros.ingest.enabled else None
        self.sensor_out = {}
        if self.ingest is not None:  # sensor streams: DROP, the newest sample matters
            self.sensor_out = {
                LidarScan: self.output_topic(T.lidar),
                RgbImage: self.output_topic(T.rgb),
                DepthImage: self.output_topic(T.depth),
                Pose: self.output_topic(T.pose),
            }

    async def on_start(self) -> None:
        ros = self.config.ros
        if "info" in self.ros_out:
            info = grids.filter_info(ros.topics.keepout_mask, 0.0, self.config.output_frame_id)
            self.ros_out["info"].put(serialize(info, FILTER_INFO))
        if self.ingest is not None:
            for topic, role in input_routes(ros.ingest).items():
                typename, qos = ROLES[role]
                self.link.subscribe(RosTopic(topic, typename, qos), self._ros_handler(role))

    async def on_stop(self) -> None:
        if self.link is not None:
            self.link.close()

    # out -------------------------------------------------------------------------------------

    def _ros_stamp(self, stream: str, stamp: float) -> None:
        """Refuse a stamp that a ROS ``builtin_interfaces/Time`` cannot hold (its ``sec`` is an
        int32: 2**31 s, January 2038 as a Unix time) when messages go to ROS."""
        if self.config.ros.enabled and stamp >= ROS_TIME_LIMIT_S:
            raise Rejected("stamp_beyond_ros_time", f"{stream}: {stamp:g} s")

    def on_costmap(self, costmap: Costmap) -> None:
        self._ros_stamp("costmap", costmap.stamp)
        self.check_order("costmap", costmap.stamp)
        self.last_stamp = costmap.stamp
        occupancy = cost_to_occupancy(costmap.data)
        frame = self.config.output_frame_id
        self.out.put(
            OccupancyGrid(
                stamp=costmap.stamp, frame_id=frame, seq=costmap.seq, grid=costmap.grid,
                data=occupancy,
            )
        )  # fmt: skip
        if not self.config.ros.enabled:
            return
        self.grid = costmap.grid
        kind, window = self.stream.step(costmap.grid, occupancy, costmap.stamp)
        if kind == "full":
            msg = grids.occupancy_grid(costmap.grid, occupancy, costmap.stamp, frame)
            self._ros_put("grid", msg, GRID)
        elif kind in ("update", "repeat"):  # repeat: the same window again (StaticLayer)
            msg = grids.grid_update(occupancy, window, costmap.stamp, frame)
            self._ros_put("update", msg, UPDATE)
            if kind == "repeat":
                self.counters["ros.update_repeat"] += 1
        self._publish_mask(costmap.stamp)

    def on_patch_set(self, patches: PatchSet) -> None:
        self._ros_stamp("patch_set", patches.stamp)
        self.check_order("patch_set", patches.stamp)
        self.patches = patches
        self._publish_mask(patches.stamp)

    def _publish_mask(self, stamp: float) -> None:
        if "mask" not in self.ros_out or self.grid is None or self.patches is None:
            return
        mask = grids.keepout_mask(self.grid, self.patches)
        if self._last_mask is not None and np.array_equal(mask, self._last_mask):
            return
        self._last_mask = mask
        msg = grids.occupancy_grid(self.grid, mask, stamp, self.config.output_frame_id)
        self._ros_put("mask", msg, GRID)

    def _ros_put(self, which: str, msg: Any, typename: str) -> None:
        self.ros_out[which].put(serialize(msg, typename))
        self.counters[f"ros.{which}"] += 1

    # in --------------------------------------------------------------------------------------

    def _ros_handler(self, role: str):
        def handle(key: str, payload: bytes) -> None:
            self.counters["received"] += 1
            try:
                out = self.ingest.handle(role, payload)
            except IngestError as exc:
                self.reject(exc.reason, f"{role} on {key}: {exc}")
                return
            except Exception:
                self.counters["errors"] += 1
                log.exception("bridge: ingest of %s failed on %s", role, key)
                return
            for msg in out:
                self.sensor_out[type(msg)].put(msg)
            self.counters["processed"] += 1

        return handle
