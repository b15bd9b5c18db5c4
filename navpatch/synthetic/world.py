"""The synthetic world: a walled room, the floor and movable objects, all analytic primitives.

Every sensor of the synthetic scenario is a ray caster, so the world is built only from shapes
with a closed-form ray intersection: the floor plane ``z = 0``, axis-aligned wall boxes, boxes
turned about z (the slab method in the box's own frame) and vertical cylinders. ``World.at(t)``
freezes the world at a sensor time (objects may be moved or removed on a schedule) into a
``Snapshot`` whose ``cast`` intersects many rays at once with numpy and returns, per ray, the ray
parameter of the first hit, the primitive hit and its instance id (0 for floor, walls and misses,
as the instance images of the scenario use it).

Rays are ``origin + t * direction``; directions need not be unit length, and ``t`` is measured in
units of the direction's length. A camera that casts ``(x/z, y/z, 1)`` rays gets z-depth as ``t``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel

T_MIN = 1e-6
"""Hits closer than this ray parameter are ignored (a ray never hits the surface it starts on)."""

FLOOR, ROOM = 0, 1
"""Primitive indices of the floor and the room walls in every snapshot; objects follow."""


def _nonzero(d: np.ndarray) -> np.ndarray:
    """Direction components with exact zeros nudged, so slab divisions give +-inf, never NaN."""
    return np.where(np.abs(d) < 1e-12, np.copysign(1e-12, d), d)


@dataclass(frozen=True)
class Box:
    """A box of full ``size`` (x, y, z) around ``center``, turned by ``yaw`` about z."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    def translated(self, dx: float, dy: float) -> Box:
        cx, cy, cz = self.center
        return replace(self, center=(cx + dx, cy + dy, cz))

    def _to_local(self, v: np.ndarray, point: bool) -> np.ndarray:
        if point:
            v = v - np.asarray(self.center, dtype=v.dtype)
        if self.yaw == 0.0:
            return v
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        x, y = v[..., 0], v[..., 1]
        return np.stack([c * x + s * y, -s * x + c * y, v[..., 2]], axis=-1)

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Entry ray parameter per ray (inf on a miss); rays starting inside do not hit."""
        o = self._to_local(origin, point=True)
        inv = 1.0 / _nonzero(self._to_local(dirs, point=False))
        half = 0.5 * np.asarray(self.size, dtype=dirs.dtype)
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
        t_near = np.minimum(t1, t2).max(axis=-1)
        t_far = np.maximum(t1, t2).min(axis=-1)
        return np.where((t_near <= t_far) & (t_near > T_MIN), t_near, np.inf)

    def normals(self, points: np.ndarray) -> np.ndarray:
        """Outward unit normals at surface points: the face whose slab the point is closest to."""
        p = self._to_local(points, point=True) / (0.5 * np.asarray(self.size))
        axis = np.abs(p).argmax(axis=-1)
        n = np.zeros_like(points, dtype=np.float64)
        n[np.arange(len(points)), axis] = np.sign(p[np.arange(len(points)), axis])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.stack([c * n[:, 0] - s * n[:, 1], s * n[:, 0] + c * n[:, 1], n[:, 2]], axis=1)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return np.asarray(self.center, dtype=np.float64), 0.5 * float(np.linalg.norm(self.size))

    def footprint(self) -> np.ndarray:
        """(4, 2) ground corners, counter-clockwise."""
        hx, hy = 0.5 * self.size[0], 0.5 * self.size[1]
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + np.asarray(self.center[:2])


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder (the synthetic traffic cone) from ``z0`` to ``z1`` with its caps."""

    center_xy: tuple[float, float]
    radius: float
    z0: float
    z1: float

    def translated(self, dx: float, dy: float) -> Cylinder:
        return replace(self, center_xy=(self.center_xy[0] + dx, self.center_xy[1] + dy))

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        px = origin[..., 0] - self.center_xy[0]
        py = origin[..., 1] - self.center_xy[1]
        oz = origin[..., 2]
        dx, dy, dz = dirs[..., 0], dirs[..., 1], dirs[..., 2]
        # side: |p + t d|^2 = r^2 in the ground plane, entering root
        a = dx * dx + dy * dy
        b = px * dx + py * dy
        c = px * px + py * py - self.radius**2
        disc = b * b - a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
        z = oz + t * dz
        ok = (disc >= 0) & (a > 1e-12) & (t > T_MIN) & (z >= self.z0) & (z <= self.z1)
        t = np.where(ok, t, np.inf)
        # caps
        for zc in (self.z0, self.z1):
            tc = (zc - oz) / _nonzero(dz)
            x, y = px + tc * dx, py + tc * dy
            ok = (tc > T_MIN) & (x * x + y * y <= self.radius**2) & (tc < t)
            t = np.where(ok, tc, t)
        return t

    def normals(self, points: np.ndarray) -> np.ndarray:
        n = np.zeros_like(points, dtype=np.float64)
        radial = points[:, :2] - np.asarray(self.center_xy)
        on_cap = np.minimum(np.abs(points[:, 2] - self.z1), np.abs(points[:, 2] - self.z0)) < 1e-4
        r = np.linalg.norm(radial, axis=1, keepdims=True)
        n[:, :2] = radial / np.maximum(r, 1e-9)
        n[on_cap] = 0.0
        n[on_cap, 2] = np.where(np.abs(points[on_cap, 2] - self.z1) < 1e-4, 1.0, -1.0)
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


