"""Layout files of the simulated evaluation: their schema, the loader, the shipped layouts.

Over 300 lines because the layout file's schema (a model per section) is one document.

A layout is one YAML file (``sim/layouts/*.yaml``, documented in ``sim/layouts/README.md``): a
walled room with inner walls and plain obstacles (what the static map holds), the annotated
objects NavPatch must correct (category, detection phrase, pose, parts, colour, the action it
should get and, for EXTEND, mode, extent and the ground-truth keep-out zone), and the robot's
start and goal. A user adds a layout by adding a file; ``shipped_layouts`` lists them by name.

The loader checks what a hand-written file gets wrong: object names unique, EXTEND fields present
only on EXTEND objects, start, goal and every object inside the room, no object overlapping a
wall or a plain obstacle, every keep-out zone containing its object's footprint. Geometry is in
the map frame: the room's interior is ``[0, size_x] x [0, size_y]``, z up, yaw about z.
"""

from __future__ import annotations

import math
from enum import StrEnum
from functools import cached_property
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from navpatch.errors import from_validation, read_yaml
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel

from .collision import Disc, points_in_polygon, polygons_intersect
from .shapes2d import convex_hull, densify, on_boundary, primitive_footprint

LAYOUT_DIR = Path(__file__).with_name("layouts")
EXTENT_M = {ExtentLevel.SMALL: 0.30, ExtentLevel.MEDIUM: 0.80, ExtentLevel.LARGE: 1.50}
"""SPEC's EXTEND extents, metres; ground-truth keep-out zones are built with these."""
"""Vertices of the polygon that stands for a round footprint (cylinder or cone base)."""

Metres = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Vec2 = tuple[Metres, Metres]
Rgb = tuple[
    Annotated[int, Field(ge=0, le=255)],
    Annotated[int, Field(ge=0, le=255)],
    Annotated[int, Field(ge=0, le=255)],
]


class Spec(BaseModel):
    """Base of the schema: unknown keys are errors, so a typo in a file is reported."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class ShapeKind(StrEnum):
    """Primitive of a part. ``cone`` is a frustum (base and top diameters): MuJoCo has no cone."""

    BOX = "box"
    CYLINDER = "cylinder"
    CONE = "cone"


class Pose2D(Spec):
    x_m: Metres
    y_m: Metres
    yaw_deg: Metres = 0.0

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])


class Solid(Spec):
    """A wall segment or plain obstacle: one primitive in the map frame, part of the static map.

    ``size_m`` is (length x, width y, height) for a box, (diameter, diameter, height) for a
    cylinder; ``z_m`` is the height of its bottom.
    """

    name: str = Field(min_length=1)
    shape: Literal[ShapeKind.BOX, ShapeKind.CYLINDER] = ShapeKind.BOX
    center_m: Vec2
    size_m: tuple[Positive, Positive, Positive]
    z_m: Metres = 0.0
    yaw_deg: Metres = 0.0
    color_rgb: Rgb | None = Field(None, description="default: wall colour, or obstacle grey")

    def footprint(self) -> np.ndarray:
        box = self.shape is ShapeKind.BOX
        return primitive_footprint(box, self.center_m, self.size_m, math.radians(self.yaw_deg))


class Part(Spec):
    """One primitive of an object, placed in the object's frame (its pose)."""

    shape: ShapeKind = ShapeKind.BOX
    size_m: tuple[Positive, Positive, Positive]
    offset_m: Vec2 = (0.0, 0.0)
    z_m: Metres = Field(0.0, ge=0.0, description="height of the part's bottom")
    yaw_deg: Metres = 0.0
    top_diameter_m: Positive = Field(0.04, description="cone only: diameter of the flat top")
    color_rgb: Rgb | None = Field(None, description="defaults to the object's colour")

    @model_validator(mode="after")
    def _round_is_round(self):
        if self.shape is not ShapeKind.BOX and self.size_m[0] != self.size_m[1]:
            raise ValueError(f"a {self.shape} needs size_m[0] == size_m[1] (its diameter)")
        return self


class KeepoutDisc(Spec):
    kind: Literal["disc"] = "disc"
    center_m: Vec2
    radius_m: Positive

    def shape(self) -> Disc:
        return Disc(self.center_m[0], self.center_m[1], self.radius_m)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        d = np.asarray(xy, dtype=np.float64).reshape(-1, 2) - np.asarray(self.center_m)
        return np.hypot(d[:, 0], d[:, 1]) <= self.radius_m + 1e-9


class KeepoutPolygon(Spec):
    kind: Literal["polygon"] = "polygon"
    vertices_m: list[Vec2] = Field(min_length=3)

    def shape(self) -> np.ndarray:
        return np.asarray(self.vertices_m, dtype=np.float64)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return points_in_polygon(pts, self.shape()) | on_boundary(pts, self.shape())


