"""Exact 2D contact geometry of the robot footprint, for SPEC's collision and curtain rules.

SPEC counts a collision when the footprint touches a hard obstacle, an ADD object or the
ground-truth keep-out zone of an EXTEND object, and asks that a route with a curtain pass through
it. Both are questions about shapes in the map frame, answered here with closed-form geometry
instead of a raster, so that contact is exact to floating point (a 1 cm overlap counts, a 1 cm
gap does not):

* shapes are simple polygons, ``(N, 2)`` vertex arrays in either winding (convex or not: a
  BEHIND keep-out zone joined with the object footprint need not be convex), or ``Disc``s (an
  AROUND keep-out zone, a traffic cone's base);
* the distance between two polygons is 0 when they touch or overlap (an edge of one properly
  crosses an edge of the other, or a vertex of one lies inside the other); otherwise it is the
  smallest vertex-to-edge distance, which is where two disjoint polygons come closest;
* a polygon and a disc: the distance from the centre to the polygon (0 inside), less the radius.

Everything is vectorised over vertex and edge pairs; no clock, no world model.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

CONTACT_TOLERANCE_M = 1e-9
"""m; distances at or below this are contact (absorbs floating-point rounding only)."""


@dataclass(frozen=True)
class Disc:
    """A disc in the map frame: centre (x, y) and radius, metres."""

    x: float
    y: float
    radius: float


Shape = np.ndarray | Disc
Shapes = Mapping[Any, Shape] | Sequence[Shape]


def footprint_polygon(
    x: float, y: float, yaw: float, length: float = 0.74, width: float = 0.5
) -> np.ndarray:
    """The (4, 2) counter-clockwise corners of a rectangle centred at (x, y), heading ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = 0.5 * length, 0.5 * width
    local = np.array([[hl, -hw], [hl, hw], [-hl, hw], [-hl, -hw]])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array([x, y])


