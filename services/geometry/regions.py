"""Correction regions on the world lattice from a selected cluster (SPEC: region ADD/REMOVE/EXTEND).

Map-frame cluster points are projected to the ground by dropping z. For EXTEND and REMOVE the
points on the floor plane (map z below ``GeometryConfig.floor_band_m``, ours 0.05 m; the map
frame's z = 0 is the floor) are left out first (``kernels.selected_ground``): a mask that
bleeds onto the floor brings floor points into the cluster, which chain along the floor through
the 0.12 m clustering and inflated cone keep-out discs to thousands of cells. ADD keeps them:
a floor cable is nothing but floor-level points. Then:

* ADD: the cells holding the projected points (``Region.from_points``).
* REMOVE (LiDAR only): those cells closed by a square kernel (dilate then erode, ours 3x3) and
  grown by a margin (ours 0.10 m) with a disc kernel, on a padded local raster (OpenCV).
* EXTEND: a shape around the anchor, per SPEC's "EXTEND shapes (our definitions)"; see
  ``extend_region``. r_obj is a percentile of the anchor-to-point distances (ours 90,
  ``GeometryConfig.r_obj_percentile``; numpy's linear interpolation between order statistics)
  rather than their maximum, so that a few stray points cannot inflate the shape; 100 gives the
  maximum, the function's default.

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
from functools import lru_cache

import cv2
import numpy as np

from navpatch.shared.grid import Region, raster_keys, sorted_unique
from navpatch.shared.schemas import ExtendMode

from .kernels import shape_keys

_EPS = 1e-9
_LOW_WORD = np.int64(0xFFFFFFFF)  # a cell key's j half (``shared.grid.cell_keys``)


def add_region(xy: np.ndarray, resolution_m: float) -> Region:
    """ADD: the lattice cells that hold the projected points: ``Region.from_points`` with its
    conversions fused (the same finite points, cells and keys, a third fewer numpy calls)."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if not np.isfinite(p).all():
        p = p[np.isfinite(p).all(axis=1)]
    c = np.floor(p / resolution_m).astype(np.int64)
    keys = (c[:, 0] << 32) | (c[:, 1] & _LOW_WORD)
    return Region.from_sorted_keys(sorted_unique(keys), resolution_m)


@lru_cache(maxsize=16)
def disc_kernel(radius_cells: float) -> np.ndarray:
    """uint8 kernel of the cells whose centre is within ``radius_cells`` of the middle cell
    (read-only: one per radius is kept)."""
    half = math.floor(radius_cells + _EPS)
    off = np.arange(-half, half + 1)
    dx, dy = np.meshgrid(off, off)
    kernel = (dx * dx + dy * dy <= radius_cells * radius_cells + _EPS).astype(np.uint8)
    kernel.setflags(write=False)
    return kernel


def remove_region(
    xy: np.ndarray, resolution_m: float, closing_cells: int, margin_m: float
) -> Region:
    """REMOVE: rasterize, close with a ``closing_cells`` square, dilate by a ``margin_m`` disc."""
    cells = _cells(xy, resolution_m)
    if cells.shape[1] == 0:
        return Region.empty(resolution_m)
    radius = margin_m / resolution_m
    pad = closing_cells + math.ceil(radius) + 1
    i, j = cells
    i0, j0 = int(i.min()) - pad, int(j.min()) - pad
    mask = np.zeros((int(j.max()) + pad + 1 - j0, int(i.max()) + pad + 1 - i0), np.uint8)
    mask[j - j0, i - i0] = 1
    square = np.ones((closing_cells, closing_cells), np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, square)
    if radius > 0:
        mask = cv2.dilate(mask, disc_kernel(radius))
    return Region.from_mask(mask, i0, j0, resolution_m)


