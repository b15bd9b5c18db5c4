"""The corrected costmap for Nav2: Nav2's occupancy table cell for cell through CDR, update
windows that rebuild the map exactly (in order, and any one on top of the last full grid), the
cumulative update sent again while nothing changes, the keepout mask. How Nav2's StaticLayer
takes the stream: test_ros_static_layer."""

from __future__ import annotations

import numpy as np
import pytest

from navpatch.services.bridge.convert import cost_to_occupancy
from navpatch.services.bridge.ros.grids import (
    GridStream,
    apply_update,
    changed_window,
    filter_info,
    grid_from_msg,
    grid_update,
    keepout_mask,
    occupancy_grid,
)
from navpatch.services.bridge.ros.types import deserialize, serialize
from navpatch.shared.grid import GridSpec, Region
from navpatch.shared.messages import Patch, PatchSet, RegionMsg


def nav2_cost_to_occupancy(c: int) -> int:
    """Nav2's Costmap2DPublisher table, written out from its source, one value at a time."""
    if c == 0:
        return 0
    if c == 253:
        return 99
    if c == 254:
        return 100
    if c == 255:
        return -1
    return 1 + (97 * (c - 1)) // 251  # integer arithmetic in C++


def test_occupancy_grid_matches_nav2_table_cell_for_cell():
    costs = np.arange(256, dtype=np.uint8).reshape(16, 16)
    grid = GridSpec("map", 0.05, -2.0, 1.0, 16, 16)
    msg = occupancy_grid(grid, cost_to_occupancy(costs), 3.0, "map")
    back = deserialize(serialize(msg, "nav_msgs/msg/OccupancyGrid"), "nav_msgs/msg/OccupancyGrid")
    assert back.data.tolist() == [nav2_cost_to_occupancy(c) for c in range(256)]
    assert (back.info.width, back.info.height) == (16, 16)
    assert back.info.resolution == pytest.approx(0.05)
    assert (back.info.origin.position.x, back.info.origin.position.y) == (-2.0, 1.0)
    assert back.info.origin.orientation.w == 1.0
    assert back.header.frame_id == "map" and back.header.stamp.sec == 3
    g, data = grid_from_msg(back)
    assert (g.width, g.height, g.origin_x_m) == (16, 16, -2.0)
    assert np.array_equal(data, cost_to_occupancy(costs))  # row r is y, column c is x


def test_grid_update_window_layout():
    occ = np.arange(30, dtype=np.int8).reshape(5, 6)
    msg = grid_update(occ, (2, 1, 3, 2), 1.0, "map")
    assert (msg.x, msg.y, msg.width, msg.height) == (2, 1, 3, 2)
    assert msg.data.tolist() == [8, 9, 10, 14, 15, 16]  # rows 1..2, columns 2..4
    assert np.array_equal(apply_update(np.zeros_like(occ), msg)[1:3, 2:5], occ[1:3, 2:5])


def test_changed_window():
    a = np.zeros((4, 5), np.int8)
    b = a.copy()
    assert changed_window(a, b) is None
    b[1, 3] = 5
    b[3, 1] = -1
    assert changed_window(a, b) == (1, 1, 3, 3)


def test_grid_stream_updates_rebuild_the_map_in_order_and_each_on_the_last_full_grid():
    grid = GridSpec("map", 0.05, 0.0, 0.0, 40, 30)
    rng = np.random.default_rng(3)
    occ = np.zeros(grid.shape, np.int8)
    stream = GridStream(full_period_s=100.0, max_update_fraction=0.5)
    assert stream.step(grid, occ, 0.0) == ("full", None)
    live = occ.copy()  # a subscriber from the start
    last_full, last_update = occ.copy(), None
    for k in range(1, 30):
        occ = occ.copy()
        r, c = rng.integers(0, 25), rng.integers(0, 35)
        occ[r : r + 3, c : c + 4] = rng.choice([0, 50, 100, -1])
        if k % 7 == 0:
            occ = last_full.copy()  # back to the full grid's values: reverted cells still sent
        kind, window = stream.step(grid, occ, k * 0.2)
        if kind == "full":
            live, last_full, last_update = occ.copy(), occ.copy(), None
            continue
        if kind == "none":  # nothing changed since the last message
            assert np.array_equal(live, occ)
            continue
        msg = grid_update(occ, window, k * 0.2, "map")
        live, last_update = apply_update(live, msg), msg
        assert np.array_equal(live, occ)  # applying every update in order is exact
        alone = apply_update(last_full, last_update)  # cumulative: one update is enough
        assert np.array_equal(alone, occ)


