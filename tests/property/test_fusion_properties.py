"""Invariants of fusion over random static maps, obstacle marks and patch sets.

Each example builds a small grid with free, lethal and unknown static cells, marks random
obstacle cells with one LiDAR scan (one scan marks every point it holds, since a scan's rays
clear before its hits mark), and sets random ADD / REMOVE / EXTEND regions, some cells of which
fall outside the grid. The composed costmap must then hold SPEC's rules, and equal a slow
per-cell reference of those rules.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from navpatch.services.bridge.convert import cost_to_occupancy, occupancy_to_cost
from navpatch.services.fusion.config import FusionConfig
from navpatch.services.fusion.core import FusionCore
from navpatch.services.fusion.obstacle_layer import ObstacleLayer
from navpatch.services.fusion.overlay import inflate, inflation_kernel, merge_boxes
from navpatch.services.fusion.static_map import StaticMap, load_map, write_map
from navpatch.shared.grid import GridSpec, Region

RES = 0.05
SETTINGS = settings(max_examples=150, deadline=None)


@st.composite
def scenes(draw):
    h = draw(st.integers(1, 12))
    w = draw(st.integers(1, 12))
    static = draw(arrays(np.uint8, (h, w), elements=st.sampled_from([0, 0, 0, 254, 255])))
    obstacles = draw(arrays(np.bool_, (h, w)))
    cell = st.tuples(st.integers(-2, w + 1), st.integers(-2, h + 1))  # lattice (i=col, j=row)
    patch = st.tuples(
        st.sampled_from(["ADD", "REMOVE", "EXTEND"]), st.lists(cell, min_size=1, max_size=20)
    )
    patches = draw(st.lists(patch, max_size=6))
    radius = draw(st.sampled_from([0.0, 0.05, 0.1, 0.12]))
    overrides = draw(st.booleans())
    return static, obstacles, patches, radius, overrides


def build(scene):
    static, obstacles, patches, radius, overrides = scene
    h, w = static.shape
    grid = GridSpec("map", RES, 0.0, 0.0, w, h)
    cfg = FusionConfig(inflation_radius_m=radius, obstacle_overrides_unknown=overrides)
    core = FusionCore(cfg, StaticMap(grid, static.copy()))
    rows, cols = np.nonzero(obstacles)
    pts = np.stack([(cols + 0.5) * RES, (rows + 0.5) * RES, np.full(rows.size, 0.5)], axis=1)
    core.update_lidar(pts, np.array([w * RES / 2, h * RES / 2]), stamp=1.0)
    regions = [(a, Region.from_cells(np.array(cells), RES)) for a, cells in patches]
    core.set_patches(regions)
    return core, regions


def masks(scene):
    """Boolean (h, w) masks of the ADD/EXTEND cells and of the REMOVE cells inside the grid."""
    static, _, patches, _, _ = scene
    h, w = static.shape
    lethal, remove = np.zeros((h, w), bool), np.zeros((h, w), bool)
    for action, cells in patches:
        for i, j in cells:
            if 0 <= i < w and 0 <= j < h:
                (remove if action == "REMOVE" else lethal)[j, i] = True
    return lethal, remove


def reference(scene):
    """SPEC's fusion rules, one cell at a time."""
    static, obstacles, _, radius, overrides = scene
    lethal_patch, remove = masks(scene)
    h, w = static.shape
    out = static.copy()
    for r in range(h):
        for c in range(w):
            if obstacles[r, c] and not remove[r, c] and (static[r, c] != 255 or overrides):
                out[r, c] = 254
            if lethal_patch[r, c]:
                out[r, c] = 254
    lethal = np.argwhere(out == 254)
    reach = radius / RES + 1e-9
    final = out.copy()
    for r in range(h):
        for c in range(w):
            if out[r, c] < 253 and lethal.size:
                d = np.hypot(lethal[:, 0] - r, lethal[:, 1] - c).min()
                if reach >= 1 and d <= reach:
                    final[r, c] = 253
    return final


@SETTINGS
@given(scenes())
def test_compose_matches_the_per_cell_rules(scene):
    core, _ = build(scene)
    assert np.array_equal(core.compose(1.0), reference(scene))


@SETTINGS
@given(scenes())
def test_spec_invariants(scene):
    static, _, _, radius, _ = scene
    core, _ = build(scene)
    out, labels = core.compose_layers(1.0)
    lethal_patch, remove = masks(scene)
    # (a) static occupied and unknown cells are never cleared: lethal stays lethal, unknown
    #     stays unknown or becomes lethal, never anything traversable
    assert (out[static == 254] == 254).all()
    assert np.isin(out[static == 255], [254, 255]).all()
    assert (out[(static == 255) & ~lethal_patch] >= 254).all()
    # (b) every ADD / EXTEND cell is lethal, whatever REMOVE says
    assert (out[lethal_patch] == 254).all()
    # (c) a REMOVE-only cell on static free ground is below lethal: 0 without inflation, and
    #     at most INSCRIBED 253 (from a nearby lethal cell) with it
    removed_free = remove & ~lethal_patch & (static == 0)
    if radius / RES + 1e-9 < 1:
        assert (out[removed_free] == 0).all()
    else:
        assert np.isin(out[removed_free], [0, 253]).all()
    # labels name the patch that decided the cell
    assert (labels[lethal_patch] != 2).all() and (labels[lethal_patch] > 0).all()
    assert (labels[remove & ~lethal_patch] == 2).all()
    assert (labels[~lethal_patch & ~remove] == 0).all()


