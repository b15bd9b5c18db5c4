"""Fusion stage on tiny grids: static map reading, obstacle layer, overlay rules, inflation.

Over 300 lines because each overlay rule has its own hand-worked grid.

Every expected value below is worked out by hand in the comment beside it.
"""

from __future__ import annotations

import enum

import cv2
import numpy as np
import pytest
import yaml

from navpatch.services.fusion.config import FusionConfig
from navpatch.services.fusion.core import FusionCore
from navpatch.services.fusion.obstacle_layer import ObstacleLayer
from navpatch.services.fusion.overlay import inflation_kernel
from navpatch.services.fusion.static_map import (
    StaticMap,
    image_to_occupancy,
    load_map,
    read_map_yaml,
    static_map_from_config,
    write_map,
)
from navpatch.shared.grid import GridSpec, Region

RES = 0.05


def write_yaml(path, image="map.pgm", **over):
    doc = {
        "image": image,
        "resolution": 0.1,
        "origin": [1.0, -2.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.25,
    }
    doc.update(over)
    doc = {k: v for k, v in doc.items() if v is not None}
    path.write_text(yaml.safe_dump(doc))
    return path


# static map ---------------------------------------------------------------------------------


def test_write_then_load_round_trips_and_flips_rows(tmp_path):
    grid = GridSpec("map", RES, 1.0, -2.0, width=4, height=3)
    costs = np.array(
        [[254, 0, 0, 0], [0, 255, 0, 0], [0, 0, 0, 254]], dtype=np.uint8
    )  # row 0 is y = -2.0 (the bottom of the map)
    assert write_map(tmp_path / "m.yaml", grid, costs) == tmp_path / "m.yaml"

    pixels = cv2.imread(str(tmp_path / "m.pgm"), cv2.IMREAD_UNCHANGED)
    # image row 0 is the top of the map = grid row 2; map_saver pixels: 0 occupied, 254 free
    assert pixels.tolist() == [[254, 254, 254, 0], [254, 205, 254, 254], [0, 254, 254, 254]]

    loaded = load_map(tmp_path / "m.yaml")
    assert loaded.grid == grid
    assert np.array_equal(loaded.costs, costs)


def test_trinary_thresholds_and_row_flip(tmp_path):
    # p = (255 - pixel) / 255, occupied when p > 0.65, free when p < 0.25, else unknown:
    #   0 -> 1.0 occupied; 89 -> 0.651 occupied; 90 -> 0.647 unknown; 128 -> 0.498 unknown;
    #   191 -> 0.251 unknown; 192 -> 0.247 free; 255 -> 0.0 free
    top = [0, 89, 90, 128, 191, 192, 255]
    bottom = [255, 255, 255, 255, 255, 255, 0]
    cv2.imwrite(str(tmp_path / "map.pgm"), np.array([top, bottom], dtype=np.uint8))
    m = load_map(write_yaml(tmp_path / "map.yaml"))
    assert m.grid.shape == (2, 7)
    assert (m.grid.origin_x_m, m.grid.origin_y_m, m.grid.resolution_m) == (1.0, -2.0, 0.1)
    assert m.costs[0].tolist() == [0, 0, 0, 0, 0, 0, 254]  # bottom image row is grid row 0
    assert m.costs[1].tolist() == [254, 254, 255, 255, 255, 0, 0]

    free_unknown = load_map(tmp_path / "map.yaml", track_unknown_space=False)
    assert free_unknown.costs[1].tolist() == [254, 254, 0, 0, 0, 0, 0]


def test_negate_reads_white_as_occupied(tmp_path):
    # negate: p = pixel / 255: 255 -> 1.0 occupied; 166 -> 0.651 occupied; 165 -> 0.647 unknown;
    # 0 -> 0.0 free
    cv2.imwrite(str(tmp_path / "map.pgm"), np.array([[255, 166, 165, 0]], dtype=np.uint8))
    m = load_map(write_yaml(tmp_path / "map.yaml", negate=1))
    assert m.costs.tolist() == [[254, 254, 255, 0]]


def test_trinary_averages_alpha_in_and_scale_interpolates(tmp_path):
    # BGRA white fully transparent: shade = (255 + 255 + 255 + 0) / 4 / 255 = 0.75, p = 0.25:
    # neither > 0.65 nor < 0.25, so unknown. Opaque white: p = 0 free.
    bgra = np.array([[[255, 255, 255, 0], [255, 255, 255, 255]]], dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "map.png"), bgra)
    m = load_map(write_yaml(tmp_path / "map.yaml", image="map.png"))
    assert m.costs.tolist() == [[255, 0]]

    # scale mode: pixel 128 -> p = 127/255 = 0.498; (0.498 - 0.25) / (0.65 - 0.25) * 100 = 62.0
    meta = read_map_yaml(write_yaml(tmp_path / "s.yaml", mode="scale"))
    assert image_to_occupancy(np.array([[128, 0]], np.uint8), meta).tolist() == [[62, 100]]


