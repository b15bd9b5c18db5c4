"""Plane geometry of layout shapes: primitive footprints, hulls, edge points, boundary tests.

Pure numpy (and scipy's convex hull), shared by the layout schema's shape methods.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import ConvexHull

CIRCLE_VERTICES = 24
"""Vertices of the polygon inscribed in a circular footprint."""


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of (N, 2) points."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return pts[ConvexHull(pts).vertices]


def primitive_footprint(box: bool, center, size, yaw: float) -> np.ndarray:
    """Ground polygon of a primitive: a turned rectangle, or a circle's inscribed polygon."""
    cx, cy = center
    if box:
        hx, hy = size[0] / 2, size[1] / 2
        local = np.array([[hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])
    else:
        ang = np.arange(CIRCLE_VERTICES) * (2 * math.pi / CIRCLE_VERTICES)
        local = (size[0] / 2) * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.array([cx, cy])


def densify(polygon: np.ndarray, step_m: float = 0.02) -> np.ndarray:
    """Points along a polygon's edges every ``step_m`` (and its vertices), for containment."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    pts = [a]
    for p, q in zip(a, b, strict=True):
        k = max(1, math.ceil(np.linalg.norm(q - p) / step_m))
        pts.append(p + np.linspace(0, 1, k, endpoint=False)[:, None] * (q - p))
    return np.concatenate(pts)


def on_boundary(pts: np.ndarray, polygon: np.ndarray, tol_m: float = 1e-9) -> np.ndarray:
    """Which points lie on the polygon's edges (a keep-out zone is closed; the even-odd test of
    ``points_in_polygon`` is strict)."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    d = b - a
    rel = pts[:, None, :] - a[None]
    t = np.clip(np.einsum("psk,sk->ps", rel, d) / np.einsum("sk,sk->s", d, d), 0.0, 1.0)
    gap = np.linalg.norm(rel - t[..., None] * d[None], axis=2)
    return gap.min(axis=1) <= tol_m
