"""Regions on the world lattice: construction, set algebra, distances, wire form."""

import numpy as np
import pytest

from navpatch.shared.grid import GridSpec, Region, cell_keys, keys_to_cells
from navpatch.shared.messages import RegionMsg

RES = 0.05


def test_keys_round_trip_negative_cells():
    cells = np.array([[-3, 7], [0, -1], [2**20, -(2**20)]], np.int32)
    np.testing.assert_array_equal(keys_to_cells(cell_keys(cells)), cells)


def test_from_points_bins_by_floor():
    # x = 0.01 -> i 0; x = 0.051 -> i 1; x = -0.01 -> i -1 (floor, not truncation)
    r = Region.from_points(np.array([[0.01, 0.01], [0.051, 0.01], [-0.01, 0.01]]), RES)
    assert sorted(map(tuple, r.cells.tolist())) == [(-1, 0), (0, 0), (1, 0)]


def test_iou_centroid_and_min_distance_by_hand():
    a = Region.from_cells(np.array([[0, 0], [1, 0], [2, 0], [3, 0]]), RES)
    b = Region.from_cells(np.array([[2, 0], [3, 0], [4, 0], [5, 0]]), RES)
    assert a.iou(b) == pytest.approx(2 / 6)
    # centres at x = 0.025..0.175 and 0.125..0.275: centroids 0.1 and 0.2
    assert a.centroid_distance_m(b) == pytest.approx(0.1)
    c = Region.from_cells(np.array([[7, 0]]), RES)
    assert a.min_distance_m(c) == pytest.approx(4 * RES)  # cell 3 to cell 7
    assert a.union(b).area_m2 == pytest.approx(6 * RES**2)
    assert len(a.intersection(b)) == 2


def test_mask_round_trip_and_wire_form():
    r = Region.from_cells(np.array([[-2, 5], [0, 5], [0, 7]]), RES)
    mask, i0, j0 = r.to_mask(pad=1)
    assert mask.shape == (5, 5) and (i0, j0) == (-3, 4)
    assert Region.from_mask(mask, i0, j0, RES).same_cells(r)
    wire = RegionMsg.from_region(r)
    assert (wire.i0, wire.j0, wire.width, wire.height) == (-2, 5, 3, 3)
    assert wire.to_region().same_cells(r)


def test_grid_region_indices_and_resolution_check():
    grid = GridSpec("map", RES, -1.0, -0.5, 40, 20)  # lattice offset (-20, -10)
    r = Region.from_cells(np.array([[-20, -10], [19, 9], [20, 0]]), RES)
    rows, cols = grid.region_indices(r)
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == [(0, 0), (19, 39)]
    with pytest.raises(ValueError, match="resolution"):
        grid.region_indices(Region.from_cells(np.array([[0, 0]]), 0.1))
