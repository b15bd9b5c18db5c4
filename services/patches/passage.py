"""Does a region close a passage? The test behind navpatch-plus's route-critical evidence (ours).

A false ADD/EXTEND patch across the only doorway stops the robot for its whole lifetime, and a
false REMOVE in a doorway-shaped gap drives it into something solid; a patch in open floor costs
at most a detour. So a region is *route-critical* when, treated as an obstacle, it splits the
free space around it: within a window of ``margin_m`` around the region, the static map's
obstacles and the region are both grown by the robot's radius (space narrower than the robot is
no passage), and the free components that reach the window's border are counted with and
without the region. More components with it means it closes a passage (and a REMOVE there opens
one). The planner's route is not known to the patch stage; a passage is the local proxy for it.
Components smaller than the robot's disc are ignored, and pockets that do not reach the border
(a region against a wall's corner) do not count, so a cone beside a wall is not critical.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from navpatch.shared.grid import GridSpec, Region


@dataclass(frozen=True, eq=False)
class StaticBlocked:
    """The static map's blocked cells (lethal or unknown) on its grid."""

    grid: GridSpec
    blocked: np.ndarray  # (height, width) bool


def _disc(radius_cells: int) -> np.ndarray:
    d = 2 * radius_cells + 1
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))


def _border_components(free: np.ndarray, min_cells: int) -> int:
    """Free 8-connected components of at least ``min_cells`` that touch the window's border."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(free.astype(np.uint8), connectivity=8)
    border = np.zeros(n, dtype=bool)
    for edge in (labels[0], labels[-1], labels[:, 0], labels[:, -1]):
        border[np.unique(edge)] = True
    big = stats[:, cv2.CC_STAT_AREA] >= min_cells
    return int(np.count_nonzero(border[1:] & big[1:]))


def closes_passage(
    region: Region, static: StaticBlocked, robot_radius_m: float, margin_m: float
) -> bool:
    """Whether ``region``, as an obstacle, splits the free space around it (see module doc)."""
    grid = static.grid
    rows, cols = grid.region_indices(region)
    if rows.size == 0:
        return False
    res = grid.resolution_m
    r = max(1, round(robot_radius_m / res))
    m = round(margin_m / res) + r
    r0, r1 = max(0, rows.min() - m), min(grid.height, rows.max() + m + 1)
    c0, c1 = max(0, cols.min() - m), min(grid.width, cols.max() + m + 1)
    blocked = static.blocked[r0:r1, c0:c1].astype(np.uint8)
    mine = np.zeros_like(blocked)
    mine[rows - r0, cols - c0] = 1
    disc = _disc(r)
    free = cv2.dilate(blocked, disc) == 0
    with_region = free & (cv2.dilate(mine, disc) == 0)
    min_cells = int(np.pi * r * r)
    return _border_components(with_region, min_cells) > _border_components(free, min_cells)