@SETTINGS
@given(scenes())
def test_set_patches_is_repeatable(scene):
    core, regions = build(scene)
    first = core.compose(1.0)
    core.set_patches(list(reversed(regions)))  # order of patches does not change the costs
    assert np.array_equal(core.compose(1.0), first)
    core.set_patches(regions)  # cached rasters give the same result
    assert np.array_equal(core.compose(1.0), first)


@SETTINGS
@given(
    arrays(np.uint8, (16, 16), elements=st.sampled_from([0, 0, 0, 0, 254, 255])),
    st.lists(st.tuples(st.integers(0, 15), st.integers(0, 15)), min_size=1, max_size=8),
    st.sampled_from([0.05, 0.1, 0.16]),
    st.booleans(),
)
def test_inflating_box_by_box_equals_inflating_everything(static, added, radius, merged):
    # the core inflates the static base once, then only boxes around cells it made lethal
    kernel = inflation_kernel(radius, RES)
    base = static.copy()
    inflate(base, kernel)
    boxes = [(r, r + 1, c, c + 1) for r, c in added]
    for r, c in added:
        base[r, c] = 254
    if merged:
        boxes = merge_boxes(boxes, kernel.shape[0] // 2)
    for box in boxes:
        inflate(base, kernel, box)
    everything = static.copy()
    for r, c in added:
        everything[r, c] = 254
    inflate(everything, kernel)
    assert np.array_equal(base, everything)


@SETTINGS
@given(
    st.lists(
        st.tuples(
            st.floats(-0.3, 1.3), st.floats(-0.3, 1.3), st.floats(-0.5, 2.5, allow_nan=False)
        ),
        max_size=60,
    ),
    st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
)
def test_one_scan_on_an_empty_layer_marks_exactly_its_valid_hits(points, origin):
    grid = GridSpec("map", 0.1, 0.0, 0.0, 10, 10)
    cfg = FusionConfig(resolution_m=0.1, obstacle_max_range_m=0.9, raytrace_max_range_m=1.0)
    layer = ObstacleLayer(grid, cfg)
    pts = np.array(points, dtype=np.float64).reshape(-1, 3)
    layer.update(pts, np.array(origin), stamp=2.0)
    # marks expected for sure (strict) and at most (loose): a point within a rounding error of
    # the range limit may fall either way
    strict, loose = np.zeros(grid.shape, bool), np.zeros(grid.shape, bool)
    for x, y, z in pts:
        in_band = cfg.obstacle_min_height_m <= z <= cfg.obstacle_max_height_m
        d2 = (x - origin[0]) ** 2 + (y - origin[1]) ** 2
        r, c = int(np.floor(y / 0.1)), int(np.floor(x / 0.1))
        if in_band and 0 <= r < 10 and 0 <= c < 10:
            strict[r, c] |= d2 < 0.81 * (1 - 1e-9)
            loose[r, c] |= d2 < 0.81 * (1 + 1e-9)
    got = layer.costs(2.0) == 254
    assert (got[strict]).all() and not (got[~loose]).any()


@settings(max_examples=40, deadline=None)
@given(
    arrays(
        np.uint8,
        st.tuples(st.integers(1, 8), st.integers(1, 8)),
        elements=st.sampled_from([0, 254, 255]),
    )
)
def test_write_map_then_load_map_round_trips(costs):
    grid = GridSpec("map", RES, -1.25, 0.5, costs.shape[1], costs.shape[0])
    with tempfile.TemporaryDirectory() as d:
        write_map(os.path.join(d, "m.yaml"), grid, costs)
        loaded = load_map(os.path.join(d, "m.yaml"))
    assert loaded.grid == grid and np.array_equal(loaded.costs, costs)


@SETTINGS
@given(arrays(np.uint8, st.integers(1, 300)))
def test_cost_to_occupancy_is_monotone_and_in_range(costs):
    occ = cost_to_occupancy(costs).astype(int)
    known = costs < 255
    assert ((occ[known] >= 0) & (occ[known] <= 100)).all() and (occ[~known] == -1).all()
    order = np.argsort(costs[known], kind="stable")
    assert (np.diff(occ[known][order]) >= 0).all()
    back = occupancy_to_cost(cost_to_occupancy(costs))
    assert (back[costs == 0] == 0).all() and (back[costs >= 254] == costs[costs >= 254]).all()