@dataclass(frozen=True)
class Room:
    """An axis-aligned room, interior ``[0, size_x] x [0, size_y]``, walls as boxes outside it."""

    size_x_m: float = 8.0
    size_y_m: float = 6.0
    wall_thickness_m: float = 0.1
    wall_height_m: float = 2.5

    def walls(self) -> tuple[Box, ...]:
        """The four wall boxes; they overlap at the corners so the room is closed."""
        sx, sy, w, h = self.size_x_m, self.size_y_m, self.wall_thickness_m, self.wall_height_m
        long_x, long_y = sx + 2 * w, sy + 2 * w
        return (
            Box((sx / 2, -w / 2, h / 2), (long_x, w, h)),
            Box((sx / 2, sy + w / 2, h / 2), (long_x, w, h)),
            Box((-w / 2, sy / 2, h / 2), (w, long_y, h)),
            Box((sx + w / 2, sy / 2, h / 2), (w, long_y, h)),
        )

    def contains(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return (xy[:, 0] > 0) & (xy[:, 0] < self.size_x_m) & (xy[:, 1] > 0) & (xy[:, 1] < self.size_y_m)

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Wall hits. From inside the room this is the exit through the inner faces (one cheap
        pass for all four walls); from outside, the nearest wall box by the slab method."""
        starts = np.asarray(origin).reshape(-1, 3)
        inside = bool(np.all(self.contains(starts[:, :2])))
        if not inside or np.any(starts[:, 2] > self.wall_height_m):
            t = np.full(dirs.shape[:-1], np.inf, dtype=dirs.dtype)
            for wall in self.walls():
                t = np.minimum(t, wall.intersect(origin, dirs))
            return t
        d = _nonzero(dirs)
        tx = (np.where(d[..., 0] > 0, self.size_x_m, 0.0) - origin[..., 0]) / d[..., 0]
        ty = (np.where(d[..., 1] > 0, self.size_y_m, 0.0) - origin[..., 1]) / d[..., 1]
        t = np.minimum(tx, ty)
        z = origin[..., 2] + t * dirs[..., 2]
        return np.where((z >= 0.0) & (z <= self.wall_height_m), t, np.inf)

    def normals(self, points: np.ndarray) -> np.ndarray:
        """Normals of the inner faces, pointing into the room."""
        p = points[:, :2]
        dist = np.stack([p[:, 0], self.size_x_m - p[:, 0], p[:, 1], self.size_y_m - p[:, 1]], 1)
        face = dist.argmin(axis=1)
        table = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], dtype=np.float64)
        return table[face]


@dataclass(frozen=True)
class Move:
    """From sensor time ``t_s`` on, the object is displaced by (dx, dy); moves accumulate."""

    t_s: float
    dx_m: float
    dy_m: float


@dataclass(frozen=True)
class WorldObject:
    """A movable object and its ground truth: what NavPatch should do about it.

    ``action`` is None for an object the geometric map already handles (a distractor).
    """

    instance_id: int
    category: str
    phrase: str
    shape: Shape
    color_rgb: tuple[int, int, int]
    action: Action | None = None
    mode: ExtendMode | None = None
    extent: ExtentLevel | None = None
    moves: tuple[Move, ...] = ()
    removed_at_s: float | None = None

    def __post_init__(self) -> None:
        if self.instance_id < 1:
            raise ValueError("object instance ids start at 1 (0 is the background)")

    def present(self, t: float) -> bool:
        return self.removed_at_s is None or t < self.removed_at_s

    def shape_at(self, t: float) -> Shape:
        dx = sum(m.dx_m for m in self.moves if m.t_s <= t)
        dy = sum(m.dy_m for m in self.moves if m.t_s <= t)
        return self.shape.translated(dx, dy) if (dx or dy) else self.shape

    def footprint(self, t: float = 0.0) -> np.ndarray:
        """Ground polygon (K, 2) in the map frame at time ``t``."""
        return self.shape_at(t).footprint()


@dataclass(frozen=True)
class RayHits:
    """First hits of a batch of rays: parameter ``t`` (inf: miss), primitive, instance id."""

    t: np.ndarray
    prim: np.ndarray
    instance: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.prim >= 0

    @property
    def is_wall(self) -> np.ndarray:
        return self.prim == ROOM


class Snapshot:
    """The world frozen at one instant: the floor, the room, then every present object."""

    def __init__(self, room: Room, objects: list[tuple[int, Shape]]):
        self.room = room
        self.shapes: list[Shape] = [s for _, s in objects]
        self.ids = np.array([0, 0] + [i for i, _ in objects], dtype=np.int32)

    def cast(self, origin: np.ndarray, dirs: np.ndarray) -> RayHits:
        """Nearest hit of each ray ``origin + t * dirs[k]`` (origin (3,) or (N, 3))."""
        origin = np.asarray(origin, dtype=dirs.dtype)
        n = dirs.shape[0]
        # floor z = 0, seen from above
        t = np.where(dirs[:, 2] < 0, -origin[..., 2] / _nonzero(dirs[:, 2]), np.inf)
        t = np.where(t > T_MIN, t, np.inf).astype(dirs.dtype)
        prim = np.where(np.isfinite(t), FLOOR, -1).astype(np.int16)
        t_room = self.room.intersect(origin, dirs)
        closer = t_room < t
        t, prim = np.where(closer, t_room, t), np.where(closer, ROOM, prim).astype(np.int16)
        single = origin.ndim == 1
        for k, shape in enumerate(self.shapes):
            rays = self._candidates(shape, origin, dirs) if single else np.arange(n)
            if rays.size == 0:
                continue
            o = origin if single else origin[rays]
            tk = shape.intersect(o, dirs[rays]).astype(dirs.dtype)
            closer = tk < t[rays]
            t[rays[closer]] = tk[closer]
            prim[rays[closer]] = 2 + k
        instance = np.where(prim >= 0, self.ids[np.maximum(prim, 0)], 0).astype(np.int32)
        return RayHits(t=t, prim=prim, instance=instance)

    @staticmethod
    def _candidates(shape: Shape, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Indices of rays inside the cone from ``origin`` around the shape's bounding sphere."""
        centre, radius = shape.bounding_sphere()
        v = centre - origin.astype(np.float64)
        dist = float(np.linalg.norm(v))
        if dist <= radius:
            return np.arange(dirs.shape[0])
        cos_half = math.sqrt(1.0 - (radius / dist) ** 2)
        along = dirs @ v.astype(dirs.dtype)
        norm = np.sqrt(np.einsum("ij,ij->i", dirs, dirs))
        return np.flatnonzero(along >= norm * (dist * cos_half - 1e-6))

    def normals(self, points: np.ndarray, prim: np.ndarray) -> np.ndarray:
        """Unit surface normals at hit points of the given primitives (zeros for misses)."""
        n = np.zeros((len(points), 3), dtype=np.float64)
        n[prim == FLOOR, 2] = 1.0
        walls = prim == ROOM
        if walls.any():
            n[walls] = self.room.normals(points[walls])
        for k, shape in enumerate(self.shapes):
            sel = prim == 2 + k
            if sel.any():
                n[sel] = shape.normals(points[sel].astype(np.float64))
        return n


@dataclass(frozen=True)
class World:
    """The room and its objects; ``at(t)`` gives the snapshot that sensors at time t see."""

    room: Room
    objects: tuple[WorldObject, ...]

    def __post_init__(self) -> None:
        ids = [o.instance_id for o in self.objects]
        if len(ids) != len(set(ids)):
            raise ValueError("object instance ids must be unique")

    def at(self, t: float) -> Snapshot:
        return Snapshot(
            self.room, [(o.instance_id, o.shape_at(t)) for o in self.objects if o.present(t)]
        )

    def object(self, instance_id: int) -> WorldObject:
        for o in self.objects:
            if o.instance_id == instance_id:
                return o
        raise KeyError(f"no object with instance id {instance_id}")

    @property
    def categories(self) -> dict[int, str]:
        """Instance id -> category, the ground-truth label of every object."""
        return {o.instance_id: o.category for o in self.objects}
