"""The fast paths geometry builds its regions and messages with give what the plain ones give:
``Region`` constructors from sorted keys and rasters, ``keys_to_cells``, the mean of projected
points, the AROUND disc, the camera-aligned depth shortcut and the region messages."""

import math

import numpy as np
import pytest

from navpatch.services.geometry.points import depth_candidates, transform_points
from navpatch.services.geometry.regions import (
    add_region,
    disc_region,
    extend_frame,
    extend_region,
    mean_xy,
    rectangle_region,
)
from navpatch.shared import grid
from navpatch.shared.grid import Region, cell_keys, raster_keys, sorted_unique
from navpatch.shared.messages import RegionMsg
from navpatch.shared.schemas import ExtendMode, Intrinsics

RES = 0.05


def _cells(rng: np.random.Generator, n: int, j_lo: int = -40, j_hi: int = 40) -> np.ndarray:
    return np.c_[rng.integers(-40, 40, n), rng.integers(j_lo, j_hi, n)]


@pytest.mark.parametrize("n", [0, 1, 2, 500])
def test_sorted_unique_is_np_unique(n):
    keys = cell_keys(_cells(np.random.default_rng(n), n))
    np.testing.assert_array_equal(sorted_unique(keys), np.unique(keys))
    halves = [np.unique(keys[: n // 2]), np.unique(keys[n // 2 :])]
    merged = sorted_unique(np.concatenate(halves), kind="stable")
    np.testing.assert_array_equal(merged, np.union1d(*halves))


def test_region_from_sorted_keys_and_its_cached_keys():
    keys = np.unique(cell_keys(_cells(np.random.default_rng(1), 300)))
    r = Region.from_sorted_keys(keys, RES)
    plain = Region(grid.keys_to_cells(keys), RES)
    np.testing.assert_array_equal(r.cells, plain.cells)
    np.testing.assert_array_equal(r.keys, plain.keys)
    assert r.cells.dtype == np.int32 and r.cells.flags["C_CONTIGUOUS"]


def test_keys_to_cells_without_the_little_endian_view(monkeypatch):
    keys = cell_keys(np.array([[-3, -(2**31)], [2**31 - 1, 5], [0, -1], [-(2**31), 2**31 - 1]]))
    viewed = grid.keys_to_cells(keys)
    monkeypatch.setattr(grid, "_LITTLE_ENDIAN", False)
    np.testing.assert_array_equal(viewed, grid.keys_to_cells(keys))
    assert viewed.tolist() == [[-3, -(2**31)], [2**31 - 1, 5], [0, -1], [-(2**31), 2**31 - 1]]


@pytest.mark.parametrize("j0", [-7, -3, 0, 4])  # the raster's j range: negative, both, positive
def test_from_mask_is_from_cells(j0):
    mask = np.random.default_rng(j0 + 10).random((6, 9)) < 0.4  # [row = j - j0, col = i - i0]
    rows, cols = np.nonzero(mask)
    expected = Region.from_cells(np.c_[cols - 2, rows + j0], RES)
    r = Region.from_mask(mask, -2, j0, RES)
    np.testing.assert_array_equal(r.cells, expected.cells)
    np.testing.assert_array_equal(raster_keys(mask.T, -2, j0), expected.keys)


def test_set_algebra_keeps_sorted_unique_cells():
    rng = np.random.default_rng(2)
    a = Region.from_cells(_cells(rng, 200), RES)
    b = Region.from_cells(_cells(rng, 200), RES)
    sa, sb = set(map(tuple, a.cells.tolist())), set(map(tuple, b.cells.tolist()))
    for r, s in [(a.union(b), sa | sb), (a.intersection(b), sa & sb)]:
        assert set(map(tuple, r.cells.tolist())) == s
        np.testing.assert_array_equal(r.keys, np.sort(cell_keys(r.cells)))
    assert a.bbox() == (
        int(a.cells[:, 0].min()),
        int(a.cells[:, 1].min()),
        int(np.ptp(a.cells[:, 0])) + 1,
        int(np.ptp(a.cells[:, 1])) + 1,
    )


@pytest.mark.parametrize("n", [1, 7, 50, 1591, 4000])
def test_mean_xy_is_bitwise_the_axis_0_mean(n):
    xyz = np.random.default_rng(n).normal(4.0, 2.0, (n, 3))
    for p in (xyz[:, :2], np.ascontiguousarray(xyz[:, :2])):
        np.testing.assert_array_equal(mean_xy(p), p.mean(axis=0))


def _old_disc(c, radius, res):
    """The former meshgrid rasterization of a disc, for comparison."""
    i0, j0 = (int(v) for v in np.floor((c - radius) / res))
    i1, j1 = (int(v) for v in np.floor((c + radius) / res))
    gx, gy = np.meshgrid((np.arange(i0, i1 + 1) + 0.5) * res, (np.arange(j0, j1 + 1) + 0.5) * res)
    inside = (gx - c[0]) ** 2 + (gy - c[1]) ** 2 <= radius * radius + 1e-9
    rows, cols = np.nonzero(inside)
    return Region.from_cells(np.c_[cols + i0, rows + j0], res)


@pytest.mark.parametrize("seed", range(5))
def test_disc_and_around_match_the_plain_raster_and_union(seed):
    rng = np.random.default_rng(seed)
    xy = rng.normal(rng.uniform(-3, 3, 2), 0.1, (40, 2))
    for extent in (0.0, 0.01, 0.04, 0.3, 1.5):  # below and above half a cell diagonal
        f = extend_frame(xy, np.zeros(2), 0.0)
        disc = disc_region(f.anchor, f.r_obj_m + extent, RES)
        np.testing.assert_array_equal(
            disc.cells, _old_disc(f.anchor, f.r_obj_m + extent, RES).cells
        )
        union = disc.union(add_region(np.vstack([xy, f.anchor[None, :]]), RES))
        around = extend_region(xy, np.zeros(2), 0.0, ExtendMode.AROUND, extent, RES)
        np.testing.assert_array_equal(around.cells, union.cells)


def test_rectangle_is_the_plain_raster():
    c, u = np.array([1.013, -0.37]), np.array([math.cos(0.4), math.sin(0.4)])
    r = rectangle_region(c, u, 0.31, 0.12, RES)
    v = np.array([-u[1], u[0]])
    corners = [c + sa * 0.31 * u + sv * 0.12 * v for sa in (-1, 1) for sv in (-1, 1)]
    i0, j0 = (int(x) for x in np.floor(np.min(corners, axis=0) / RES))
    i1, j1 = (int(x) for x in np.floor(np.max(corners, axis=0) / RES))
    gx, gy = np.meshgrid((np.arange(i0, i1 + 1) + 0.5) * RES, (np.arange(j0, j1 + 1) + 0.5) * RES)
    dx, dy = gx - c[0], gy - c[1]
    inside = (np.abs(dx * u[0] + dy * u[1]) <= 0.31 + 1e-9) & (
        np.abs(dx * v[0] + dy * v[1]) <= 0.12 + 1e-9
    )
    rows, cols = np.nonzero(inside)
    np.testing.assert_array_equal(
        r.cells, Region.from_cells(np.c_[cols + i0, rows + j0], RES).cells
    )


def test_depth_points_through_an_identity_transform_are_unchanged():
    # why observe skips T_cam_depth when it is exactly the identity (aligned depth)
    k = Intrinsics(fx=200.0, fy=200.0, cx=63.5, cy=47.5, width=128, height=96)
    depth = np.random.default_rng(0).uniform(0.1, 7.0, (96, 128)).astype(np.float32)
    pts = depth_candidates(depth, k, np.ones((96, 128), bool), 0.2, 6.0, 100_000)
    assert np.array_equal(transform_points(pts, np.eye(4)), pts)


def test_depth_bounds_at_zero_and_infinity():
    k = Intrinsics(fx=100.0, fy=100.0, cx=2.0, cy=0.5, width=4, height=1)
    depth = np.array([[0.0, np.nan, np.inf, 2.0]], np.float32)
    pts = depth_candidates(depth, k, np.ones((1, 4), bool), 0.0, math.inf, 10)
    np.testing.assert_allclose(pts, [[0.03, 0.0, 2.0]])


@pytest.mark.parametrize("j_range", [(-40, -5), (-40, 40), (3, 40)])
def test_region_message_is_its_box_and_flat_indices(j_range):
    cells = _cells(np.random.default_rng(4), 100, *j_range)
    r = Region.from_cells(cells, RES)
    a, b = RegionMsg.from_region(r), RegionMsg.from_region(r)
    # the box and the flat indices worked out from the unique cells directly
    u = np.unique(cells, axis=0)
    i0, j0 = int(u[:, 0].min()), int(u[:, 1].min())
    w, h = int(u[:, 0].max()) - i0 + 1, int(u[:, 1].max()) - j0 + 1
    assert r.bbox() == (i0, j0, w, h)
    flat = np.sort((u[:, 1] - j0) * w + (u[:, 0] - i0))
    for m in (a, b):
        assert (m.frame_id, m.resolution_m, m.i0, m.j0, m.width, m.height) == (
            "map",
            RES,
            i0,
            j0,
            w,
            h,
        )
        np.testing.assert_array_equal(np.sort(m.indices.astype(np.int64)), flat)
        assert m.indices.dtype == np.uint32 and not m.indices.flags.writeable
        np.testing.assert_array_equal(m.to_region().cells, r.cells)
    assert a is not b  # copies, sharing the one region's read-only indices
