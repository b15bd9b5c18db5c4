"""ADD, REMOVE and EXTEND regions on hand-placed points, cell counts worked out by hand."""

import math

import numpy as np
import pytest

from navpatch.services.geometry.kernels import selected_ground
from navpatch.services.geometry.regions import (
    add_region,
    disc_kernel,
    extend_frame,
    extend_region,
    remove_region,
)
from navpatch.shared.grid import Region
from navpatch.shared.schemas import ExtendMode

RES = 0.05
# Anchor at the centre of cell (20, 0): x = 20.5 * 0.05 = 1.025, y = 0.5 * 0.05 = 0.025.
A = np.array([1.025, 0.025])
# Four points two cells (0.10 m) from the anchor: centroid A, r_obj = 0.10.
PLUS = A + np.array([[0.1, 0.0], [-0.1, 0.0], [0.0, 0.1], [0.0, -0.1]])


def cells(region: Region) -> set[tuple[int, int]]:
    return set(map(tuple, region.cells.tolist()))


def test_ground_projection_drops_z():
    xy, anchor, _ = selected_ground(
        np.array([[1.0, 2.0, 3.0]]), np.zeros(1, np.int64), -1, np.eye(4), 0.0, False, 1e6
    )
    np.testing.assert_array_equal(xy, [[1.0, 2.0]])
    np.testing.assert_array_equal(anchor, [1.0, 2.0])


def test_add_rasterizes_by_floor():
    # x = 0.01 -> i 0, 0.06 -> i 1, -0.01 -> i -1; y = 0.01 / 0.02 -> j 0
    r = add_region(np.array([[0.01, 0.01], [0.06, 0.01], [-0.01, 0.02], [0.02, 0.04]]), RES)
    assert cells(r) == {(-1, 0), (0, 0), (1, 0)}


def test_disc_kernels():
    # radius 1: the 4-neighbourhood plus centre; radius 2: 13 cells (dx^2 + dy^2 <= 4)
    assert disc_kernel(1).sum() == 5
    k2 = disc_kernel(2)
    assert k2.shape == (5, 5) and k2.sum() == 13
    assert k2[0, 2] == 1 and k2[0, 1] == 0  # (0, 2) at distance 2 in, (1, 2) at 2.24 out


def test_remove_single_point_is_margin_disc():
    # closing keeps one cell; 0.10 m margin at 0.05 m = a disc of radius 2 cells = 13 cells
    r = remove_region(np.array([[0.025, 0.025]]), RES, closing_cells=3, margin_m=0.10)
    assert len(r) == 13
    assert (0, 0) in cells(r) and (2, 0) in cells(r) and (2, 1) not in cells(r)


def test_remove_closing_fills_gaps_up_to_two_cells():
    xy = lambda *i: np.array([[(k + 0.5) * RES, 0.5 * RES] for k in i])  # noqa: E731
    # gap of one cell: cells 0 and 2 -> 0, 1, 2
    assert cells(remove_region(xy(0, 2), RES, 3, 0.0)) == {(0, 0), (1, 0), (2, 0)}
    # gap of two cells: the 3x3 dilations of 0 and 3 meet -> 0..3 after erosion
    assert cells(remove_region(xy(0, 3), RES, 3, 0.0)) == {(k, 0) for k in range(4)}
    # gap of three cells stays open: column 2 is empty after dilation, erosion restores 0 and 4
    assert cells(remove_region(xy(0, 4), RES, 3, 0.0)) == {(0, 0), (4, 0)}


def test_remove_closing_then_margin_by_hand():
    # cells 0 and 2 close to the line 0..2; the radius-2 disc grows it row by row:
    # dy = 0: x -2..4 (7); dy = +-1: x -1..3 (5 + 5); dy = +-2: x 0..2 (3 + 3) -> 23 cells
    xy = np.array([[0.025, 0.025], [0.125, 0.025]])
    r = remove_region(xy, RES, closing_cells=3, margin_m=0.10)
    assert len(r) == 23
    assert {(-2, 0), (4, 0), (-1, 1), (3, -1), (0, 2), (2, -2)} <= cells(r)
    assert (-2, 1) not in cells(r) and (3, 2) not in cells(r)


