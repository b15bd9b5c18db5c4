"""The MuJoCo world and the layout files, pinned to geometry worked out by hand.

Ray casting against a box face, a turned box's corner, a cone's side, the floor, a wall and the
open sky; the static map (walls in, objects out, outside unknown, map_server round trip); the
shipped layouts against SPEC's evaluation (17 instances: 8 ADD, 3 REMOVE, 6 EXTEND), the
validity rules of the loader, and the curtain rule: where a route has a curtain, the curtain
closes the only passage between start and goal.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from pydantic import ValidationError
from scipy import ndimage

from navpatch.services.fusion.static_map import load_map, write_map
from navpatch.shared.schemas import Action
from navpatch.sim.collision import Disc, polygons_intersect
from navpatch.sim.layout import (
    EXTENT_M,
    Layout,
    keepout_contains,
    load_layout,
    shipped_layouts,
    spec_keepout,
)
from navpatch.sim.world import FLOOR, LETHAL, OBJECT, OBSTACLE, UNKNOWN, WALL, SimWorld

ROBOT_HALF_WIDTH_M = 0.25  # SPEC's base: about 0.74 x 0.50 m
CONE_PARTS = [
    {"shape": "cylinder", "size_m": [0.30, 0.30, 0.03]},
    {"shape": "cone", "size_m": [0.26, 0.26, 0.60], "z_m": 0.03, "top_diameter_m": 0.04},
]


def make_layout(objects=(), obstacles=(), walls=(), size=(10.0, 10.0)) -> Layout:
    return Layout.model_validate(
        {
            "name": "test",
            "room": {"size_m": size, "obstacles": list(obstacles), "walls": list(walls)},
            "objects": list(objects),
            "start": {"x_m": 1.0, "y_m": 1.0},
            "goal": {"x_m": 9.0, "y_m": 9.0},
        }
    )


def obj(name, x, y, parts, action="ADD", yaw=0.0, **kw) -> dict:
    return {
        "name": name,
        "category": name,
        "phrase": f"a {name}",
        "action": action,
        "pose": {"x_m": x, "y_m": y, "yaw_deg": yaw},
        "color_rgb": [200, 100, 50],
        "parts": parts,
        **kw,
    }


@pytest.fixture(scope="module")
def world() -> SimWorld:
    return SimWorld(
        make_layout(
            objects=[
                obj("crate", 5.0, 8.0, [{"size_m": [0.4, 0.4, 0.4]}]),
                obj("turned", 5.0, 2.0, [{"size_m": [0.4, 0.4, 0.4]}], yaw=45.0),
                obj(
                    "cone",
                    5.0,
                    5.0,
                    CONE_PARTS,
                    action="EXTEND",
                    mode="AROUND",
                    extent="small",
                    keepout=[{"kind": "disc", "center_m": [5.0, 5.0], "radius_m": 0.45}],
                ),
            ],
            obstacles=[{"name": "shelf", "center_m": [8.0, 5.0], "size_m": [1.0, 1.0, 1.0]}],
        )
    )


def cast1(world, origin, direction, **kw):
    return world.cast(np.asarray(origin, float), np.asarray([direction], float), **kw)


def test_ray_hits_the_box_it_points_at(world):
    hits = cast1(world, (2.0, 8.0, 0.2), (1.0, 0.0, 0.0))
    assert hits.dist[0] == pytest.approx(2.8, abs=1e-9)  # face at x = 5 - 0.2
    assert hits.object_index[0] == 0 and world.geom_kind[hits.geom_id[0]] == OBJECT
    dist, index, geom = cast1(world, (2.0, 8.0, 0.2), (2.0, 0.0, 0.0))  # in direction lengths
    assert dist[0] == pytest.approx(1.4, abs=1e-9) and index[0] == 0 and geom[0] >= 0


def test_ray_misses_what_it_passes(world):
    over = cast1(world, (2.0, 8.0, 0.5), (1.0, 0.0, 0.0))  # above the 0.4 m crate
    assert over.object_index[0] == -1 and world.geom_kind[over.geom_id[0]] == WALL
    assert over.dist[0] == pytest.approx(8.0, abs=1e-9)  # east wall's inner face, x = 10
    sky = cast1(world, (2.0, 8.0, 0.5), (0.0, 0.0, 1.0))
    assert not sky.hit[0] and sky.dist[0] == math.inf and sky.geom_id[0] == -1
    assert sky.object_index[0] == -1


def test_floor_wall_obstacle_turned_box_cone_and_normals(world):
    dirs = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    hits = world.cast(np.array([2.0, 5.0, 0.3]), dirs, with_normals=True)
    assert hits.dist[0] == pytest.approx(0.3) and world.geom_kind[hits.geom_id[0]] == FLOOR
    assert hits.dist[1] == pytest.approx(2.0) and world.geom_kind[hits.geom_id[1]] == WALL
    # the cone's side at z = 0.3: radius 0.13 - 0.11 * 0.27 / 0.60 (the mesh's flats lie within
    # cos(7.5 deg) of the circle)
    r = 0.13 - 0.11 * (0.3 - 0.03) / 0.60
    assert hits.object_index[2] == 2
    assert 3.0 - r <= hits.dist[2] <= 3.0 - r * math.cos(math.pi / 24) + 1e-9
    np.testing.assert_allclose(hits.normal[0], [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(hits.normal[1], [1, 0, 0], atol=1e-9)
    shelf = cast1(world, (6.0, 5.2, 0.5), (1.0, 0.0, 0.0))
    assert shelf.dist[0] == pytest.approx(1.5) and world.geom_kind[shelf.geom_id[0]] == OBSTACLE
    assert shelf.object_index[0] == -1
    corner = cast1(world, (2.0, 2.0, 0.2), (1.0, 0.0, 0.0))  # 45 degree box: a corner first
    assert corner.dist[0] == pytest.approx(3.0 - 0.2 * math.sqrt(2), abs=1e-9)


def test_ground_truth_geometry(world):
    assert set(world.keepout) == {2} and isinstance(world.keepout[2][0], Disc)
    assert {k.split("/")[0] for k in world.hard_obstacles} == {"wall", "obstacle", "object"}
    assert "object/crate/0" in world.hard_obstacles and not world.passable
    np.testing.assert_allclose(world.footprints[0].min(axis=0), [4.8, 7.8])
    np.testing.assert_allclose(world.footprints[0].max(axis=0), [5.2, 8.2])


def test_static_map_holds_the_room_not_the_objects(world, tmp_path):
    grid, costs = world.static_map(0.05)
    assert costs.dtype == np.uint8 and costs.shape == grid.shape

    def cost(x, y):
        r, c = grid.world_to_cell(np.array([[x, y]]))
        return costs[r[0], c[0]]

    assert cost(-0.05, 5.0) == LETHAL and cost(10.05, 5.0) == LETHAL  # outer walls
    assert cost(8.0, 5.0) == LETHAL  # the plain obstacle
    assert cost(5.0, 8.0) == 0 and cost(5.0, 5.0) == 0 and cost(5.0, 2.0) == 0  # objects
    assert cost(-0.25, 5.0) == UNKNOWN and cost(2.0, 2.0) == 0
    back = load_map(write_map(tmp_path / "room.yaml", grid, costs))
    assert back.grid == grid and np.array_equal(back.costs, costs)


@pytest.fixture(scope="module")
def shipped():
    return {name: SimWorld(load_layout(name)) for name in shipped_layouts()}


def test_spec_instances_17_of_them_8_add_3_remove_6_extend(shipped):
    counts = {w.layout.name: w.layout.counts for w in shipped.values()}
    assert set(counts) == {"Mixed-A", "Mixed-B", "ADD-focused", "REMOVE-focused", "EXTEND-focused"}
    per = {name: (c[Action.ADD], c[Action.REMOVE], c[Action.EXTEND]) for name, c in counts.items()}
    assert per == {
        "Mixed-A": (1, 1, 2),
        "Mixed-B": (3, 1, 1),
        "ADD-focused": (3, 0, 0),
        "REMOVE-focused": (0, 1, 0),
        "EXTEND-focused": (1, 0, 3),
    }
    totals = np.sum(list(per.values()), axis=0)
    assert totals.tolist() == [8, 3, 6] and totals.sum() == 17
    assert load_layout("Mixed-A").name == "Mixed-A"  # by name as well as by file stem


@pytest.mark.parametrize("name", sorted(shipped_layouts()))
def test_layout_is_valid_and_start_goal_free(shipped, name):
    w = shipped[name]
    lay, solids = w.layout, w.walls + list(w.layout.room.obstacles)
    sx, sy = lay.room.size_m
    assert 8.0 <= sx <= 12.0 and 4.0 <= sy <= 6.0
    assert 6.0 <= np.hypot(*(lay.goal.xy - lay.start.xy)) <= 9.0
    for o in lay.objects:
        assert o.category and o.phrase and len(o.color_rgb) == 3
        for fp in o.part_footprints():
            assert lay.room.inside(fp).all()
            assert not any(polygons_intersect(fp, s.footprint()) for s in solids), o.name
    grid, costs = w.static_map(lay.static_map.resolution_m)
    for pose in (lay.start, lay.goal):
        r, c = grid.world_to_cell(pose.xy[None])
        around = costs[r[0] - 5 : r[0] + 6, c[0] - 5 : c[0] + 6]  # 0.25 m each way
        assert (around == 0).all(), f"{name}: robot at {pose} not free in the static map"
        assert not keepout_contains([z for o in lay.objects for z in o.keepout], pose.xy).any()


@pytest.mark.parametrize("name", sorted(shipped_layouts()))
def test_keepout_contains_footprint_and_follows_spec(shipped, name):
    for o in shipped[name].objects:
        if o.action is not Action.EXTEND:
            continue
        assert keepout_contains(o.keepout, o.footprint()).all()
        expected = spec_keepout(o, tuple(shipped[name].layout.start.xy))
        assert len(expected) == len(o.keepout)
        for got, want in zip(o.keepout, expected, strict=True):
            if want.kind == "disc":
                assert got.radius_m == pytest.approx(o.radius_m + EXTENT_M[o.extent], abs=0.01)
                assert got.center_m == pytest.approx(want.center_m)
            else:
                same = [np.unique(np.round(z.shape(), 2), axis=0) for z in (got, want)]
                np.testing.assert_allclose(*same, atol=0.011)  # as vertex sets


@pytest.mark.parametrize("name", sorted(shipped_layouts()))
def test_route_is_open_and_only_through_the_curtain(shipped, name):
    """In free space inflated by the robot's half width, start and goal are connected; no longer
    once the must-pass curtains are blocked too; still connected when every ADD object and
    keep-out zone is blocked (curtains passable), so a collision-free route exists."""
    w = shipped[name]
    grid, costs = w.static_map(0.05)
    curtains = [i for i, o in enumerate(w.objects) if o.must_pass]
    assert bool(curtains) == any(o.action is Action.REMOVE for o in w.objects)
    blocked = costs != 0
    closed = _raster(grid, blocked, [p for i in curtains for p in w.part_footprints[i]])
    # every hard object and keep-out zone too: the route stays open (through the curtain)
    hard = [p for k, p in w.hard_obstacles.items() if k.startswith("object/")]
    zones = [z for zs in w.keepout.values() for z in zs]
    feasible = _raster(grid, blocked, hard + [z for z in zones if not isinstance(z, Disc)])
    rows, cols = np.mgrid[0 : grid.height, 0 : grid.width] + 0.5
    xc, yc = grid.origin_x_m + cols * 0.05, grid.origin_y_m + rows * 0.05
    for d in (z for z in zones if isinstance(z, Disc)):
        feasible |= np.hypot(xc - d.x, yc - d.y) <= d.radius + 0.05 / math.sqrt(2)
    disk = np.hypot(*np.mgrid[-5:6, -5:6]) <= ROBOT_HALF_WIDTH_M / 0.05
    cell = lambda p: tuple(np.concatenate(grid.world_to_cell(p.xy[None])))  # noqa: E731
    for grown, connected in ((blocked, True), (closed, not curtains), (feasible, True)):
        labels, _ = ndimage.label(~ndimage.binary_dilation(grown, disk))
        same = labels[cell(w.layout.start)] == labels[cell(w.layout.goal)] != 0
        assert same == connected, name


def _raster(grid, base: np.ndarray, polygons) -> np.ndarray:
    """``base`` or'ed with every cell a polygon's outline or inside touches (thin ones too)."""
    out = base.astype(np.uint8)
    for fp in polygons:
        px = np.round(((fp - grid.origin_x_m) / grid.resolution_m - 0.5) * 256).astype(np.int32)
        cv2.fillPoly(out, [px], 1, lineType=cv2.LINE_8, shift=8)
    return out.astype(bool)


def test_loader_rejects_bad_layouts():
    box = [{"size_m": [0.4, 0.4, 0.4]}]
    with pytest.raises(ValidationError, match="overlaps shelf"):
        make_layout(
            [obj("crate", 8.0, 5.0, box)],
            obstacles=[{"name": "shelf", "center_m": [8.0, 5.0], "size_m": [1, 1, 1]}],
        )
    with pytest.raises(ValidationError, match="needs mode, extent and keepout"):
        make_layout([obj("cone", 5.0, 5.0, box, action="EXTEND", mode="AROUND")])
    with pytest.raises(ValidationError, match="misses its footprint"):
        make_layout(
            [
                obj(
                    "cone",
                    5.0,
                    5.0,
                    box,
                    action="EXTEND",
                    mode="AROUND",
                    extent="small",
                    keepout=[{"kind": "disc", "center_m": [5.0, 5.0], "radius_m": 0.1}],
                )
            ]
        )
    with pytest.raises(ValidationError, match="outside the room"):
        make_layout([obj("crate", 9.9, 5.0, box)])
    with pytest.raises(ValidationError, match="only a REMOVE object"):
        make_layout([obj("crate", 5.0, 5.0, box, must_pass=True)])
    with pytest.raises(ValidationError, match="Extra inputs"):
        make_layout([obj("crate", 5.0, 5.0, box, colour="red")])
    with pytest.raises(ValueError, match="shipped layouts"):
        load_layout("no_such_layout")
