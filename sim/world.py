"""The simulated world: a MuJoCo model built from a layout, ray casting and ground-truth geometry.

MuJoCo holds the scene (floor, walls, plain obstacles, the annotated objects, all static geoms of
the world body) and ``mj_multiRay`` casts a sensor's rays in one call, on the CPU, without an
OpenGL context; each hit names its geom, which names its object, so the simulated segmentation is
exact. The robot is not in the model: sensors cast from their own origins, so nothing needs
excluding. A cone has no MuJoCo primitive; it is a frustum mesh with explicit faces (MuJoCo's
implicit convex hull gave far-side hits for some rays in 4.0.1, explicit faces do not).

``SimWorld`` also carries the geometry that the collision checks and the metrics need, in the
map frame: object footprints, keep-out zones of EXTEND objects (``collision.Disc`` discs and
polygons, as ``collision.check`` takes them), hard obstacles, passable objects; and the static
map: the room's walls and plain obstacles only, never the objects, as a Nav2 cost grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from navpatch.shared.grid import GridSpec
from navpatch.shared.schemas import Action

from .collision import Disc, points_in_polygon
from .layout import Layout, ObjectSpec, Part, ShapeKind, Solid

FLOOR, WALL, OBSTACLE, OBJECT = 0, 1, 2, 3
"""Kinds of geom in ``SimWorld.geom_kind``; walls include the ceiling when a room has one."""
FREE, LETHAL, UNKNOWN = 0, 254, 255
"""Nav2 costs of the static map (the values of ``services.fusion.static_map``)."""
OBSTACLE_RGB = (150, 150, 150)
"""Colour of a plain obstacle whose layout entry names none (walls take the room's colour)."""
CONE_SEGMENTS = 24


@dataclass(frozen=True)
class RayHits:
    """First hit of each ray: ``dist`` (in units of the ray's direction length; inf on a miss),
    ``object_index`` (-1 for none, floor, walls and plain obstacles), ``geom_id`` (-1 on a miss)
    and, when asked for, unit ``normal`` (N, 3) of the surface hit, in the map frame."""

    dist: np.ndarray
    object_index: np.ndarray
    geom_id: np.ndarray
    normal: np.ndarray | None = None

    @property
    def hit(self) -> np.ndarray:
        return self.geom_id >= 0

    def __iter__(self):
        """Unpacks as ``dist, object_index, geom_id = world.cast(...)``."""
        return iter((self.dist, self.object_index, self.geom_id))


class SimWorld:
    """A layout's static scene in MuJoCo, with its ground truth.

    Object index ``i`` is ``layout.objects[i]``; instance images use ``i + 1``.
    """

    def __init__(self, layout: Layout):
        self.layout = layout
        self.objects: list[ObjectSpec] = list(layout.objects)
        self.mjcf, names = build_mjcf(layout)
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)  # geom poses; the scene never moves after this
        ng = self.model.ngeom
        self.geom_kind = np.full(ng, FLOOR, dtype=np.int8)
        self.geom_object = np.full(ng + 1, -1, dtype=np.int32)  # [-1] (a miss) stays -1
        for gid in range(ng):
            kind, index = names[mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, gid)]
            self.geom_kind[gid], self.geom_object[gid] = kind, index
        self.geom_rgb = np.clip(self.model.geom_rgba[:, :3] * 255.0, 0, 255).astype(np.float32)

        room = layout.room
        self.walls = [*room.outer_walls(), *room.walls]
        self.footprints = [o.footprint() for o in self.objects]
        self.part_footprints = [o.part_footprints() for o in self.objects]
        self.keepout: dict[int, list[np.ndarray | Disc]] = {
            i: [z.shape() for z in o.keepout] for i, o in enumerate(self.objects) if o.keepout
        }
        self.keepout_shapes = {
            f"{self.objects[i].name}/{k}": s
            for i, zs in self.keepout.items()
            for k, s in enumerate(zs)
        }
        self.hard_obstacles = {f"wall/{w.name}": w.footprint() for w in self.walls}
        self.hard_obstacles |= {f"obstacle/{s.name}": s.footprint() for s in room.obstacles}
        self.passable: dict[str, np.ndarray] = {}
        for o, parts in zip(self.objects, self.part_footprints, strict=True):
            if o.action is Action.ADD:
                self.hard_obstacles |= {f"object/{o.name}/{k}": p for k, p in enumerate(parts)}
            elif o.action is Action.REMOVE:
                self.passable |= {f"object/{o.name}/{k}": p for k, p in enumerate(parts)}

    def cast(
        self,
        origin: np.ndarray,
        dirs: np.ndarray,
        with_normals: bool = False,
        cutoff_m: float = 100.0,
    ) -> RayHits:
        """Cast rays ``origin + t * dirs[k]`` (one shared origin, as ``mj_multiRay`` takes them)
        and return the first hit of each; directions need not be unit length (``dist`` is then
        in units of their length: a camera casting (x/z, y/z, 1) rays gets z-depth). Geoms
        farther than ``cutoff_m`` from the origin are skipped."""
        vec = np.ascontiguousarray(dirs, dtype=np.float64).reshape(-1)
        n = vec.size // 3
        geom = np.empty(n, dtype=np.int32)
        dist = np.empty(n, dtype=np.float64)
        normal = np.empty(3 * n, dtype=np.float64) if with_normals else None
        pnt = np.ascontiguousarray(origin, dtype=np.float64).reshape(3)
        mujoco.mj_multiRay(
            self.model, self.data, pnt, vec, None, 1, -1, geom, dist, normal, n, cutoff_m
        )
        miss = geom < 0
        dist[miss] = np.inf
        if normal is not None:
            normal.reshape(n, 3)[miss] = 0.0  # MuJoCo leaves a missed ray's normal unwritten
        return RayHits(
            dist=dist,
            object_index=self.geom_object[geom],
            geom_id=geom,
            normal=None if normal is None else normal.reshape(n, 3),
        )

    def static_map(
        self, resolution_m: float = 0.05, margin_m: float = 0.2
    ) -> tuple[GridSpec, np.ndarray]:
        """(GridSpec, uint8 costs) of the room only: cells whose centre lies in a wall or plain
        obstacle are LETHAL, cells outside the outer walls UNKNOWN, the rest FREE. Movable and
        annotated objects are left out, as a map built before they were placed would be.
        Writable with ``services.fusion.static_map.write_map``."""
        room, res = self.layout.room, float(resolution_m)
        lo = -room.wall_thickness_m - margin_m
        i0 = math.floor(lo / res + 1e-9)  # a cell edge on the room's outer wall face
        w = math.ceil((room.size_m[0] - lo) / res - 1e-9) - i0
        h = math.ceil((room.size_m[1] - lo) / res - 1e-9) - i0
        origin = round(i0 * res, 9)
        grid = GridSpec("map", res, origin, origin, width=w, height=h)
        cx = grid.origin_x_m + (np.arange(w) + 0.5) * res
        cy = grid.origin_y_m + (np.arange(h) + 0.5) * res
        xx, yy = np.meshgrid(cx, cy)  # [row, col]: row is y
        centres = np.stack([xx.ravel(), yy.ravel()], axis=1)
        t = room.wall_thickness_m
        inside = (
            (centres[:, 0] > -t)
            & (centres[:, 0] < room.size_m[0] + t)
            & (centres[:, 1] > -t)
            & (centres[:, 1] < room.size_m[1] + t)
        )
        costs = np.where(inside, FREE, UNKNOWN).astype(np.uint8)
        for solid in [*self.walls, *room.obstacles]:
            fp = solid.footprint()
            (x0, y0), (x1, y1) = fp.min(axis=0), fp.max(axis=0)
            near = np.flatnonzero(
                (centres[:, 0] >= x0) & (centres[:, 0] <= x1)
                & (centres[:, 1] >= y0) & (centres[:, 1] <= y1)
            )  # fmt: skip
            costs[near[points_in_polygon(centres[near], fp)]] = LETHAL
        return grid, costs.reshape(h, w)