def test_extend_frame_anchor_radius_direction():
    f = extend_frame(PLUS, robot_xy=np.array([0.0, 0.025]), robot_yaw=0.0)
    np.testing.assert_allclose(f.anchor, A)
    assert f.r_obj_m == pytest.approx(0.10)
    np.testing.assert_allclose(f.u, [1.0, 0.0], atol=1e-12)
    # robot standing on the anchor: u is the robot heading (ours)
    f = extend_frame(PLUS, robot_xy=A, robot_yaw=math.pi / 2)
    np.testing.assert_allclose(f.u, [0.0, 1.0], atol=1e-12)


def test_around_is_a_disc_of_r_obj_plus_extent():
    # radius 0.10 + 0.30 = 0.40 m = 8 cells around a cell centre: the lattice points with
    # k^2 + l^2 <= 64, Gauss's circle count N(8) = 197
    r = extend_region(PLUS, np.array([0.0, 0.025]), 0.0, ExtendMode.AROUND, 0.30, RES)
    assert len(r) == 197
    assert {(28, 0), (12, 0), (20, 8), (20, -8)} <= cells(r)  # 8 cells out along the axes
    assert (29, 0) not in cells(r) and (26, 6) not in cells(r)  # 9 cells; 6^2 + 6^2 = 72 > 64
    assert cells(add_region(PLUS, RES)) <= cells(r)


@pytest.mark.parametrize(
    ("robot", "shape"),
    [
        ((0.0, 0.025), (5, 17)),  # u = +x: narrow along x (width), long along y (height)
        ((1.025, -2.0), (17, 5)),  # u = +y: long along x, narrow along y
    ],
)
def test_across_rectangle_orientation(robot, shape):
    # half-width r_obj = 0.10 m along u -> offsets -2..2 (5 cells);
    # half-length r_obj + e = 0.40 m across u -> offsets -8..8 (17 cells); 5 * 17 = 85 cells
    r = extend_region(PLUS, np.array(robot), 0.0, ExtendMode.ACROSS, 0.30, RES)
    i0, j0, w, h = r.bbox()
    assert (w, h) == shape
    assert len(r) == 85
    assert (i0 + w // 2, j0 + h // 2) == (20, 0)  # centred on the anchor cell


def test_behind_is_on_the_far_side_joined_with_footprint():
    # u = +x. The rectangle runs from the far side a + 0.10 (centre of cell 22) to 0.30 m
    # farther (cell 28): columns 22..28 (7), rows -2..2 (5) -> 35 cells.
    # Footprint cells: (22, 0), (18, 0), (20, 2), (20, -2) and the anchor cell (20, 0);
    # (22, 0) is already in the rectangle, so 35 + 4 = 39.
    r = extend_region(PLUS, np.array([0.0, 0.025]), 0.0, ExtendMode.BEHIND, 0.30, RES)
    rect = {(i, j) for i in range(22, 29) for j in range(-2, 3)}
    footprint = cells(add_region(PLUS, RES)) | {(20, 0)}
    assert cells(r) == rect | footprint
    assert len(r) == 39
    # nothing of it lies on the robot's side of the object
    assert min(i for i, _ in cells(r)) == 18


def test_behind_points_away_from_robot_along_y():
    r = extend_region(PLUS, np.array([1.025, 3.0]), 0.0, ExtendMode.BEHIND, 0.30, RES)
    # robot at +y: u = -y, the rectangle spans rows -2..-8 below the object
    assert min(j for _, j in cells(r)) == -8 and max(j for _, j in cells(r)) == 2


def test_tiny_shapes_still_cover_the_anchor():
    # eight copies of one point at a cell centre: r_obj = 0
    xy = np.repeat(A[None, :], 8, axis=0)
    robot = np.array([0.0, 0.025])
    # ACROSS: half-width half a cell along u (1 column), half-length 0.30 m across (13 rows)
    across = extend_region(xy, robot, 0.0, ExtendMode.ACROSS, 0.30, RES)
    assert cells(across) == {(20, j) for j in range(-6, 7)}
    # BEHIND: from the anchor 0.30 m along u (cells 20..26), one row wide
    behind = extend_region(xy, robot, 0.0, ExtendMode.BEHIND, 0.30, RES)
    assert cells(behind) == {(i, 0) for i in range(20, 27)}
    around = extend_region(xy, robot, 0.0, ExtendMode.AROUND, 0.01, RES)
    assert cells(around) == {(20, 0)}