def as_polygon(vertices: np.ndarray) -> np.ndarray:
    """(N, 2) float vertices without a repeated closing vertex; at least 3 are required."""
    p = np.asarray(vertices, dtype=np.float64).reshape(-1, 2)
    if len(p) > 1 and np.array_equal(p[0], p[-1]):
        p = p[:-1]
    if len(p) < 3 or not np.isfinite(p).all():
        raise ValueError(f"a polygon needs at least 3 finite vertices, got {len(p)}")
    return p


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Whether each point lies strictly inside the polygon (even-odd rule; the boundary is
    ambiguous here, which the distance functions cover by measuring it)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    a = as_polygon(polygon)
    b = np.roll(a, -1, axis=0)
    px, py = pts[:, 0:1], pts[:, 1:2]
    straddles = (a[:, 1] > py) != (b[:, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    crossings = straddles & (px < x_cross)
    return (np.count_nonzero(crossings, axis=1) % 2) == 1


def _point_segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P, S) distances from each point to each segment a[s]-b[s]."""
    d = b - a
    len2 = np.einsum("ij,ij->i", d, d)
    rel = points[:, None, :] - a[None, :, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(len2 > 0, np.einsum("psk,sk->ps", rel, d) / len2, 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a[None, :, :] + t[..., None] * d[None, :, :]
    return np.linalg.norm(points[:, None, :] - closest, axis=2)


def _edges_cross(p: np.ndarray, q: np.ndarray) -> bool:
    """Whether an edge of p properly crosses an edge of q (interiors cross at one point)."""
    a, b = p, np.roll(p, -1, axis=0)
    c, d = q, np.roll(q, -1, axis=0)

    def orient(u, v, w):  # sign of the turn u -> v -> w, broadcast over edge pairs
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (
            w[..., 0] - u[..., 0]
        )

    a, b = a[:, None, :], b[:, None, :]
    c, d = c[None, :, :], d[None, :, :]
    o1, o2 = orient(a, b, c), orient(a, b, d)
    o3, o4 = orient(c, d, a), orient(c, d, b)
    return bool(np.any((o1 * o2 < 0) & (o3 * o4 < 0)))


def point_polygon_distance(point: np.ndarray, polygon: np.ndarray) -> float:
    """m from a point to a polygon's area (0 inside or on the boundary)."""
    p = as_polygon(polygon)
    pt = np.asarray(point, dtype=np.float64).reshape(1, 2)
    if points_in_polygon(pt, p)[0]:
        return 0.0
    return float(_point_segment_distances(pt, p, np.roll(p, -1, axis=0)).min())


def polygon_distance(p: np.ndarray, q: np.ndarray) -> float:
    """m between two polygons' areas: 0 when they touch or overlap."""
    p, q = as_polygon(p), as_polygon(q)
    if _edges_cross(p, q) or points_in_polygon(p, q).any() or points_in_polygon(q, p).any():
        return 0.0
    d_pq = _point_segment_distances(p, q, np.roll(q, -1, axis=0)).min()
    d_qp = _point_segment_distances(q, p, np.roll(p, -1, axis=0)).min()
    return float(min(d_pq, d_qp))


def polygon_disc_distance(polygon: np.ndarray, disc: Disc) -> float:
    """m between a polygon's area and a disc: 0 when they touch or overlap."""
    return max(0.0, point_polygon_distance((disc.x, disc.y), polygon) - disc.radius)


def shape_distance(polygon: np.ndarray, shape: Shape) -> float:
    """m between a polygon and a polygon or a disc."""
    if isinstance(shape, Disc):
        return polygon_disc_distance(polygon, shape)
    return polygon_distance(polygon, shape)


def polygons_intersect(p: np.ndarray, q: np.ndarray, tol_m: float = CONTACT_TOLERANCE_M) -> bool:
    """Whether two polygons touch or overlap."""
    return polygon_distance(p, q) <= tol_m


def _bound(shape: Shape) -> tuple[float, float, float]:
    """A circle (x, y, radius) enclosing ``shape``: cheap lower bounds for the nearest search."""
    if isinstance(shape, Disc):
        return shape.x, shape.y, shape.radius
    v = np.asarray(shape, dtype=np.float64).reshape(-1, 2)
    c = v.mean(axis=0)
    return float(c[0]), float(c[1]), float(np.sqrt(((v - c) ** 2).sum(axis=1).max()))


def _box(shape: Shape) -> tuple[float, float, float, float]:
    """The axis-aligned box (x_min, y_min, x_max, y_max) of ``shape``."""
    if isinstance(shape, Disc):
        r = shape.radius
        return shape.x - r, shape.y - r, shape.x + r, shape.y + r
    v = np.asarray(shape, dtype=np.float64).reshape(-1, 2)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


class ShapeSet:
    """Shapes (a mapping from ids, or a sequence) with their enclosing circles and boxes, built
    once: ``check`` then bounds the distance to every shape of a static world in a few vector
    operations. The gap between boxes bounds a long wall tightly, where its circle does not."""

    def __init__(self, shapes: Shapes | None = None):
        self.items = _items(shapes)
        n = len(self.items)
        self.circles = np.array([_bound(s) for _, s in self.items], dtype=np.float64).reshape(n, 3)
        self.boxes = np.array([_box(s) for _, s in self.items], dtype=np.float64).reshape(n, 4)

    def __len__(self) -> int:
        return len(self.items)

    def lower_bounds(self, fp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(circle bounds, best bounds) on the distance from the polygon ``fp`` to each shape."""
        fx, fy, fr = _bound(fp)
        x0, y0, x1, y1 = _box(fp)
        c, b = self.circles, self.boxes
        circle = np.hypot(c[:, 0] - fx, c[:, 1] - fy) - c[:, 2] - fr
        gx = np.maximum(0.0, np.maximum(b[:, 0] - x1, x0 - b[:, 2]))
        gy = np.maximum(0.0, np.maximum(b[:, 1] - y1, y0 - b[:, 3]))
        return circle, np.maximum(circle, np.hypot(gx, gy))


def _nearest_hits(
    fp: np.ndarray, shapes: ShapeSet | Shapes | None, tol_m: float, nearest: bool = True
) -> tuple[list[Any], float]:
    """(ids of the shapes within ``tol_m`` of ``fp``, the smallest distance), exactly.

    Shapes go in order of their enclosing circles' gap to the footprint's, a lower bound on
    the true distance; the search stops once that bound exceeds both the tolerance and the
    nearest distance found, and a shape whose box gap already does is skipped, so far shapes
    never reach the exact polygon test. With ``nearest`` False only the hits are exact (the
    distance returned is inf unless a hit makes it 0), and every shape beyond ``tol_m`` is
    skipped.
    """
    index = shapes if isinstance(shapes, ShapeSet) else ShapeSet(shapes)
    if not len(index):
        return [], math.inf
    circle, lower = index.lower_bounds(fp)
    found, best = [], math.inf
    for i in np.argsort(circle, kind="stable").tolist():
        if circle[i] > tol_m and circle[i] >= best:
            break
        if lower[i] > tol_m and (not nearest or lower[i] >= best):
            continue
        key, shape = index.items[i]
        d = shape_distance(fp, shape)
        if d <= tol_m:
            found.append(key)
        if nearest or d <= tol_m:
            best = min(best, d)
    return found, best


def _items(shapes: Shapes | None) -> list[tuple[Any, Shape]]:
    if shapes is None:
        return []
    if isinstance(shapes, Mapping):
        return list(shapes.items())
    return list(enumerate(shapes))


def check(
    footprint: np.ndarray,
    hard_polygons: ShapeSet | Shapes | None = None,
    keepout_shapes: ShapeSet | Shapes | None = None,
    passable_polygons: ShapeSet | Shapes | None = None,
    tol_m: float = CONTACT_TOLERANCE_M,
    clearance: bool = True,
) -> dict[str, Any]:
    """What the footprint touches, per SPEC's collision rule.

    ``hard_polygons``: hard obstacles and ADD objects; ``keepout_shapes``: the ground-truth
    keep-out zones of EXTEND objects; ``passable_polygons``: objects the robot may and, on a
    curtain route, must pass through. Each is a mapping from an object id to its shape, or a
    sequence (ids are then the indices), or a ``ShapeSet`` of either built once for many
    checks. Returns ``collision`` (a hard hit or a keep-out violation), ``hard_collision`` and
    ``hard_hits``, ``keepout_violation`` and ``keepout_hits``, ``passable_overlaps`` (ids), and
    ``min_hard_clearance_m`` (inf when there is no hard obstacle; None unless ``clearance``,
    which costs an exact test of the nearest obstacle on every check).
    """
    fp = as_polygon(footprint)
    hard, gap = _nearest_hits(fp, hard_polygons, tol_m, nearest=clearance)
    keepout, _ = _nearest_hits(fp, keepout_shapes, tol_m, nearest=False)
    passable, _ = _nearest_hits(fp, passable_polygons, tol_m, nearest=False)
    return {
        "collision": bool(hard or keepout),
        "hard_collision": bool(hard),
        "hard_hits": hard,
        "keepout_violation": bool(keepout),
        "keepout_hits": keepout,
        "passable_overlaps": passable,
        "min_hard_clearance_m": gap if clearance else None,
    }
