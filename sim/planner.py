"""Global planner: a minimum-cost grid path on the corrected costmap, in configuration space.

Over 300 lines because ``GlobalPlanner``'s search, corridor and escape share one cost map.

The paper plans with Hybrid A* on a 0.05 m costmap inflated only 0.05 m (SPEC), with the
footprint checked by the planner. We approximate with ``skimage.graph.MCP_Geometric`` (Dijkstra
on the 8-connected grid, diagonal steps weighted by their length) on a traversal-cost array:

* obstacle cells: LETHAL 254 and UNKNOWN 255 (``unknown_is_obstacle``); INSCRIBED 253 only with
  ``inscribed_is_obstacle``. By default a 253 cell is not an obstacle but costs
  ``inscribed_cost`` instead of 1: it is the costmap's 0.05 m inflation, which the dilation
  below covers.
* configuration space: a cell is impassable when its centre lies closer than
  ``inscribed_radius_m`` (half the robot's width) to an obstacle cell's edge (exact Euclidean
  distance transform, ``cv2.distanceTransform``, i.e. a disc dilation). A gap of 0.55 m between
  two walls is passable, one of 0.50 m is not: the 0.50 m wide robot does not squeeze through.
  The circle ignores the footprint's length: turning in place, its corners reach 0.44 m.
* cost per cell length: 1, plus ``soft_cost_weight`` * value / 252 on a soft cell, plus a
  quadratic clearance ramp from ``clearance_weight`` at the inscribed radius to 0 at
  ``clearance_radius_m``, so that paths keep room for the corners and for corner cutting.

Speed: a full Dijkstra over 240 x 200 cells takes about 25 ms. The search is guided by a coarse
search on blocks of ``coarse_factor`` cells, each as cheap as its cheapest cell: a fine path
implies a coarse one (its cells fall in the same or neighbouring blocks), so an impossible coarse
search proves that no path exists. The fine search then runs inside a corridor around the coarse
path, and over the whole grid only when the corridor holds no path.

A start inside the dilated obstacles (a patch just appeared around the robot) escapes to the
nearest free cell; a goal inside them moves to the nearest free cell within
``goal_snap_radius_m``. The grid path is then shortened by straight segments that never enter a
cell more expensive than the dearest cell of the stretch they replace, so shortcutting never
brings the path closer to an obstacle than it already came there.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from skimage.graph import MCP_Geometric

from navpatch.shared.grid import GridSpec
from navpatch.shared.messages import Costmap

from .navconfig import NavConfig

INSCRIBED, LETHAL, UNKNOWN = 253, 254, 255


def cell_cost_table(config: NavConfig) -> np.ndarray:
    """Cost per cell length of each of the 256 costmap values, before clearance; inf marks an
    obstacle (a seed of the dilation)."""
    table = np.ones(256)
    table[1:INSCRIBED] += config.soft_cost_weight * np.arange(1, INSCRIBED) / 252.0
    table[INSCRIBED] = np.inf if config.inscribed_is_obstacle else config.inscribed_cost
    table[LETHAL] = np.inf
    if config.unknown_is_obstacle:
        table[UNKNOWN] = np.inf
    return table


def obstacle_mask(data: np.ndarray, config: NavConfig) -> np.ndarray:
    """Cells the robot body may not touch: the seeds of the configuration-space dilation."""
    return np.isinf(cell_cost_table(config))[data]


def traversal_costs(data: np.ndarray, resolution_m: float, config: NavConfig) -> np.ndarray:
    """Cost per cell length of moving the robot centre through each cell; inf is impassable."""
    table, data = cell_cost_table(config), np.asarray(data, dtype=np.uint8)
    costs = table[data]
    free = np.isfinite(table).astype(np.uint8)[data]
    if free.all():
        return costs
    # distance from each cell centre to the nearest obstacle cell centre, in cells
    centre = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    r_in, r_clear = config.inscribed_radius_m, config.clearance_radius_m
    blocked = centre < (r_in + 0.5 * resolution_m) / resolution_m  # edge closer than r_in
    if r_clear > r_in and config.clearance_weight > 0:
        # ramp = clip((r_clear - edge) / (r_clear - r_in), 0, 1), edge = centre - res / 2
        scale = resolution_m / (r_clear - r_in)
        ramp = centre * np.float32(-scale)
        ramp += np.float32((r_clear + 0.5 * resolution_m) / (r_clear - r_in))
        np.clip(ramp, 0.0, 1.0, out=ramp)
        np.square(ramp, out=ramp)
        costs += config.clearance_weight * ramp
    costs[blocked] = np.inf
    return costs


@dataclass
class TraversalMap:
    """Traversal costs of one costmap content, with the searches built on it (cached)."""

    grid: GridSpec
    data: np.ndarray
    costs: np.ndarray
    obstacle: np.ndarray  # the cells the footprint may not touch (LETHAL, UNKNOWN)
    _mcp: dict = field(default_factory=dict, repr=False)

    def full_mcp(self) -> MCP_Geometric:
        if "full" not in self._mcp:
            self._mcp["full"] = MCP_Geometric(self.costs)
        return self._mcp["full"]

    def coarse(self, k: int) -> tuple[np.ndarray, MCP_Geometric]:
        """Block costs (each block as cheap as its cheapest cell) and their search."""
        if k not in self._mcp:
            # a k x k minimum filter anchored at its corner, sampled every k cells; outside
            # the grid counts as impassable
            ones = np.ones((k, k), np.uint8)
            low = cv2.erode(
                self.costs, ones, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=np.inf
            )
            blocks = np.ascontiguousarray(low[::k, ::k])
            self._mcp[k] = (blocks, MCP_Geometric(blocks))
        return self._mcp[k]


@dataclass
class PlanStats:
    """Diagnostics of the last ``plan`` call (wall time is for reporting only)."""

    ms: float = 0.0
    escaped: bool = False
    goal_snapped: bool = False
    fallback_full_search: bool = False
    cached_costs: bool = False
    n_vertices: int = 0


def _search(mcp: MCP_Geometric, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray | None:
    cumulative, _ = mcp.find_costs([start], [goal])
    if not np.isfinite(cumulative[goal]):
        return None
    return np.asarray(mcp.traceback(goal), dtype=np.int64)


def shortcut(cells: np.ndarray, costs: np.ndarray, max_cells: int) -> np.ndarray:
    """Replace runs of a grid path by straight segments of at most ``max_cells`` path steps
    whose sampled cells cost no more than the dearest cell of the run they replace."""
    n = len(cells)
    if n <= 2 or max_cells < 2:
        return cells
    width, flat = costs.shape[1], costs.ravel()
    path_costs = flat[cells[:, 0] * width + cells[:, 1]]
    pos = cells.astype(np.float64)
    t = np.linspace(0.0, 1.0, max_cells + 2)[None, :, None]  # >= 1 sample per cell crossed
    keep, i = [0], 0
    while i < n - 1:
        j_end = min(n - 1, i + max_cells)
        allowed = np.maximum.accumulate(path_costs[i : j_end + 1])[1:]
        pts = np.rint(pos[i] + (pos[i + 1 : j_end + 1] - pos[i])[:, None, :] * t).astype(np.intp)
        ok = flat[pts[..., 0] * width + pts[..., 1]].max(axis=1) <= allowed
        ok[0] = True  # a neighbour is always reachable, as the search found it
        bad = np.flatnonzero(~ok)
        i += int(bad[0]) if bad.size else j_end - i
        keep.append(i)
    return cells[keep]


class GlobalPlanner:
    """Plans world paths on costmaps; caches traversal costs by costmap content."""

    def __init__(self, config: NavConfig | None = None) -> None:
        self.config = config or NavConfig()
        self.stats = PlanStats()
        self._cache_key: tuple | None = None
        self._cache: TraversalMap | None = None

    def traversal(self, costmap: Costmap) -> TraversalMap:
        """The traversal map of a costmap, reused while its grid and data are unchanged."""
        key = (costmap.grid, hash(costmap.data.tobytes()))
        self.stats.cached_costs = key == self._cache_key
        if not self.stats.cached_costs:
            data = costmap.data.copy()
            costs = traversal_costs(data, costmap.grid.resolution_m, self.config)
            obstacle = obstacle_mask(data, self.config)
            self._cache_key = key
            self._cache = TraversalMap(costmap.grid, data, costs, obstacle)
        return self._cache

    def plan(self, costmap: Costmap, start_xy, goal_xy) -> np.ndarray | None:
        """An (N, 2) world path from start to goal (first point the start), or None."""
        t0 = time.perf_counter()
        self.stats = PlanStats()
        path = self._plan(costmap, np.asarray(start_xy, float), np.asarray(goal_xy, float))
        self.stats.ms = (time.perf_counter() - t0) * 1e3
        self.stats.n_vertices = 0 if path is None else len(path)
        return path

    def _plan(self, costmap: Costmap, start_xy: np.ndarray, goal_xy: np.ndarray):
        tm = self.traversal(costmap)
        grid, cfg = tm.grid, self.config
        start, goal = self._cell(grid, start_xy), self._cell(grid, goal_xy)
        if start is None or goal is None:
            return None
        # 1. escape from inside the dilated obstacles
        head = np.zeros((0, 2), np.int64)
        if not np.isfinite(tm.costs[start]):
            head = self._escape(tm, start)
            if head is None:
                return None
            self.stats.escaped = True
            start = (int(head[-1, 0]), int(head[-1, 1]))
        # 2. a goal inside them moves to the nearest free cell
        snapped = not np.isfinite(tm.costs[goal])
        if snapped:
            goal = self._nearest_free(tm.costs, goal, cfg.goal_snap_radius_m / grid.resolution_m)
            if goal is None:
                return None
            self.stats.goal_snapped = True
        # 3. search, 4. shortcut
        cells = self._guided_search(tm, start, goal)
        if cells is None:
            return None
        cells = shortcut(cells, tm.costs, int(cfg.shortcut_max_m / grid.resolution_m))
        cells = np.concatenate([head[:-1], cells]) if len(head) else cells
        origin = np.array([grid.origin_x_m, grid.origin_y_m])
        world = origin + (cells[:, ::-1] + 0.5) * grid.resolution_m  # (row, col) -> (x, y)
        world[0] = start_xy
        if not snapped:
            world[-1] = goal_xy
        if len(world) == 1:
            world = np.vstack([world, world[-1:]])
        return world

    @staticmethod
    def _cell(grid: GridSpec, xy: np.ndarray) -> tuple[int, int] | None:
        if not np.isfinite(xy).all():
            return None
        rows, cols = grid.world_to_cell(xy)
        r, c = int(rows[0]), int(cols[0])
        return (r, c) if 0 <= r < grid.height and 0 <= c < grid.width else None

    def _guided_search(self, tm: TraversalMap, start, goal) -> np.ndarray | None:
        k = self.config.coarse_factor
        if k > 1:
            _, coarse_mcp = tm.coarse(k)
            coarse = _search(
                coarse_mcp, (start[0] // k, start[1] // k), (goal[0] // k, goal[1] // k)
            )
            if coarse is None:
                return None  # no coarse path: provably no fine path
            window, r0, c0 = self._corridor_window(tm, coarse)
            local = _search(
                MCP_Geometric(window), (start[0] - r0, start[1] - c0), (goal[0] - r0, goal[1] - c0)
            )
            if local is not None:
                return local + np.array([r0, c0])
            self.stats.fallback_full_search = True
        return _search(tm.full_mcp(), start, goal)

    def _corridor_window(self, tm: TraversalMap, blocks: np.ndarray):
        """Costs inside the dilated coarse blocks (inf elsewhere), cropped to their box."""
        k, shape = self.config.coarse_factor, tm.costs.shape
        margin = math.ceil(self.config.corridor_margin_m / (tm.grid.resolution_m * k))
        lo = np.maximum(blocks.min(axis=0) - margin, 0)
        hi = np.minimum(blocks.max(axis=0) + margin + 1, -(-np.array(shape) // k))
        mask = np.zeros(hi - lo, np.uint8)
        mask[blocks[:, 0] - lo[0], blocks[:, 1] - lo[1]] = 1
        if margin:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1,) * 2)
            mask = cv2.dilate(mask, kernel)
        r0, c0 = lo * k
        fine = np.repeat(np.repeat(mask, k, 0), k, 1)[: shape[0] - r0, : shape[1] - c0]
        costs = tm.costs[r0 : r0 + fine.shape[0], c0 : c0 + fine.shape[1]]
        return np.where(fine > 0, costs, np.inf), int(r0), int(c0)

    def _escape(self, tm: TraversalMap, start: tuple[int, int]) -> np.ndarray | None:
        """Cells from the start to the nearest free cell, crossing lethal cells only dearly."""
        rad = math.ceil(self.config.escape_radius_m / tm.grid.resolution_m)
        r0, c0 = max(0, start[0] - rad), max(0, start[1] - rad)
        r1, c1 = start[0] + rad + 1, start[1] + rad + 1
        free = np.isfinite(tm.costs[r0:r1, c0:c1])
        if not free.any():
            return None
        window = np.where(tm.obstacle[r0:r1, c0:c1], self.config.escape_obstacle_cost, 1.0)
        ends = np.argwhere(free)
        mcp = MCP_Geometric(window)
        cumulative, _ = mcp.find_costs([(start[0] - r0, start[1] - c0)], ends, find_all_ends=False)
        reached = ends[np.isfinite(cumulative[ends[:, 0], ends[:, 1]])]
        if not len(reached):
            return None
        best = reached[np.argmin(cumulative[reached[:, 0], reached[:, 1]])]
        return np.asarray(mcp.traceback(tuple(best)), np.int64) + np.array([r0, c0])

    @staticmethod
    def _nearest_free(costs: np.ndarray, cell: tuple[int, int], radius_cells: float):
        rad = math.ceil(radius_cells)
        r0, c0 = max(0, cell[0] - rad), max(0, cell[1] - rad)
        rows, cols = np.nonzero(np.isfinite(costs[r0 : cell[0] + rad + 1, c0 : cell[1] + rad + 1]))
        if not rows.size:
            return None
        d2 = (rows + r0 - cell[0]) ** 2 + (cols + c0 - cell[1]) ** 2
        i = int(np.argmin(d2))
        return (int(rows[i] + r0), int(cols[i] + c0)) if d2[i] <= radius_cells**2 else None

    def is_blocked(self, costmap: Costmap, path: np.ndarray) -> bool:
        """Whether a world path crosses an obstacle cell (LETHAL, UNKNOWN) of the costmap."""
        path = np.asarray(path, dtype=np.float64).reshape(-1, 2)
        if len(path) < 2:
            return False
        tm = self.traversal(costmap)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        samples = np.arange(0.0, s[-1] + 1e-9, 0.5 * tm.grid.resolution_m)
        pts = np.column_stack(
            [np.interp(samples, s, path[:, 0]), np.interp(samples, s, path[:, 1])]
        )
        rows, cols = tm.grid.world_to_cell(pts)
        inside = (rows >= 0) & (rows < tm.grid.height) & (cols >= 0) & (cols < tm.grid.width)
        return bool(tm.obstacle[rows[inside], cols[inside]].any())


def plan(costmap: Costmap, start_xy, goal_xy, config: NavConfig | None = None):
    """One-shot ``GlobalPlanner(config).plan``: an (N, 2) world path or None."""
    return GlobalPlanner(config).plan(costmap, start_xy, goal_xy)