def _cells(xy: np.ndarray, resolution_m: float) -> np.ndarray:
    """(2, N) lattice cells (i, j) of the finite ground points, duplicates kept."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    finite = np.isfinite(p)
    if not finite.all():
        p = p[finite.all(axis=1)]
    return np.floor(p / resolution_m).astype(np.int64).T


def mean_xy(p: np.ndarray) -> np.ndarray:
    """(2,) mean of (N, 2) points, bitwise equal to ``p.mean(axis=0)``: numpy reduces that axis
    by adding row after row, which ``add.accumulate`` does too, in half the time on a thousand
    points (a plain ``sum`` of a column would add pairwise and round differently)."""
    return np.add.accumulate(p, axis=0)[-1] / p.shape[0]


def percentile_linear(values: np.ndarray, pct: float, largest: float) -> float:
    """``float(np.percentile(values, pct))`` of a non-empty 1-D float64 array whose maximum is
    ``largest``, bitwise: numpy's default "linear" method, its arithmetic written out on the
    two order statistics that one ``np.partition`` places (``np.percentile`` spends some 60 us
    on a thousand values in argument handling around the same partition). A NaN ``largest``
    (NaN among the values) is left to numpy.
    """
    n = values.size
    if n == 0 or math.isnan(largest):
        return float(np.percentile(values, pct))
    virtual = (n - 1) * (pct / 100)  # numpy: q = pct / 100, virtual index (n - 1) * q
    if virtual >= n - 1:  # numpy takes the last value; the maximum is what it holds
        return largest
    lo = math.floor(virtual)
    gamma = virtual - lo
    part = values.copy()
    part.partition((lo, lo + 1))
    a, b = float(part[lo]), float(part[lo + 1])
    diff = b - a
    # numpy's _lerp: a + diff * gamma, and b - diff * (1 - gamma) where gamma >= 0.5
    return b - diff * (1 - gamma) if gamma >= 0.5 else a + diff * gamma


@dataclass(frozen=True)
class ExtendFrame:
    """Anchor a, object radius r_obj and robot-to-anchor direction u of an EXTEND shape."""

    anchor: np.ndarray  # (2,) centroid of the projected cluster
    r_obj_m: float  # the chosen percentile of the anchor-to-point distances
    u: np.ndarray  # (2,) unit vector from the robot position to the anchor
    r_max_m: float  # largest anchor-to-point distance (>= r_obj_m)


def extend_frame(
    xy: np.ndarray,
    robot_xy: np.ndarray,
    robot_yaw: float,
    r_obj_percentile: float = 100.0,
    anchor: np.ndarray | None = None,
) -> ExtendFrame:
    """SPEC's a, r_obj and u. r_obj is the ``r_obj_percentile`` percentile of the distances from
    a to the points (100: their maximum). When the robot stands on the anchor (closer than 1 mm),
    u is the robot's heading (ours): the direction it faces is the best guess for "away from it".
    ``anchor``: ``mean_xy(xy)`` when the caller has it already.
    """
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    a = mean_xy(p) if anchor is None else anchor
    dx, dy = p[:, 0] - a[0], p[:, 1] - a[1]
    dist = np.sqrt(dx * dx + dy * dy)
    r_max = float(dist.max())
    r_obj = r_max if r_obj_percentile >= 100.0 else percentile_linear(dist, r_obj_percentile, r_max)
    d = a - np.asarray(robot_xy, dtype=np.float64)
    n = float(np.hypot(d[0], d[1]))
    u = d / n if n > 1e-3 else np.array([math.cos(robot_yaw), math.sin(robot_yaw)])
    return ExtendFrame(a, r_obj, u, r_max)


def _box(lo, hi, resolution_m: float) -> tuple[int, int, int, int]:
    """Lattice cells (i0, j0, i1, j1) of the raster covering the box [lo, hi] (2-sequences;
    plain floats round exactly as numpy does)."""
    return (
        math.floor(lo[0] / resolution_m),
        math.floor(lo[1] / resolution_m),
        math.floor(hi[0] / resolution_m),
        math.floor(hi[1] / resolution_m),
    )


def _centres(a0: int, a1: int, resolution_m: float) -> np.ndarray:
    """Cell-centre coordinates of lattice indices a0..a1 along one axis."""
    return (np.arange(a0, a1 + 1) + 0.5) * resolution_m


def _disc(c: np.ndarray, radius_m: float, resolution_m: float) -> tuple[np.ndarray, int, int]:
    """[i - i0, j - j0] raster of the cells whose centre is within ``radius_m`` of ``c``."""
    c0, c1 = float(c[0]), float(c[1])
    lo, hi = (c0 - radius_m, c1 - radius_m), (c0 + radius_m, c1 + radius_m)
    i0, j0, i1, j1 = _box(lo, hi, resolution_m)
    dx2 = (_centres(i0, i1, resolution_m) - c0) ** 2
    dy2 = (_centres(j0, j1, resolution_m) - c1) ** 2
    return dx2[:, None] + dy2[None, :] <= radius_m * radius_m + _EPS, i0, j0


def _rectangle(
    c: np.ndarray, u: np.ndarray, half_along_m: float, half_across_m: float, resolution_m: float
) -> tuple[np.ndarray, int, int]:
    """[i - i0, j - j0] raster of the cells whose centre lies in the rectangle centred at ``c``
    with axes u and u-perp."""
    v = np.array([-u[1], u[0]])
    i0, j0, i1, j1 = _box(*_rectangle_bounds(c, u, half_along_m, half_across_m), resolution_m)
    dx = (_centres(i0, i1, resolution_m) - c[0])[:, None]
    dy = (_centres(j0, j1, resolution_m) - c[1])[None, :]
    along = np.abs(dx * u[0] + dy * u[1])
    across = np.abs(dx * v[0] + dy * v[1])
    return (along <= half_along_m + _EPS) & (across <= half_across_m + _EPS), i0, j0


def _rectangle_bounds(c, u, half_along_m: float, half_across_m: float) -> tuple[list, list]:
    """(lo, hi) corners of the box around the rectangle centred at ``c`` with axes u, u-perp."""
    v = np.array([-u[1], u[0]])
    corners = np.array(
        [c + sa * half_along_m * u + sv * half_across_m * v for sa in (-1, 1) for sv in (-1, 1)]
    )
    return corners.min(axis=0).tolist(), corners.max(axis=0).tolist()


def disc_region(center: np.ndarray, radius_m: float, resolution_m: float) -> Region:
    """Cells whose centre is within ``radius_m`` of ``center``."""
    inside, i0, j0 = _disc(np.asarray(center, dtype=np.float64), radius_m, resolution_m)
    return Region.from_sorted_keys(raster_keys(inside, i0, j0), resolution_m)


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
    inside, i0, j0 = _rectangle(c, u, half_along_m, half_across_m, resolution_m)
    return Region.from_sorted_keys(raster_keys(inside, i0, j0), resolution_m)


def extend_region(
    xy: np.ndarray,
    robot_xy: np.ndarray,
    robot_yaw: float,
    mode: ExtendMode,
    extent_m: float,
    resolution_m: float,
    r_obj_percentile: float = 100.0,
    anchor: np.ndarray | None = None,
) -> Region:
    """EXTEND: SPEC's shape for ``mode`` around the projected cluster ``xy``, with extent e and
    r_obj the ``r_obj_percentile`` percentile of the anchor-to-point distances (``anchor``:
    ``mean_xy(xy)`` when the caller has it).

    AROUND: disc at a of radius r_obj + e. ACROSS: rectangle centred at a, half-length r_obj + e
    perpendicular to u and half-width r_obj along u. BEHIND: rectangle from the far side
    a + r_obj*u reaching e farther along u, half-width r_obj across u. Each is joined with the
    footprint and the anchor cell (module docstring).
    """
    f = extend_frame(xy, robot_xy, robot_yaw, r_obj_percentile, anchor)
    res = resolution_m
    half_cell = 0.5 * res
    width = max(f.r_obj_m, half_cell)
    mode = ExtendMode(mode)
    foot = np.vstack([xy, f.anchor[None, :]])
    if mode is ExtendMode.AROUND:
        radius = f.r_obj_m + extent_m
        if f.r_max_m + res / math.sqrt(2.0) + 1e-6 < radius:
            # a footprint cell's centre lies within half a diagonal of a point within r_max of
            # the anchor, so inside the disc already: the union would add nothing
            foot = foot[:0]
        c0, c1 = float(f.anchor[0]), float(f.anchor[1])
        box = _box((c0 - radius, c1 - radius), (c0 + radius, c1 + radius), res)
        return _shape_region(True, f.anchor, f.u, 0.0, 0.0, radius, box, foot, res)
    if mode is ExtendMode.ACROSS:
        c, along, across = f.anchor, width, f.r_obj_m + extent_m
    else:
        c = f.anchor + (f.r_obj_m + 0.5 * extent_m) * f.u
        along, across = max(0.5 * extent_m, half_cell), width
    box = _box(*_rectangle_bounds(c, f.u, along, across), res)
    return _shape_region(False, c, f.u, along, across, 0.0, box, foot, res)


def _shape_region(disc, c, u, half_along, half_across, radius, box, foot, res) -> Region:
    """The compiled raster of a disc or rectangle joined with the footprint cells of ``foot``
    (``kernels.shape_keys``: the same rule and float operations as ``_disc``, ``_rectangle``
    and ``_region``)."""
    keys = shape_keys(
        disc,
        float(c[0]),
        float(c[1]),
        float(u[0]),
        float(u[1]),
        float(half_along),
        float(half_across),
        float(radius),
        float(res),
        np.array(box, dtype=np.int64),
        np.ascontiguousarray(foot, dtype=np.float64),
        _EPS,
    )
    return Region.from_sorted_keys(keys, res)
