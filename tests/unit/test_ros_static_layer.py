"""The corrected costmap as Nav2's StaticLayer really takes it, and its values read back.

``StaticLayerModel`` follows ``nav2_costmap_2d/plugins/static_layer.cpp`` (ros-navigation/
navigation2, branches humble, jazzy, kilted and main): the map topic is subscribed
transient-local (a layer that joins late gets the last full grid), ``<map>_updates`` volatile
(``rclcpp::SystemDefaultsQoS()``; main: ``nav2::qos::StandardTopicQoS()``), so a late layer
gets no update history; ``incomingMap`` processes the first grid at once and only buffers every
later one until the next ``updateBounds``; ``incomingUpdate`` writes its window at once. So an
update that lands between a full grid and the next ``updateBounds`` is overwritten by that
older grid. The bridge's stream sends the cumulative update again (``GridStream.repeat_s``);
with that off, the model shows the update lost until the next full grid.
"""

from __future__ import annotations

import numpy as np
import pytest

from navpatch.services.bridge.convert import cost_to_occupancy
from navpatch.services.bridge.ros.grids import GridStream, grid_update, occupancy_grid
from navpatch.services.bridge.ros.types import deserialize, serialize
from navpatch.shared.grid import GridSpec

NO_INFORMATION, LETHAL, INSCRIBED, FREE = 255, 254, 253, 0
GRID = GridSpec("map", 0.05, 0.0, 0.0, 40, 30)
GRID_T, UPDATE_T = "nav_msgs/msg/OccupancyGrid", "map_msgs/msg/OccupancyGridUpdate"


class StaticLayerModel:
    """static_layer.cpp's incomingMap / incomingUpdate / updateBounds / interpretValue."""

    def __init__(self, rolling: bool = False, lethal_threshold: int = 100):
        self.rolling = rolling  # main: inscribed_obstacle_cost_value (99) -> INSCRIBED
        self.lethal_threshold = lethal_threshold
        self.costmap: np.ndarray | None = None
        self.map_received = False
        self.map_buffer = None

    def interpret(self, value: int) -> int:
        """interpretValue (track_unknown_space: true, trinary_costmap: false)."""
        value &= 0xFF  # the int8 OccupancyGrid value read as unsigned char: -1 is 255
        if value == 255:  # unknown_cost_value
            return NO_INFORMATION
        if self.rolling and value == 99:
            return INSCRIBED
        if value >= self.lethal_threshold:
            return LETHAL
        return int(value / self.lethal_threshold * LETHAL)  # double -> unsigned char truncates

    def _process_map(self, msg) -> None:
        data = np.asarray(msg.data, dtype=np.int8).reshape(msg.info.height, msg.info.width)
        self.costmap = np.vectorize(self.interpret, otypes=[np.uint8])(data)

    def incoming_map(self, msg) -> None:
        if not self.map_received:
            self._process_map(msg)
            self.map_received = True
            return
        self.map_buffer = msg  # the newest one, processed in the next updateBounds

    def incoming_update(self, msg) -> None:
        x, y, w, h = msg.x, msg.y, msg.width, msg.height
        if self.costmap is None or y + h > self.costmap.shape[0] or x + w > self.costmap.shape[1]:
            return  # "Map update ignored. Exceeds bounds of static layer."
        data = np.asarray(msg.data, dtype=np.int8).reshape(h, w)
        self.costmap[y : y + h, x : x + w] = np.vectorize(self.interpret, otypes=[np.uint8])(data)

    def update_bounds(self) -> None:
        if self.map_received and self.map_buffer is not None:
            self._process_map(self.map_buffer)
            self.map_buffer = None


def test_values_read_back_by_static_layer():
    """Nav2's publisher table, then interpretValue: 253 -> 99 -> 251 (INSCRIBED lost) on
    Humble, Jazzy and Kilted; only main (Rolling) reads 99 back as 253."""
    costs = np.array([0, 1, 100, 200, 252, 253, 254, 255], np.uint8)
    occ = cost_to_occupancy(costs)
    assert occ.tolist() == [0, 1, 39, 77, 98, 99, 100, -1]
    jazzy, rolling = StaticLayerModel(), StaticLayerModel(rolling=True)
    assert [jazzy.interpret(int(v)) for v in occ] == [0, 2, 99, 195, 248, 251, 254, 255]
    assert [rolling.interpret(int(v)) for v in occ] == [0, 2, 99, 195, 248, 253, 254, 255]


