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
from dataclasses import dataclass

import numpy as np

from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel

from .shapes import T_MIN, Box, Shape

FLOOR, ROOM = 0, 1
"""Primitive indices of the floor and the room walls in every snapshot; objects follow."""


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
