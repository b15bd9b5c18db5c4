"""The corrected costmap for Nav2: full grids, update windows, the keepout mask and its info.

* ``occupancy_grid`` / ``grid_update``: ``nav_msgs/OccupancyGrid`` and
  ``map_msgs/OccupancyGridUpdate`` of OccupancyGrid values (Nav2's cost-to-occupancy table,
  ``services/bridge/convert``); row ``r`` is y, column ``c`` is x, as in ``GridSpec``.
* ``GridStream`` decides, costmap by costmap, between a full grid and an update. An update's
  window is the bounding box of every cell that differs from the last full grid, grown by the
  previous update's window: each update holds every cell changed since the last full grid, so
  applying updates in order is exact, and any one of them on top of that full grid is the
  current map. A full grid goes out first, when the grid's geometry changes, when the window
  would cover more than ``max_update_fraction`` of the grid, and every ``full_period_s`` of
  sensor time.
* Why the cumulative update is sent again ("repeat"): Nav2's StaticLayer (static_layer.cpp,
  Humble to Rolling) subscribes to ``<map>_updates`` volatile, applies an update at once, but
  buffers every full grid after its first until its next ``updateBounds``; an update that lands
  in between is overwritten by that older full grid and, with no further change, stays lost
  until the next full grid. So while the cumulative window is not empty and nothing changes,
  the same update goes out again on every costmap for ``repeat_s`` after a full grid, and every
  ``repeat_s`` after that (also what a layer that joins late, and gets no update history, needs).
* ``keepout_mask``: for Nav2's keepout filter (applied after every layer, never inflated), ADD and
  EXTEND patch cells 100 and every other cell -1 ("do not touch"); REMOVE cannot be expressed as
  a mask because Nav2's layers combine by maximum.
* ``filter_info``: its ``nav2_msgs/CostmapFilterInfo`` (type 0 keepout, base 0, multiplier 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from navpatch.services.bridge.convert import OCC_OCCUPIED, OCC_UNKNOWN
from navpatch.shared.grid import GridSpec
from navpatch.shared.messages import PatchSet
from navpatch.shared.schemas import Action

from .types import build, header, to_time

KEEPOUT_FILTER_TYPE = 0


def _origin(grid: GridSpec) -> Any:
    return build(
        "geometry_msgs/msg/Pose",
        position=build("geometry_msgs/msg/Point", x=grid.origin_x_m, y=grid.origin_y_m, z=0.0),
        orientation=build("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0),
    )


def occupancy_grid(grid: GridSpec, occupancy: np.ndarray, stamp_s: float, frame_id: str) -> Any:
    """``nav_msgs/OccupancyGrid`` of int8 OccupancyGrid values laid out on ``grid``."""
    occ = np.ascontiguousarray(occupancy, dtype=np.int8)
    if occ.shape != grid.shape:
        raise ValueError(f"occupancy {occ.shape} does not match grid {grid.shape}")
    info = build(
        "nav_msgs/msg/MapMetaData",
        map_load_time=to_time(stamp_s),
        resolution=float(grid.resolution_m),
        width=grid.width,
        height=grid.height,
        origin=_origin(grid),
    )
    return build(
        "nav_msgs/msg/OccupancyGrid",
        header=header(stamp_s, frame_id),
        info=info,
        data=occ.ravel(),
    )


def grid_update(
    occupancy: np.ndarray, window: tuple[int, int, int, int], stamp_s: float, frame_id: str
) -> Any:
    """``map_msgs/OccupancyGridUpdate`` of the window ``(x, y, width, height)`` in cells."""
    x, y, w, h = window
    data = np.ascontiguousarray(occupancy[y : y + h, x : x + w], dtype=np.int8)
    return build(
        "map_msgs/msg/OccupancyGridUpdate",
        header=header(stamp_s, frame_id),
        x=x,
        y=y,
        width=w,
        height=h,
        data=data.ravel(),
    )


def apply_update(occupancy: np.ndarray, update: Any) -> np.ndarray:
    """What a subscriber does with an update (Nav2's static layer): the window overwritten."""
    out = np.array(occupancy, dtype=np.int8, copy=True)
    x, y, w, h = int(update.x), int(update.y), int(update.width), int(update.height)
    out[y : y + h, x : x + w] = np.asarray(update.data, dtype=np.int8).reshape(h, w)
    return out


def grid_from_msg(msg: Any) -> tuple[GridSpec, np.ndarray]:
    """(GridSpec, int8 values) of a ``nav_msgs/OccupancyGrid``."""
    info = msg.info
    grid = GridSpec(
        msg.header.frame_id or "map",
        float(info.resolution),
        float(info.origin.position.x),
        float(info.origin.position.y),
        int(info.width),
        int(info.height),
    )
    data = np.asarray(msg.data, dtype=np.int8)
    if data.size != grid.width * grid.height:
        raise ValueError(f"grid data has {data.size} cells, {grid.width}x{grid.height} expected")
    return grid, data.reshape(grid.shape)


def changed_window(a: np.ndarray, b: np.ndarray) -> tuple[int, int, int, int] | None:
    """Bounding box ``(x, y, width, height)`` of the cells where ``a`` and ``b`` differ."""
    diff = a != b
    rows = np.flatnonzero(diff.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(diff.any(axis=0))
    return int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)


def union(
    a: tuple[int, int, int, int] | None, b: tuple[int, int, int, int] | None
) -> tuple[int, int, int, int] | None:
    if a is None or b is None:
        return a or b
    x0, y0 = min(a[0], b[0]), min(a[1], b[1])
    x1, y1 = max(a[0] + a[2], b[0] + b[2]), max(a[1] + a[3], b[1] + b[3])
    return x0, y0, x1 - x0, y1 - y0


@dataclass
class GridStream:
    """Full grids and cumulative update windows for one costmap topic (see module doc)."""

    full_period_s: float = 5.0
    max_update_fraction: float = 0.5
    updates: bool = True
    repeat_s: float = 1.0
    _grid: GridSpec | None = None
    _full: np.ndarray | None = field(default=None, repr=False)
    _full_stamp: float = 0.0
    _window: tuple[int, int, int, int] | None = None
    _last: np.ndarray | None = field(default=None, repr=False)
    _sent_stamp: float = 0.0

    def step(
        self, grid: GridSpec, occupancy: np.ndarray, stamp_s: float
    ) -> tuple[str, tuple[int, int, int, int] | None]:
        """``("full", None)``, ``("update", window)``, ``("repeat", window)`` (the last update
        again, nothing changed) or ``("none", None)`` for this costmap."""
        if (
            not self.updates
            or self._full is None
            or grid != self._grid
            or stamp_s - self._full_stamp >= self.full_period_s
            or stamp_s < self._full_stamp
        ):
            return self._take_full(grid, occupancy, stamp_s)
        if self._last is not None and np.array_equal(self._last, occupancy):
            if self._window is not None and self._repeat_due(stamp_s):
                self._sent_stamp = stamp_s
                return "repeat", self._window
            return "none", None  # the same values as the last message sent
        window = union(self._window, changed_window(self._full, occupancy))
        if window is None:
            return "none", None
        if window[2] * window[3] > self.max_update_fraction * grid.width * grid.height:
            return self._take_full(grid, occupancy, stamp_s)
        self._window = window
        self._last = np.array(occupancy, dtype=np.int8, copy=True)
        self._sent_stamp = stamp_s
        return "update", window

    def _repeat_due(self, stamp_s: float) -> bool:
        if self.repeat_s <= 0:
            return False
        after_full = stamp_s - self._full_stamp <= self.repeat_s
        return after_full or stamp_s - self._sent_stamp >= self.repeat_s

    def _take_full(self, grid: GridSpec, occupancy: np.ndarray, stamp_s: float):
        self._grid = grid
        self._full = np.array(occupancy, dtype=np.int8, copy=True)
        self._last = self._full
        self._full_stamp = stamp_s
        self._window = None
        return "full", None


def keepout_mask(grid: GridSpec, patches: PatchSet | None) -> np.ndarray:
    """Keepout filter mask on ``grid``: ADD and EXTEND cells 100, every other cell -1."""
    mask = np.full(grid.shape, OCC_UNKNOWN, dtype=np.int8)
    for patch in patches.patches if patches else []:
        if patch.action in (Action.ADD, Action.EXTEND):
            rows, cols = grid.region_indices(patch.region.to_region())
            mask[rows, cols] = OCC_OCCUPIED
    return mask


def filter_info(mask_topic: str, stamp_s: float, frame_id: str) -> Any:
    """``nav2_msgs/CostmapFilterInfo`` of a keepout mask: type 0, base 0, multiplier 1."""
    return build(
        "nav2_msgs/msg/CostmapFilterInfo",
        header=header(stamp_s, frame_id),
        type=KEEPOUT_FILTER_TYPE,
        filter_mask_topic=mask_topic,
        base=0.0,
        multiplier=1.0,
    )