KeepoutZone = Annotated[KeepoutDisc | KeepoutPolygon, Field(discriminator="kind")]


class ObjectSpec(Spec):
    """An annotated object: what it is, where, what it looks like, and what NavPatch should do.

    ``must_pass`` marks a REMOVE object that closes a passage of the route (the robot must pass
    through it: SPEC's curtain rule). ``keepout`` is the ground-truth keep-out zone of an EXTEND
    object, a union of discs and polygons (see ``spec_keepout`` for SPEC's shapes).
    """

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$")
    category: str = Field(min_length=1, max_length=64)
    phrase: str = Field(min_length=1, max_length=128)
    action: Action
    pose: Pose2D
    color_rgb: Rgb
    parts: list[Part] = Field(min_length=1)
    mode: ExtendMode | None = None
    extent: ExtentLevel | None = None
    keepout: list[KeepoutZone] = Field(default_factory=list)
    must_pass: bool = False
    note: str = ""

    @model_validator(mode="after")
    def _action_fields(self):
        extend = self.action is Action.EXTEND
        if extend and (self.mode is None or self.extent is None or not self.keepout):
            raise ValueError(f"EXTEND object {self.name} needs mode, extent and keepout")
        if not extend and (self.mode or self.extent or self.keepout):
            raise ValueError(f"{self.name}: mode, extent and keepout belong to EXTEND objects")
        if self.must_pass and self.action is not Action.REMOVE:
            raise ValueError(f"{self.name}: only a REMOVE object can be must_pass")
        return self

    def part_footprints(self) -> list[np.ndarray]:
        """Ground polygon (K, 2) of every part, in the map frame."""
        yaw = math.radians(self.pose.yaw_deg)
        c, s = math.cos(yaw), math.sin(yaw)
        out = []
        for p in self.parts:
            ox, oy = p.offset_m
            center = (self.pose.x_m + c * ox - s * oy, self.pose.y_m + s * ox + c * oy)
            box, turn = p.shape is ShapeKind.BOX, yaw + math.radians(p.yaw_deg)
            out.append(primitive_footprint(box, center, p.size_m, turn))
        return out

    def footprint(self) -> np.ndarray:
        """Convex hull (K, 2, counter-clockwise) of the parts' footprints: the object's outline."""
        return convex_hull(np.concatenate(self.part_footprints()))

    @property
    def height_m(self) -> float:
        return max(p.z_m + p.size_m[2] for p in self.parts)

    @property
    def radius_m(self) -> float:
        """r_obj of the ground truth: farthest footprint point from the pose (the anchor)."""
        pts = np.concatenate(self.part_footprints()) - self.pose.xy
        return float(np.hypot(pts[:, 0], pts[:, 1]).max())


class RoomSpec(Spec):
    """The room: interior size, outer walls, inner walls (partitions) and plain obstacles."""

    size_m: tuple[Positive, Positive]
    wall_thickness_m: Positive = 0.10
    wall_height_m: Positive = 2.5
    ceiling_height_m: Positive | None = Field(None, description="None: open above the walls")
    wall_rgb: Rgb = (196, 188, 170)
    floor_rgb: Rgb = (128, 126, 120)
    walls: list[Solid] = Field(default_factory=list)
    obstacles: list[Solid] = Field(default_factory=list)

    def outer_walls(self) -> list[Solid]:
        """The four outer wall boxes; they overlap at the corners so the room is closed."""
        (sx, sy), w, h = self.size_m, self.wall_thickness_m, self.wall_height_m
        boxes = {
            "outer_south": ((sx / 2, -w / 2), (sx + 2 * w, w, h)),
            "outer_north": ((sx / 2, sy + w / 2), (sx + 2 * w, w, h)),
            "outer_west": ((-w / 2, sy / 2), (w, sy + 2 * w, h)),
            "outer_east": ((sx + w / 2, sy / 2), (w, sy + 2 * w, h)),
        }
        return [Solid(name=n, center_m=c, size_m=sz) for n, (c, sz) in boxes.items()]

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """Which (N, 2) points lie strictly inside the interior."""
        x, y = np.asarray(xy, dtype=np.float64).reshape(-1, 2).T
        return (x > 0) & (x < self.size_m[0]) & (y > 0) & (y < self.size_m[1])


class StaticMapSpec(Spec):
    """Where the static map comes from: ``room`` = rasterized walls and plain obstacles only."""

    source: Literal["room"] = "room"
    resolution_m: Positive = 0.05