def _run(repeat_s: float, layer_period_ds: int = 10, layer_phase_ds: int = 9, join_ds: int = 0):
    """20 s of costmaps at 5 Hz (time in tenths of a second, so no float drift), full grids
    every 5 s, obstacles appearing just after full grids; the layer runs updateBounds every
    ``layer_period_ds`` and subscribes at ``join_ds``. Returns the tenths of a second in which
    its costmap differs from what it should hold."""
    stream = GridStream(full_period_s=5.0, max_update_fraction=0.5, repeat_s=repeat_s)
    layer = StaticLayerModel()
    costs = np.zeros(GRID.shape, np.uint8)
    last_grid = None  # transient-local: what a late map subscription gets
    stale = []
    for ds in range(0, 200):
        if ds == join_ds and last_grid is not None:
            layer.incoming_map(last_grid)  # history of the map topic only; updates volatile
        if ds % 2 == 0:
            if ds in (12, 52, 152):  # right after the first, second and fourth full grids
                costs = costs.copy()
                costs[ds // 10 : ds // 10 + 3, 5 : 5 + ds // 10] = LETHAL
            occ = cost_to_occupancy(costs)
            kind, window = stream.step(GRID, occ, ds / 10)
            if kind == "full":
                raw = serialize(occupancy_grid(GRID, occ, ds / 10, "map"), GRID_T)
                last_grid = deserialize(raw, GRID_T)
                if ds >= join_ds:
                    layer.incoming_map(last_grid)
            elif kind in ("update", "repeat") and ds >= join_ds:
                raw = serialize(grid_update(occ, window, ds / 10, "map"), UPDATE_T)
                layer.incoming_update(deserialize(raw, UPDATE_T))
        if ds % layer_period_ds == layer_phase_ds:
            layer.update_bounds()
        if ds >= join_ds and (layer.costmap is None or not np.array_equal(layer.costmap, costs)):
            stale.append(ds)
    return stale


def test_an_update_after_a_full_grid_is_lost_without_the_repeat():
    """The model's point: the update at 5.2 s is applied, then overwritten at 5.9 s by the
    full grid of 5.0 s, and nothing restores it until the full grid of 10 s is applied."""
    stale = _run(repeat_s=0.0)
    assert [ds for ds in stale if ds < 50] == []  # the first grid is processed at once
    assert set(range(59, 109)) <= set(stale)  # 5 s without the obstacle of 5.2 s


@pytest.mark.parametrize("period_ds, phase_ds", [(10, 9), (10, 1), (5, 3), (20, 13), (20, 5)])
def test_the_repeated_update_restores_it_within_a_tick(period_ds, phase_ds):
    """With repeat_s = 1 s: once the layer has applied a buffered full grid, the next costmap
    tick (0.2 s) sends the update again when the layer runs at least once a second, and a
    repeat comes within 1 s when it runs slower (0.5 Hz)."""
    stale = _run(repeat_s=1.0, layer_period_ds=period_ds, layer_phase_ds=phase_ds)
    bound = 2 if period_ds <= 10 else 10  # tenths of a second
    runs = np.split(np.array(stale), np.flatnonzero(np.diff(stale) > 1) + 1) if stale else []
    assert all(len(run) <= bound for run in runs), runs
    assert len(stale) <= 3 * bound  # three obstacles, each restored at once


def test_a_late_layer_gets_the_last_full_grid_and_the_next_repeat():
    """Joining at 7.3 s: the last full grid (5.0 s, transient-local) lacks the obstacle of 5.2 s
    and no update history comes (volatile); the periodic repeat brings it within 1 s. Without
    the repeat the layer waits for the full grid of 10 s and its updateBounds (10.9 s)."""
    stale = _run(repeat_s=1.0, join_ds=73)
    assert stale and min(stale) == 73 and max(s for s in stale if s < 100) <= 82
    assert _run(repeat_s=0.0, join_ds=73)[:36] == list(range(73, 109))
