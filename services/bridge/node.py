"""Bridge service: republishes the corrected costmap as an occupancy grid in Nav2's values.

This is the robot-facing end of the graph; the ROS 2 wire formats (rmw_zenoh, CDR) come later and
reuse ``convert``.
"""

from __future__ import annotations

from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Costmap, OccupancyGrid
from navpatch.shared.service import Service

from .config import BridgeConfig
from .convert import cost_to_occupancy


class BridgeNode(Service):
    name = "bridge"

    def __init__(self, bus: Bus, keys: Keys, config: BridgeConfig, **kw):
        super().__init__(bus, keys, **kw)
        self.config = config
        self.out = self.output(keys.occupancy_grid, reliable=True)
        self.on(keys.costmap, Costmap, self.on_costmap, latest_only=True)

    def on_costmap(self, costmap: Costmap) -> None:
        self.check_order("costmap", costmap.stamp)
        self.last_stamp = costmap.stamp
        self.out.put(
            OccupancyGrid(
                stamp=costmap.stamp,
                frame_id=self.config.output_frame_id,
                seq=costmap.seq,
                grid=costmap.grid,
                data=cost_to_occupancy(costmap.data),
            )
        )