class Layout(Spec):
    """One evaluation layout (a fixed arrangement and goal), as read from its YAML file."""

    schema_version: Literal[1] = 1
    name: str = Field(min_length=1)
    description: str = ""
    room: RoomSpec
    objects: list[ObjectSpec] = Field(default_factory=list)
    start: Pose2D
    goal: Pose2D
    static_map: StaticMapSpec = StaticMapSpec()

    @model_validator(mode="after")
    def _consistent(self):
        names = [o.name for o in self.objects]
        if len(names) != len(set(names)):
            raise ValueError(f"layout {self.name}: object names must be unique, got {names}")
        for label, pose in (("start", self.start), ("goal", self.goal)):
            if not self.room.inside(pose.xy)[0]:
                raise ValueError(f"layout {self.name}: {label} lies outside the room")
        solids = [*self.room.walls, *self.room.obstacles]
        for label, pose in (("start", self.start), ("goal", self.goal)):
            for solid in solids:  # the planner could never reach it: a timeout, not an error
                if points_in_polygon(pose.xy, solid.footprint())[0]:
                    raise ValueError(f"layout {self.name}: {label} lies inside {solid.name}")
        for obj in self.objects:
            for fp in obj.part_footprints():
                if not self.room.inside(fp).all():
                    raise ValueError(f"layout {self.name}: {obj.name} reaches outside the room")
                for solid in solids:
                    if polygons_intersect(fp, solid.footprint()):
                        raise ValueError(f"layout {self.name}: {obj.name} overlaps {solid.name}")
            if obj.keepout and not keepout_contains(obj.keepout, densify(obj.footprint())).all():
                raise ValueError(f"layout {self.name}: keepout of {obj.name} misses its footprint")
        return self

    @cached_property
    def counts(self) -> dict[Action, int]:
        """Annotated instances per action."""
        return {a: sum(o.action is a for o in self.objects) for a in Action}


def load_layout(source: str | Path) -> Layout:
    """A layout from a YAML path, or a shipped one by file stem or name (``mixed_a``, Mixed-A)."""
    path = Path(source)
    if not path.is_file():
        shipped = shipped_layouts()
        key = str(source).lower().replace("-", "_")
        if key not in shipped:
            raise ValueError(f"no layout file {source!r}; shipped layouts: {sorted(shipped)}")
        path = shipped[key]
    data = read_yaml(path, "layout file")
    try:
        return Layout.model_validate(data)
    except ValidationError as exc:  # objects by name, not by index, and the file named
        raise from_validation(exc, path, data, Layout) from None


def shipped_layouts() -> dict[str, Path]:
    """Every layout file in ``sim/layouts``, by file stem, sorted."""
    return {p.stem: p for p in sorted(LAYOUT_DIR.glob("*.yaml"))}


def keepout_contains(zones: list[KeepoutZone], xy: np.ndarray) -> np.ndarray:
    """Which (N, 2) points lie in the union of the zones (boundary included)."""
    inside = np.zeros(len(np.asarray(xy).reshape(-1, 2)), dtype=bool)
    for zone in zones:
        inside |= zone.contains(xy)
    return inside


def spec_keepout(obj: ObjectSpec, robot_xy: tuple[float, float]) -> list[KeepoutZone]:
    """SPEC's EXTEND shape for ``obj`` seen from ``robot_xy``: anchor = the object's pose,
    r_obj = ``obj.radius_m``, u = unit vector from the robot to the anchor. A layout author can
    paste the result (rounded) into a file as the ground-truth keep-out zone."""
    a, r, e = obj.pose.xy, obj.radius_m, EXTENT_M[obj.extent]
    if obj.mode is ExtendMode.AROUND:
        return [KeepoutDisc(center_m=tuple(a), radius_m=r + e)]
    u = (a - np.asarray(robot_xy, dtype=np.float64)) / np.linalg.norm(a - np.asarray(robot_xy))
    n = np.array([-u[1], u[0]])
    if obj.mode is ExtendMode.ACROSS:
        corners = [a + su * r * u + sn * (r + e) * n for su, sn in ((-1, -1), (1, -1), (1, 1))]
        corners.append(a - r * u + (r + e) * n)
        return [KeepoutPolygon(vertices_m=[tuple(c) for c in corners])]
    far = float(((obj.footprint() - a) @ u).max())
    rect = [a + far * u - r * n, a + (far + e) * u - r * n, a + (far + e) * u + r * n]
    rect.append(a + far * u + r * n)
    hull = obj.footprint()
    return [
        KeepoutPolygon(vertices_m=[tuple(c) for c in rect]),
        KeepoutPolygon(vertices_m=[tuple(c) for c in hull]),
    ]
