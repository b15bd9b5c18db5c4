"""Correction regions on the world lattice from a selected cluster (SPEC: region ADD/REMOVE/EXTEND).

Map-frame cluster points are projected to the ground by dropping z, then:

* ADD: the cells holding the projected points (``Region.from_points``).
* REMOVE (LiDAR only): those cells closed by a square kernel (dilate then erode, ours 3x3) and
  grown by a margin (ours 0.10 m) with a disc kernel, on a padded local raster (OpenCV).
* EXTEND: a shape around the anchor, per SPEC's "EXTEND shapes (our definitions)"; see
  ``extend_region``.

Shape rasterization rule (ours): a cell belongs to a shape when its centre lies inside the
closed shape. It is evaluated exactly on the cell centres of a local raster rather than with
``cv2.fillPoly``, whose edge rule also takes cells whose centre lies up to half a cell outside the
polygon, which would make shapes depend on their sub-cell position. Every EXTEND region also
contains the anchor cell and the object footprint (the ADD region), so a keep-out zone never
has a hole where the object itself stands (SPEC says so for BEHIND; for AROUND and ACROSS it only
matters at the cell scale), and rectangles are at least one cell wide (half-widths >= res / 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from navpatch.shared.grid import Region
from navpatch.shared.schemas import ExtendMode

_EPS = 1e-9


def ground_xy(points_map: np.ndarray) -> np.ndarray:
    """(N, 2) ground projection of (N, 3) map-frame points (z dropped)."""
    return np.asarray(points_map, dtype=np.float64).reshape(-1, 3)[:, :2]


def add_region(xy: np.ndarray, resolution_m: float) -> Region:
    """ADD: the lattice cells that hold the projected points."""
    return Region.from_points(xy, resolution_m)


def disc_kernel(radius_cells: float) -> np.ndarray:
    """uint8 kernel of the cells whose centre is within ``radius_cells`` of the middle cell."""
    half = math.floor(radius_cells + _EPS)
    off = np.arange(-half, half + 1)
    dx, dy = np.meshgrid(off, off)
    return (dx * dx + dy * dy <= radius_cells * radius_cells + _EPS).astype(np.uint8)


def remove_region(
    xy: np.ndarray, resolution_m: float, closing_cells: int, margin_m: float
) -> Region:
    """REMOVE: rasterize, close with a ``closing_cells`` square, dilate by a ``margin_m`` disc."""
    base = Region.from_points(xy, resolution_m)
    if base.is_empty:
        return base
    radius = margin_m / resolution_m
    pad = closing_cells + math.ceil(radius) + 1
    mask, i0, j0 = base.to_mask(pad)
    square = np.ones((closing_cells, closing_cells), np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, square)
    if radius > 0:
        mask = cv2.dilate(mask, disc_kernel(radius))
    return Region.from_mask(mask, i0, j0, resolution_m)


@dataclass(frozen=True)
class ExtendFrame:
    """Anchor a, object radius r_obj and robot-to-anchor direction u of an EXTEND shape."""

    anchor: np.ndarray  # (2,) centroid of the projected cluster
    r_obj_m: float  # largest distance from the anchor to a projected point
    u: np.ndarray  # (2,) unit vector from the robot position to the anchor


def extend_frame(xy: np.ndarray, robot_xy: np.ndarray, robot_yaw: float) -> ExtendFrame:
    """SPEC's a, r_obj and u. When the robot stands on the anchor (closer than 1 mm), u is the
    robot's heading (ours): the direction it faces is the best guess for "away from it"."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    a = p.mean(axis=0)
    r_obj = float(np.sqrt(((p - a) ** 2).sum(axis=1)).max())
    d = a - np.asarray(robot_xy, dtype=np.float64)
    n = float(np.hypot(d[0], d[1]))
    u = d / n if n > 1e-3 else np.array([math.cos(robot_yaw), math.sin(robot_yaw)])
    return ExtendFrame(a, r_obj, u)


def _raster(
    lo: np.ndarray, hi: np.ndarray, resolution_m: float
) -> tuple[int, int, np.ndarray, np.ndarray]:
    """Lattice origin (i0, j0) and cell-centre coordinates (X, Y) of a raster covering a box."""
    i0, j0 = (int(v) for v in np.floor(lo / resolution_m))
    i1, j1 = (int(v) for v in np.floor(hi / resolution_m))
    xs = (np.arange(i0, i1 + 1) + 0.5) * resolution_m
    ys = (np.arange(j0, j1 + 1) + 0.5) * resolution_m
    gx, gy = np.meshgrid(xs, ys)  # [row, col] = cell (i0 + col, j0 + row)
    return i0, j0, gx, gy


def disc_region(center: np.ndarray, radius_m: float, resolution_m: float) -> Region:
    """Cells whose centre is within ``radius_m`` of ``center``."""
    c = np.asarray(center, dtype=np.float64)
    i0, j0, gx, gy = _raster(c - radius_m, c + radius_m, resolution_m)
    inside = (gx - c[0]) ** 2 + (gy - c[1]) ** 2 <= radius_m * radius_m + _EPS
    return Region.from_mask(inside, i0, j0, resolution_m)


def rectangle_region(
    center: np.ndarray,
    u: np.ndarray,
    half_along_m: float,
    half_across_m: float,
    resolution_m: float,
) -> Region:
    """Cells whose centre lies in the rectangle centred at ``center`` with axes u and u-perp."""
    c = np.asarray(center, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    v = np.array([-u[1], u[0]])
    corners = np.array(
        [c + sa * half_along_m * u + sv * half_across_m * v for sa in (-1, 1) for sv in (-1, 1)]
    )
    i0, j0, gx, gy = _raster(corners.min(axis=0), corners.max(axis=0), resolution_m)
    dx, dy = gx - c[0], gy - c[1]
    along = np.abs(dx * u[0] + dy * u[1])
    across = np.abs(dx * v[0] + dy * v[1])
    inside = (along <= half_along_m + _EPS) & (across <= half_across_m + _EPS)
    return Region.from_mask(inside, i0, j0, resolution_m)


def extend_region(
    xy: np.ndarray,
    robot_xy: np.ndarray,
    robot_yaw: float,
    mode: ExtendMode,
    extent_m: float,
    resolution_m: float,
) -> Region:
    """EXTEND: SPEC's shape for ``mode`` around the projected cluster ``xy``, with extent e.

    AROUND: disc at a of radius r_obj + e. ACROSS: rectangle centred at a, half-length r_obj + e
    perpendicular to u and half-width r_obj along u. BEHIND: rectangle from the far side
    a + r_obj*u reaching e farther along u, half-width r_obj across u. Each is joined with the
    footprint and the anchor cell (module docstring).
    """
    f = extend_frame(xy, robot_xy, robot_yaw)
    half_cell = 0.5 * resolution_m
    width = max(f.r_obj_m, half_cell)
    mode = ExtendMode(mode)
    if mode is ExtendMode.AROUND:
        shape = disc_region(f.anchor, f.r_obj_m + extent_m, resolution_m)
    elif mode is ExtendMode.ACROSS:
        shape = rectangle_region(f.anchor, f.u, width, f.r_obj_m + extent_m, resolution_m)
    else:
        center = f.anchor + (f.r_obj_m + 0.5 * extent_m) * f.u
        shape = rectangle_region(center, f.u, max(0.5 * extent_m, half_cell), width, resolution_m)
    footprint = add_region(np.vstack([xy, f.anchor[None, :]]), resolution_m)
    return shape.union(footprint)