def test_grid_stream_sends_full_grids_when_it_must():
    grid = GridSpec("map", 0.05, 0.0, 0.0, 10, 10)
    occ = np.zeros(grid.shape, np.int8)
    s = GridStream(full_period_s=5.0, max_update_fraction=0.3)
    assert s.step(grid, occ, 0.0)[0] == "full"
    assert s.step(grid, occ, 0.2) == ("none", None)  # nothing changed
    occ2 = occ.copy()
    occ2[2, 3] = 100
    assert s.step(grid, occ2, 0.4) == ("update", (3, 2, 1, 1))
    big = occ2.copy()
    big[0:6, 0:6] = 100  # 36 cells > 30% of 100: a full grid instead
    assert s.step(grid, big, 0.6)[0] == "full"
    assert s.step(grid, big, 5.7)[0] == "full"  # the period elapsed
    moved = GridSpec("map", 0.05, 1.0, 0.0, 10, 10)
    assert s.step(moved, big, 5.8)[0] == "full"  # the grid's geometry changed
    assert GridStream(updates=False).step(grid, big, 0.0)[0] == "full"
    only_full = GridStream(updates=False)
    only_full.step(grid, big, 0.0)
    assert only_full.step(grid, big, 0.2)[0] == "full"


def test_grid_stream_repeats_the_cumulative_update_after_a_full_grid_and_periodically():
    grid = GridSpec("map", 0.05, 0.0, 0.0, 10, 10)
    occ = np.zeros(grid.shape, np.int8)
    changed = occ.copy()
    changed[4, 5] = 100
    s = GridStream(full_period_s=5.0, repeat_s=1.0)
    assert s.step(grid, occ, 0.0)[0] == "full"
    assert s.step(grid, occ, 0.25) == ("none", None)  # no update yet: nothing to repeat
    assert s.step(grid, changed, 0.5) == ("update", (5, 4, 1, 1))
    # within repeat_s of the full grid: every costmap, the same window again
    assert [s.step(grid, changed, t) for t in (0.75, 1.0)] == [("repeat", (5, 4, 1, 1))] * 2
    assert s.step(grid, changed, 1.25) == ("none", None)  # 0.25 s after the last one sent
    assert s.step(grid, changed, 1.75) == ("none", None)
    assert s.step(grid, changed, 2.0) == ("repeat", (5, 4, 1, 1))  # every repeat_s after
    assert s.step(grid, changed, 2.5) == ("none", None)
    assert s.step(grid, changed, 5.0)[0] == "full"  # the window starts again from nothing
    assert s.step(grid, changed, 5.25) == ("none", None)
    off = GridStream(full_period_s=5.0, repeat_s=0.0)
    off.step(grid, occ, 0.0)
    off.step(grid, changed, 0.5)
    assert [off.step(grid, changed, t)[0] for t in (0.75, 2.0, 3.0)] == ["none"] * 3


def _patch(action: str, cells, instance_id: int) -> Patch:
    region = RegionMsg.from_region(Region.from_cells(np.array(cells), 0.05, "map"))
    mode = {"mode": "AROUND", "extent": "small"} if action == "EXTEND" else {}
    return Patch(
        instance_id=instance_id,
        category="x",
        action=action,
        region=region,
        anchor_xy=(0.0, 0.0),
        committed_at=0.0,
        updated_at=0.0,
        expires_at=20.0,
        **mode,
    )


def test_keepout_mask_marks_add_and_extend_cells_only():
    grid = GridSpec("map", 0.05, -0.1, 0.0, 6, 4)  # lattice cell (i, j) is column i + 2, row j
    ps = PatchSet(
        stamp=1.0,
        frame_id="map",
        seq=0,
        strategy="navpatch",
        patches=[
            _patch("ADD", [[0, 1]], 1),
            _patch("EXTEND", [[1, 2], [3, 3]], 2),
            _patch("REMOVE", [[2, 0]], 3),
            _patch("ADD", [[50, 50]], 4),  # outside the grid: ignored
        ],
    )
    mask = keepout_mask(grid, ps)
    expected = np.full((4, 6), -1, np.int8)
    expected[1, 2] = expected[2, 3] = expected[3, 5] = 100
    assert np.array_equal(mask, expected)
    assert (keepout_mask(grid, None) == -1).all()


def test_filter_info_is_a_keepout_with_identity_conversion():
    msg = filter_info("/navpatch/keepout_mask", 2.0, "map")
    back = deserialize(
        serialize(msg, "nav2_msgs/msg/CostmapFilterInfo"), "nav2_msgs/msg/CostmapFilterInfo"
    )
    assert (back.type, back.base, back.multiplier) == (0, 0.0, 1.0)
    assert back.filter_mask_topic == "/navpatch/keepout_mask"
    assert back.header.frame_id == "map"