def build_mjcf(layout: Layout) -> tuple[str, dict[str, tuple[int, int]]]:
    """MJCF text of the layout's scene, and each geom name's (kind, object index)."""
    room = layout.room
    assets: dict[tuple[float, float, float], str] = {}
    geoms: list[str] = []
    names: dict[str, tuple[int, int]] = {}

    def add(name: str, kind: int, index: int, xml: str) -> None:
        names[name] = (kind, index)
        geoms.append(f'    <geom name="{name}" {xml}/>')

    add("floor", FLOOR, -1, f'type="plane" size="0 0 1" rgba="{_rgba(room.floor_rgb)}"')
    for w in [*room.outer_walls(), *room.walls]:
        add(f"wall/{w.name}", WALL, -1, _solid_xml(w, room.wall_rgb))
    if room.ceiling_height_m is not None:
        (sx, sy), t = room.size_m, room.wall_thickness_m
        add("wall/ceiling", WALL, -1, _box_xml(
            (sx / 2, sy / 2, room.ceiling_height_m + t / 2), (sx / 2 + t, sy / 2 + t, t / 2),
            0.0, room.wall_rgb))  # fmt: skip
    for s in room.obstacles:
        add(f"obstacle/{s.name}", OBSTACLE, -1, _solid_xml(s, OBSTACLE_RGB))
    for i, obj in enumerate(layout.objects):
        yaw = math.radians(obj.pose.yaw_deg)
        c, s = math.cos(yaw), math.sin(yaw)
        for k, part in enumerate(obj.parts):
            ox, oy = part.offset_m
            base = (obj.pose.x_m + c * ox - s * oy, obj.pose.y_m + s * ox + c * oy, part.z_m)
            rgb = part.color_rgb or obj.color_rgb
            add(f"object/{obj.name}/{k}", OBJECT, i,
                _part_xml(part, base, yaw + math.radians(part.yaw_deg), rgb, assets))  # fmt: skip
    mesh_xml = "".join(
        f'    <mesh name="{name}" vertex="{v}" face="{f}"/>\n'
        for name, (v, f) in ((n, _frustum(*key)) for key, n in assets.items())
    )
    text = (
        f'<mujoco model="navpatch-{layout.name}">\n  <compiler angle="radian"/>\n'
        f"  <asset>\n{mesh_xml}  </asset>\n"
        "  <worldbody>\n" + "\n".join(geoms) + "\n  </worldbody>\n</mujoco>\n"
    )
    return text, names


