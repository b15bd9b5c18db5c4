"""The online LiDAR obstacle layer: mark what the scan hits, clear what its rays cross, decay.

It behaves like Nav2's ObstacleLayer with the decay of STVL (the layer the paper runs):

* only points whose map-frame height lies in [obstacle_min_height_m, obstacle_max_height_m]
  take part, for marking and for clearing alike (Nav2's observation buffers drop the others
  before either). A ground return or a ceiling return says nothing about the 2D cells its ray
  passes over, since the ray runs above or below the obstacles there.
* clearing: a ray from the sensor's cell to each point's cell, cut at raytrace_max_range_m,
  clears every cell it crosses except the endpoint. Rays go cell to cell (8-connected
  Bresenham, as Nav2's raytraceLine), so points that share an endpoint cell share one ray: a
  scan of 20k wall and object returns becomes a few thousand rays, drawn by one compiled loop
  into a window around the sensor (``rays``: OpenCV's 8-connected line, cell for cell).
* marking, after clearing (so a cell hit in this scan survives the rays of this scan): a point
  within obstacle_max_range_m (horizontal distance) stamps its cell with the scan's time.
* decay: ``costs(stamp)`` is LETHAL 254 where a cell was last marked within obstacle_decay_s of
  ``stamp``, FREE 0 elsewhere. All times are sensor time carried by the scans.

Updates also remember the bounding box of what they marked, so that a query looks only at the
window where live marks can be, which is what keeps fusion fast on a large map.
"""

from __future__ import annotations

import sys

import numpy as np

from navpatch.shared.grid import GridSpec
from navpatch.shared.schemas import MAP_LIMIT_M

from .config import FusionConfig
from .rays import draw_rays

LETHAL = 254
Box = tuple[int, int, int, int]  # (row0, row1, col0, col1), half-open


