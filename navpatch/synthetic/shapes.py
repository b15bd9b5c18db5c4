"""Analytic primitives of the synthetic world: turned boxes and vertical cylinders.

Each shape intersects many rays at once (``origin + t * direction``, directions of any length)
and gives surface normals for shading, its bounding sphere for a quick reject, and its footprint
polygon on the floor for ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

T_MIN = 1e-6
"""Hits closer than this ray parameter are ignored (a ray never hits the surface it starts on)."""


def slab_interval(o, d, half) -> tuple[np.ndarray, np.ndarray]:
    """Slab method on component rows: entry and exit parameters of rays in a centred box.

    ``fmin``/``fmax`` skip the NaN of ``0 * inf`` (a ray parallel to a slab, starting on it).
    """
    t_near = t_far = None
    with np.errstate(divide="ignore", invalid="ignore"):
        for ok, dk, hk in zip(o, d, half, strict=True):
            inv = 1.0 / dk
            a, b = (-hk - ok) * inv, (hk - ok) * inv
            lo, hi = np.fmin(a, b), np.fmax(a, b)
            t_near = lo if t_near is None else np.fmax(t_near, lo)
            t_far = hi if t_far is None else np.fmin(t_far, hi)
    return t_near, t_far


@dataclass(frozen=True)
class Box:
    """A box of full ``size`` (x, y, z) around ``center``, turned by ``yaw`` about z."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    def translated(self, dx: float, dy: float) -> Box:
        cx, cy, cz = self.center
        return replace(self, center=(cx + dx, cy + dy, cz))

    def _rotate_in(self, x, y):
        """Map-frame (x, y) components into the box frame."""
        if self.yaw == 0.0:
            return x, y
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return c * x + s * y, -s * x + c * y

    def intersect(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Entry ray parameter per ray (inf on a miss) for origins ``o`` (3, 1) or (3, N) and
        directions ``d`` (3, N); rays starting inside the box do not hit it."""
        ox, oy = self._rotate_in(o[0] - self.center[0], o[1] - self.center[1])
        dx, dy = self._rotate_in(d[0], d[1])
        half = [0.5 * v for v in self.size]
        t_near, t_far = slab_interval((ox, oy, o[2] - self.center[2]), (dx, dy, d[2]), half)
        return np.where((t_near <= t_far) & (t_near > T_MIN), t_near, np.inf)

    def normals(self, points: np.ndarray) -> np.ndarray:
        """Outward unit normals at (N, 3) surface points: the face the point is closest to."""
        px, py = self._rotate_in(points[:, 0] - self.center[0], points[:, 1] - self.center[1])
        pz = points[:, 2] - self.center[2]
        ax, ay, az = (np.abs(p) / (0.5 * h) for p, h in zip((px, py, pz), self.size, strict=True))
        on_x = (ax >= ay) & (ax >= az)
        on_y = ~on_x & (ay >= az)
        nx = np.where(on_x, np.sign(px), 0.0)
        ny = np.where(on_y, np.sign(py), 0.0)
        nz = np.where(on_x | on_y, 0.0, np.sign(pz))
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.stack([c * nx - s * ny, s * nx + c * ny, nz], axis=1)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return np.asarray(self.center, dtype=np.float64), 0.5 * float(np.linalg.norm(self.size))

    def footprint(self) -> np.ndarray:
        """(4, 2) ground corners, counter-clockwise."""
        hx, hy = 0.5 * self.size[0], 0.5 * self.size[1]
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.center[:2])


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder (the synthetic traffic cone) from ``z0`` to ``z1`` with its caps."""

    center_xy: tuple[float, float]
    radius: float
    z0: float
    z1: float

    def translated(self, dx: float, dy: float) -> Cylinder:
        return replace(self, center_xy=(self.center_xy[0] + dx, self.center_xy[1] + dy))

    def intersect(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Nearest entry through the side or a cap; same array layout as ``Box.intersect``."""
        px, py, oz = o[0] - self.center_xy[0], o[1] - self.center_xy[1], o[2]
        dx, dy, dz = d
        r2 = self.radius**2
        with np.errstate(divide="ignore", invalid="ignore"):
            # side: |p + t d|^2 = r^2 in the ground plane, entering root
            a = dx * dx + dy * dy
            b = px * dx + py * dy
            disc = b * b - a * (px * px + py * py - r2)
            t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
            z = oz + t * dz
            ok = (disc >= 0) & (a > 1e-12) & (t > T_MIN) & (z >= self.z0) & (z <= self.z1)
            t = np.where(ok, t, np.inf)
            for zc in (self.z0, self.z1):
                tc = (zc - oz) / dz
                x, y = px + tc * dx, py + tc * dy
                ok = (tc > T_MIN) & (x * x + y * y <= r2) & (tc < t)
                t = np.where(ok, tc, t)
        return t

    def normals(self, points: np.ndarray) -> np.ndarray:
        """Radial normals on the side, +-z on the caps, at (N, 3) surface points."""
        n = np.zeros((len(points), 3))
        n[:, :2] = points[:, :2] - np.asarray(self.center_xy)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
        for zc, sign in ((self.z1, 1.0), (self.z0, -1.0)):
            n[np.abs(points[:, 2] - zc) < 1e-4] = (0.0, 0.0, sign)
        return n

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        half_h = 0.5 * (self.z1 - self.z0)
        centre = np.array([*self.center_xy, 0.5 * (self.z0 + self.z1)])
        return centre, math.hypot(self.radius, half_h)

    def footprint(self, n: int = 24) -> np.ndarray:
        """(n, 2) polygon approximating the ground circle, counter-clockwise."""
        a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        return np.stack([np.cos(a), np.sin(a)], 1) * self.radius + np.asarray(self.center_xy)


Shape = Box | Cylinder