def _rgba(rgb) -> str:
    return " ".join(f"{c / 255:.4f}" for c in rgb) + " 1"


def _box_xml(center, half, yaw: float, rgb) -> str:
    return (
        f'type="box" pos="{_v(center)}" size="{_v(half)}" euler="0 0 {yaw:.9g}" rgba="{_rgba(rgb)}"'
    )


def _solid_xml(s: Solid, default_rgb) -> str:
    (x, y), (sx, sy, sz) = s.center_m, s.size_m
    rgb = s.color_rgb or default_rgb
    center, yaw = (x, y, s.z_m + sz / 2), math.radians(s.yaw_deg)
    if s.shape is ShapeKind.BOX:
        return _box_xml(center, (sx / 2, sy / 2, sz / 2), yaw, rgb)
    return f'type="cylinder" pos="{_v(center)}" size="{sx / 2:.9g} {sz / 2:.9g}" ' + (
        f'rgba="{_rgba(rgb)}"'
    )


def _part_xml(part: Part, base, yaw: float, rgb, assets: dict) -> str:
    """A part whose footprint centre is ``base`` (x, y, bottom z), turned by ``yaw``."""
    (sx, sy, sz), (x, y, z) = part.size_m, base
    if part.shape is ShapeKind.BOX:
        return _box_xml((x, y, z + sz / 2), (sx / 2, sy / 2, sz / 2), yaw, rgb)
    if part.shape is ShapeKind.CYLINDER:
        return (
            f'type="cylinder" pos="{_v((x, y, z + sz / 2))}" size="{sx / 2:.9g} {sz / 2:.9g}" '
            f'rgba="{_rgba(rgb)}"'
        )
    key = (sx, part.top_diameter_m, sz)
    mesh = assets.setdefault(key, f"frustum{len(assets)}")
    return (
        f'type="mesh" mesh="{mesh}" pos="{_v((x, y, z))}" euler="0 0 {yaw:.9g}" rgba="{_rgba(rgb)}"'
    )


def _frustum(base_d: float, top_d: float, height: float) -> tuple[str, str]:
    """Vertices (base ring at z 0, top ring at ``height``) and outward-facing triangles."""
    n = CONE_SEGMENTS
    ang = np.arange(n) * (2 * math.pi / n)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    verts = [(*(ring[k] * base_d / 2), 0.0) for k in range(n)]
    verts += [(*(ring[k] * top_d / 2), height) for k in range(n)]
    faces = []
    for k in range(n):
        k1 = (k + 1) % n
        faces += [(k, k1, n + k1), (k, n + k1, n + k)]
    faces += [(0, k + 1, k) for k in range(1, n - 1)]  # base, facing down
    faces += [(n, n + k, n + k + 1) for k in range(1, n - 1)]  # top, facing up
    return " ".join(_v(p) for p in verts), " ".join(f"{a} {b} {c}" for a, b, c in faces)


def _v(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)