class ObstacleLayer:
    """Last-seen times of LiDAR obstacle marks on a costmap grid."""

    def __init__(self, grid: GridSpec, config: FusionConfig) -> None:
        self.grid = grid
        self.config = config
        self.last_seen = np.full(grid.shape, -np.inf, dtype=np.float64)
        self._boxes: list[tuple[float, Box]] = []  # (stamp, box) of recent marking updates
        self._latest_stamp = -np.inf
        self._pruned_stamp = -np.inf  # newest stamp among boxes dropped from _boxes

    # updating --------------------------------------------------------------------------------

    def update(self, points_map: np.ndarray, sensor_origin_xy: np.ndarray, stamp: float) -> None:
        """Fold one scan (points in the map frame, sensor position, sensor time) into the layer."""
        pts = np.asarray(points_map, dtype=np.float64).reshape(-1, 3)
        origin = np.asarray(sensor_origin_xy, dtype=np.float64).reshape(-1)[:2]
        stamp = float(stamp)
        # beyond the map limit the cell indices below would overflow int64 (NaN fails too)
        if not ((np.abs(origin) <= 2 * MAP_LIMIT_M).all() and np.isfinite(stamp)):
            raise ValueError("sensor origin must lie within the map limit and stamp be finite")
        cfg, grid = self.config, self.grid
        z = pts[:, 2]
        used = (z >= cfg.obstacle_min_height_m) & (z <= cfg.obstacle_max_height_m)
        used &= (np.abs(pts[:, :2]) <= 2 * MAP_LIMIT_M).all(axis=1)
        # positions in cells from the grid's corner, and offsets from the sensor
        res = grid.resolution_m
        x = (pts[used, 0] - grid.origin_x_m) / res
        y = (pts[used, 1] - grid.origin_y_m) / res
        ox, oy = (origin[0] - grid.origin_x_m) / res, (origin[1] - grid.origin_y_m) / res
        dx, dy = x - ox, y - oy
        d2 = dx * dx + dy * dy

        # 1. clear along the rays, cut at the raytrace range
        self._clear_rays(ox, oy, dx, dy, d2, stamp)

        # 2. mark the hits within the obstacle range
        near = d2 < (cfg.obstacle_max_range_m / res) ** 2
        cols = np.floor(x[near]).astype(np.int64)
        rows = np.floor(y[near]).astype(np.int64)
        inside = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
        rows, cols = rows[inside], cols[inside]
        if rows.size:
            flat = rows * grid.width + cols
            seen = self.last_seen.reshape(-1)
            seen[flat] = np.maximum(seen[flat], stamp)
            box = (int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1)
            self._boxes.append((stamp, box))
        self._latest_stamp = max(self._latest_stamp, stamp)
        self._prune_boxes()

    def _clear_rays(
        self,
        ox: float,
        oy: float,
        dx: np.ndarray,
        dy: np.ndarray,
        d2: np.ndarray,
        stamp: float,
    ) -> None:
        """Clear the cells of the rays from the sensor's cell to each point's cell, end excluded.

        (ox, oy): sensor in cells from the grid corner; (dx, dy): points from the sensor, in
        cells; d2: their squared lengths.
        """
        if dx.size == 0:
            return
        reach = self.config.raytrace_max_range_m / self.grid.resolution_m
        far = d2 > reach * reach
        if far.any():
            scale = reach / np.sqrt(d2[far])
            dx, dy = dx.copy(), dy.copy()
            dx[far] *= scale
            dy[far] *= scale
        r0, c0 = int(np.floor(oy)), int(np.floor(ox))
        end_r = np.floor(oy + dy).astype(np.int64) - r0
        end_c = np.floor(ox + dx).astype(np.int64) - c0

        # a window around the sensor's cell and every endpoint, in cell offsets from the sensor
        lo_r, hi_r = min(int(end_r.min()), 0), max(int(end_r.max()), 0)
        lo_c, hi_c = min(int(end_c.min()), 0), max(int(end_c.max()), 0)
        shape = (hi_r - lo_r + 1, hi_c - lo_c + 1)

        # one ray per distinct endpoint cell
        ends = np.zeros(shape, dtype=np.uint8)
        ends[end_r - lo_r, end_c - lo_c] = 1
        end_r, end_c = np.nonzero(ends)
        dr, dc = end_r + lo_r, end_c + lo_c
        n = np.maximum(np.abs(dr), np.abs(dc))
        dr, dc, n = dr[n > 0], dc[n > 0], n[n > 0]
        if n.size == 0:
            return
        # the ray's last cell before its endpoint: step n-1 of its n steps (8-connected)
        last_r = (2 * (n - 1) * dr + n) // (2 * n)
        last_c = (2 * (n - 1) * dc + n) // (2 * n)
        drawn = np.zeros(shape, dtype=np.uint8)
        draw_rays(drawn, -lo_r, -lo_c, last_r - lo_r, last_c - lo_c)  # cv2's LINE_8 cells

        # the window's part inside the grid
        h, w = self.grid.shape
        gr0, gr1 = max(r0 + lo_r, 0), min(r0 + hi_r + 1, h)
        gc0, gc1 = max(c0 + lo_c, 0), min(c0 + hi_c + 1, w)
        if gr0 >= gr1 or gc0 >= gc1:
            return
        drawn = drawn[gr0 - r0 - lo_r : gr1 - r0 - lo_r, gc0 - c0 - lo_c : gc1 - c0 - lo_c]
        seen = self.last_seen[gr0:gr1, gc0:gc1]
        # a scan older than a cell's mark does not clear it (out-of-order scans)
        seen[(drawn > 0) & (seen <= stamp)] = -np.inf

    def _prune_boxes(self) -> None:
        """Forget boxes whose marks have decayed a full decay period before the newest stamp.

        The spare period keeps queries stamped a little before the newest scan (a publish
        timer lagging the LiDAR) off the slow full-grid path of ``live_window``.
        """
        horizon = self._latest_stamp - 2.0 * self.config.obstacle_decay_s
        old = [s for s, _ in self._boxes if s < horizon]
        if old:
            self._pruned_stamp = max(self._pruned_stamp, *old)
            self._boxes = [(s, b) for s, b in self._boxes if s >= horizon]

    # reading ---------------------------------------------------------------------------------

    def _threshold(self, stamp: float) -> float:
        """Oldest last-seen time still live at ``stamp`` (never -inf: cleared cells are -inf)."""
        return max(float(stamp) - self.config.obstacle_decay_s, -sys.float_info.max)

    def live_window(self, stamp: float) -> tuple[Box, np.ndarray] | None:
        """(box, mask): where marks live at ``stamp`` can be, and which cells of it are live.

        None when no cell can be live. The mask is a fresh boolean array the caller may change.
        """
        threshold = self._threshold(stamp)
        if threshold <= self._pruned_stamp:
            box: Box | None = (0, self.grid.height, 0, self.grid.width)  # pruned marks may live
        else:
            recent = [b for s, b in self._boxes if s >= threshold]
            box = None
            if recent:
                r0, r1, c0, c1 = zip(*recent, strict=True)
                box = (min(r0), max(r1), min(c0), max(c1))
        if box is None:
            return None
        r0, r1, c0, c1 = box
        return box, self.last_seen[r0:r1, c0:c1] >= threshold

    def costs(self, stamp: float) -> np.ndarray:
        """The layer as Nav2 costs at ``stamp``: LETHAL 254 where live, FREE 0 elsewhere."""
        out = np.zeros(self.grid.shape, dtype=np.uint8)
        live = self.live_window(stamp)
        if live is not None:
            (r0, r1, c0, c1), mask = live
            out[r0:r1, c0:c1][mask] = LETHAL
        return out
