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


def _slabs(o, d, half) -> tuple[np.ndarray, np.ndarray]:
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
        t_near, t_far = _slabs((ox, oy, o[2] - self.center[2]), (dx, dy, d[2]), half)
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
        """Which (N, 2) ground points lie strictly inside the walls."""
        x, y = np.asarray(xy, dtype=np.float64).reshape(-1, 2).T
        return (x > 0) & (x < self.size_x_m) & (y > 0) & (y < self.size_y_m)

    def intersect(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Wall hits, same array layout as ``Box.intersect``. From inside the room this is the
        exit through the inner faces, one cheap pass for all four walls; from outside (or above
        the walls) it is the nearest wall box by the slab method."""
        starts = np.stack(np.broadcast_arrays(o[0], o[1]), axis=-1).reshape(-1, 2)
        if not self.contains(starts).all() or np.any(o[2] > self.wall_height_m):
            t = np.full(d.shape[1:], np.inf, dtype=d.dtype)
            for wall in self.walls():
                t = np.minimum(t, wall.intersect(o, d))
            return t
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_x, inv_y = 1.0 / d[0], 1.0 / d[1]
            # the origin is inside, so of the two faces of an axis the exit is the positive one
            tx = np.fmax((self.size_x_m - o[0]) * inv_x, -o[0] * inv_x)
            ty = np.fmax((self.size_y_m - o[1]) * inv_y, -o[1] * inv_y)
        t = np.fmin(tx, ty)
        z = o[2] + t * d[2]
        return np.where((z >= 0.0) & (z <= self.wall_height_m), t, np.inf).astype(d.dtype)

    def normals(self, points: np.ndarray) -> np.ndarray:
        """Normals of the inner faces (pointing into the room) at (N, 3) wall points."""
        x, y = points[:, 0], points[:, 1]
        face = np.stack([x, self.size_x_m - x, y, self.size_y_m - y], 1).argmin(axis=1)
        return np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])[face]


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


class Snapshot:
    """The world frozen at one instant: the floor, the room, then every present object."""

    def __init__(self, room: Room, objects: list[tuple[int, Shape]]):
        self.room = room
        self.shapes: list[Shape] = [s for _, s in objects]
        self.ids = np.array([0, 0] + [i for i, _ in objects], dtype=np.int32)
        self._ids_by_prim = np.concatenate([[0], self.ids]).astype(np.int32)  # [0] for a miss

    def cast(
        self, origin: np.ndarray, dirs: np.ndarray, dir_norms: np.ndarray | None = None
    ) -> RayHits:
        """Nearest hit of each ray ``origin + t * dirs[k]``.

        ``origin`` is (3,), shared by every ray (a sensor), or (N, 3); ``dirs`` is (N, 3) in
        float32 or float64, which sets the precision. ``dir_norms`` (N,) saves recomputing the
        direction lengths when the caller knows them (a camera's fixed rays).
        """
        dirs = np.asarray(dirs)
        dtype = dirs.dtype if dirs.dtype in (np.float32, np.float64) else np.float64
        d = np.ascontiguousarray(dirs.T, dtype=dtype)  # (3, N) component rows
        single = np.ndim(origin) == 1
        o = np.asarray(origin, dtype=dtype)
        o = o.reshape(3, 1) if single else np.ascontiguousarray(o.T)
        # floor z = 0, seen from above; then the walls; then each object
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[2] / d[2]
        t = np.where((t > T_MIN) & (d[2] < 0), t, np.inf)
        prim = np.where(t < np.inf, np.int16(FLOOR), np.int16(-1))
        t_room = self.room.intersect(o, d)
        closer = t_room < t
        t = np.where(closer, t_room, t)
        prim = np.where(closer, np.int16(ROOM), prim)
        if single and self.shapes and dir_norms is None:
            dir_norms = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        for k, shape in enumerate(self.shapes):
            if single:
                rays = self._candidates(shape, o[:, 0], d, dir_norms)
                tk = shape.intersect(o, d[:, rays])
            else:
                rays = np.arange(d.shape[1])
                tk = shape.intersect(o, d)
            closer = tk < t[rays]
            t[rays[closer]] = tk[closer]
            prim[rays[closer]] = 2 + k
        return RayHits(t=t, prim=prim, instance=self._ids_by_prim[prim + 1])

    @staticmethod
    def _candidates(shape: Shape, origin, d: np.ndarray, norms: np.ndarray) -> np.ndarray:
        """Indices of rays inside the cone from ``origin`` around the shape's bounding sphere."""
        centre, radius = shape.bounding_sphere()
        v = centre - origin.astype(np.float64)
        dist = float(np.linalg.norm(v))
        if dist <= radius:
            return np.arange(d.shape[1])
        cos_half = math.sqrt(1.0 - (radius / dist) ** 2)
        along = v.astype(d.dtype) @ d
        return np.flatnonzero(along >= norms * (dist * cos_half - 1e-6))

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