def test_map_errors_are_clear(tmp_path):
    cv2.imwrite(str(tmp_path / "map.pgm"), np.zeros((2, 2), np.uint8))
    with pytest.raises(ValueError, match="yaw"):
        load_map(write_yaml(tmp_path / "a.yaml", origin=[0.0, 0.0, 0.5]))
    with pytest.raises(ValueError, match="does not exist"):
        load_map(write_yaml(tmp_path / "b.yaml", image="missing.pgm"))
    with pytest.raises(ValueError, match="'resolution'"):
        load_map(write_yaml(tmp_path / "c.yaml", resolution=None))
    with pytest.raises(ValueError, match="mode"):
        load_map(write_yaml(tmp_path / "d.yaml", mode="fancy"))
    (tmp_path / "e.yaml").write_text("image: [unclosed\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_map(tmp_path / "e.yaml")
    with pytest.raises(ValueError, match="origin"):
        load_map(write_yaml(tmp_path / "f.yaml", origin=[0.0, 0.0]))


def test_default_map_from_config():
    m = static_map_from_config(FusionConfig())
    # 20 m x 20 m at 0.05 m is 400 x 400 cells, lower-left corner at (-10, -10), all free
    assert m.grid == GridSpec("map", 0.05, -10.0, -10.0, 400, 400)
    assert m.costs.dtype == np.uint8 and not m.costs.any()


# obstacle layer ----------------------------------------------------------------------------

# 20 x 20 cells of 0.1 m from (0, 0); sensor at the centre of cell (row 10, col 0)
OB_GRID = GridSpec("map", 0.1, 0.0, 0.0, 20, 20)
SENSOR = np.array([0.05, 1.05])


def cell_point(row, col, z=0.5, res=0.1):
    return [(col + 0.5) * res, (row + 0.5) * res, z]


def ob_layer(**over):
    cfg = dict(obstacle_max_range_m=5.0, raytrace_max_range_m=5.0, resolution_m=0.1)
    cfg.update(over)
    return ObstacleLayer(OB_GRID, FusionConfig(**cfg))


def lethal_cells(costs):
    return sorted(map(tuple, np.argwhere(costs == 254).tolist()))


def test_points_and_origins_beyond_the_map_limit():
    """A return 1e300 m away is dropped, not cast to a garbage cell (the scan's other point still
    marks); a sensor origin that far is refused with a ValueError instead of an OverflowError."""
    layer = ob_layer()
    layer.update(np.array([[1e300, 1e300, 0.5], cell_point(10, 5)]), SENSOR, 1.0)
    assert lethal_cells(layer.costs(1.0)) == [(10, 5)]
    with pytest.raises(ValueError, match="map limit"):
        layer.update(np.array([cell_point(10, 5)]), np.array([1e300, 0.0]), 2.0)


def test_marking_then_clearing_along_the_ray():
    layer = ob_layer()
    layer.update(np.array([cell_point(10, 5), cell_point(3, 3)]), SENSOR, stamp=0.0)
    assert lethal_cells(layer.costs(0.0)) == [(3, 3), (10, 5)]
    # a later hit at (10, 15) straight along row 10: the ray covers cols 0..14, clearing (10, 5)
    layer.update(np.array([cell_point(10, 15)]), SENSOR, stamp=1.0)
    assert lethal_cells(layer.costs(1.0)) == [(3, 3), (10, 15)]


def test_diagonal_ray_clears_the_diagonal_only():
    layer = ob_layer()
    origin = np.array([0.05, 0.05])  # cell (0, 0)
    layer.update(np.array([cell_point(3, 3), cell_point(3, 4)]), origin, stamp=0.0)
    # ray to (6, 6) runs through (k, k) for k = 0..5: (3, 3) cleared, (3, 4) kept, (6, 6) marked
    layer.update(np.array([cell_point(6, 6)]), origin, stamp=1.0)
    assert lethal_cells(layer.costs(1.0)) == [(3, 4), (6, 6)]


def test_height_window_filters_marking_and_clearing():
    layer = ob_layer()
    layer.update(np.array([cell_point(10, 5)]), SENSOR, stamp=0.0)
    # a ground return (z 0.01 < 0.05) and a ceiling return (z 2.5 > 2.0) behind the mark:
    # neither marks, neither clears
    scan = np.array([cell_point(10, 15, z=0.01), cell_point(10, 12, z=2.5)])
    layer.update(scan, SENSOR, stamp=1.0)
    assert lethal_cells(layer.costs(1.0)) == [(10, 5)]


def test_far_points_clear_up_to_the_raytrace_range_but_do_not_mark():
    # marking within 1.0 m, rays cut at 1.2 m from the sensor at x = 0.05: the ray to a point
    # 1.5 m away ends at x = 1.25 (col 12), so it clears cols 0..11 and leaves col 13 alone
    layer = ob_layer(obstacle_max_range_m=1.0, raytrace_max_range_m=1.2)
    layer.update(np.array([cell_point(10, 4), cell_point(10, 9)]), SENSOR, stamp=0.0)
    layer.update(np.array([cell_point(10, 13)]), np.array([1.25, 1.05]), stamp=0.0)  # from col 12
    assert lethal_cells(layer.costs(0.0)) == [(10, 4), (10, 9), (10, 13)]
    layer.update(np.array([cell_point(10, 15)]), SENSOR, stamp=1.0)  # 1.5 m: too far to mark
    assert lethal_cells(layer.costs(1.0)) == [(10, 13)]


def test_decay_in_sensor_time():
    layer = ob_layer(obstacle_decay_s=5.0)
    layer.update(np.array([cell_point(2, 2)]), np.array([0.25, 0.25]), stamp=10.0)
    assert lethal_cells(layer.costs(15.0)) == [(2, 2)]  # 15 - 10 = 5 <= 5: still live
    assert lethal_cells(layer.costs(15.01)) == []
    layer.update(np.array([cell_point(2, 2)]), np.array([0.25, 0.25]), stamp=13.0)
    assert lethal_cells(layer.costs(17.9)) == [(2, 2)]  # re-marked at 13


def test_old_marks_survive_pruning_and_old_scans_do_not_clear_new_marks():
    layer = ob_layer(obstacle_decay_s=5.0)
    layer.update(np.array([cell_point(10, 5)]), SENSOR, stamp=0.0)
    layer.update(np.array([cell_point(3, 3)]), SENSOR, stamp=100.0)  # drops the box of t = 0
    assert lethal_cells(layer.costs(100.0)) == [(3, 3)]
    assert (10, 5) in lethal_cells(layer.costs(3.0))  # full-grid look-up finds the old mark
    # a scan stamped 50 whose ray crosses (3, 3), marked at 100, leaves it marked
    layer.update(np.array([cell_point(6, 6)]), np.array([0.05, 0.05]), stamp=50.0)
    assert (3, 3) in lethal_cells(layer.costs(100.0))


# overlay rules -----------------------------------------------------------------------------

GRID = GridSpec("map", RES, 0.0, 0.0, 10, 10)


def region(*cells_rc):
    """Region of grid cells given as (row, col); the grid's origin is the lattice origin."""
    return Region.from_cells(np.array([(c, r) for r, c in cells_rc]), RES)


def make_core(static=None, inflation_radius_m=0.0, **over):
    costs = np.zeros(GRID.shape, np.uint8) if static is None else static
    cfg = FusionConfig(inflation_radius_m=inflation_radius_m, **over)
    return FusionCore(cfg, StaticMap(GRID, costs))


def mark(core, cells_rc, stamp=0.0):
    """Obstacle marks via one scan: all cells of a scan are marked after its rays clear."""
    pts = np.array([cell_point(r, c, res=RES) for r, c in cells_rc])
    core.update_lidar(pts, np.array([0.25, 0.25]), stamp)


def test_remove_clears_obstacles_but_not_static_lethal_or_unknown():
    static = np.zeros(GRID.shape, np.uint8)
    static[2, 2], static[2, 5] = 254, 255
    core = make_core(static)
    mark(core, [(5, 5), (7, 7)])
    assert core.compose(0.0)[5, 5] == 254
    core.set_patches([("REMOVE", region((5, 5), (2, 2), (2, 5)))])
    out = core.compose(0.0)
    assert out[5, 5] == 0  # obstacle cell cleared
    assert out[2, 2] == 254 and out[2, 5] == 255  # static lethal and unknown untouched
    assert out[7, 7] == 254  # obstacle outside the REMOVE region stays


def test_add_beats_remove_and_extend_is_lethal():
    core = make_core()
    mark(core, [(7, 7)])
    core.set_patches(
        [
            ("REMOVE", region((7, 7), (8, 8), (1, 1))),
            ("ADD", region((8, 8), (0, 0))),
            ("EXTEND", region((1, 1), (0, 0), (9, 9))),
        ]
    )
    costs, labels = core.compose_layers(0.0)
    assert costs[7, 7] == 0  # REMOVE alone clears the obstacle
    assert costs[8, 8] == 254 and costs[1, 1] == 254  # ADD / EXTEND win over REMOVE
    assert costs[0, 0] == 254 and costs[9, 9] == 254
    assert int(costs.astype(int).sum()) == 4 * 254  # nothing else changed
    # labels: REMOVE 2, then ADD 1, then EXTEND 3 written last
    assert (labels[7, 7], labels[8, 8], labels[1, 1], labels[0, 0], labels[9, 9]) == (2, 1, 3, 3, 3)
    assert not labels.flags.writeable


def test_unknown_cells_under_patches_and_obstacles():
    static = np.full(GRID.shape, 255, np.uint8)
    core = make_core(static)
    mark(core, [(4, 4)])
    core.set_patches([("ADD", region((3, 3)))])
    out = core.compose(0.0)
    assert out[3, 3] == 254  # ADD makes even an unknown cell non-traversable
    assert out[4, 4] == 255  # plain maximum: the obstacle does not override unknown
    nav2 = make_core(static, obstacle_overrides_unknown=True)
    mark(nav2, [(4, 4)])
    assert nav2.compose(0.0)[4, 4] == 254  # Nav2's updateWithMax: a lethal mark replaces unknown


def test_patch_actions_as_enum_and_errors():
    class Action(enum.StrEnum):
        ADD = "ADD"
        EXTEND = "EXTEND"

    core = make_core()
    core.set_patches([(Action.EXTEND, region((4, 4), (40, 40)))])  # (40, 40) lies off the grid
    assert lethal_cells(core.compose(0.0)) == [(4, 4)]
    assert core.n_patches == 1
    with pytest.raises(ValueError, match="valid actions"):
        core.set_patches([("PAINT", region((1, 1)))])
    with pytest.raises(ValueError, match="frame"):
        core.set_patches([("ADD", Region.from_cells(np.array([[1, 1]]), RES, "odom"))])
    with pytest.raises(ValueError, match="resolution"):
        core.set_patches([("ADD", Region.from_cells(np.array([[1, 1]]), 0.1))])


def test_region_lattice_maps_through_the_grid_origin():
    # grid corner at (1.0, 2.0) = lattice cell (20, 40): lattice (25, 43) is col 5, row 3
    grid = GridSpec("map", RES, 1.0, 2.0, 10, 10)
    core = FusionCore(
        FusionConfig(inflation_radius_m=0.0), StaticMap(grid, np.zeros((10, 10), "u1"))
    )
    core.set_patches([("ADD", Region.from_cells(np.array([[25, 43]]), RES))])
    assert lethal_cells(core.compose(0.0)) == [(3, 5)]


# inflation ---------------------------------------------------------------------------------


def test_inflation_radius_one_cell_reaches_four_neighbours_only():
    # resolution 0.05, radius 0.05: the 4-neighbours' centres are 0.05 m away (inside), the
    # diagonals' 0.05 * sqrt(2) = 0.0707 m (outside)
    static = np.zeros(GRID.shape, np.uint8)
    static[5, 5] = 254
    static[4, 6] = 255  # unknown diagonal neighbour: unchanged anyway
    static[5, 6] = 255  # unknown 4-neighbour: inflation keeps unknown
    core = make_core(static, inflation_radius_m=0.05)
    core.set_patches([("ADD", region((1, 1))), ("REMOVE", region((1, 2), (0, 0)))])
    out = core.compose(0.0)
    assert out[4, 5] == out[6, 5] == out[5, 4] == 253
    assert out[5, 6] == 255 and out[5, 5] == 254
    assert out[4, 4] == out[6, 6] == out[6, 4] == 0
    # around the ADD cell, including a REMOVE cell beside it
    assert out[0, 1] == out[2, 1] == out[1, 0] == out[1, 2] == 253
    assert out[0, 0] == 0
    assert np.count_nonzero(out == 253) == 3 + 4


def test_inflation_kernel_discs():
    assert inflation_kernel(0.0, RES) is None
    assert inflation_kernel(0.04, RES) is None  # below one cell: nothing but the cell itself
    # radius 0.10 = 2 cells: offsets with dr^2 + dc^2 <= 4: 1 + 4 (d=1) + 4 (diagonal, 1.41)
    # + 4 (d=2) = 13; (1, 2) at 2.24 cells is outside
    k = inflation_kernel(0.10, RES)
    assert k.shape == (5, 5) and int(k.sum()) == 13 and k[1, 0] == 0 and k[1, 1] == 1


def test_obstacle_inflation_and_compose_is_fresh_each_time():
    core = make_core(inflation_radius_m=0.05)
    mark(core, [(8, 2)])
    first = core.compose(0.0)
    assert first[8, 2] == 254 and first[7, 2] == first[8, 3] == 253
    first[:] = 0  # the caller owns the array
    core.set_patches([("REMOVE", region((8, 2)))])
    assert not core.compose(0.0).any()
    core.set_patches([])
    assert core.compose(0.0)[8, 2] == 254
    assert not core.compose(10.0).any()  # decayed after 5 s
