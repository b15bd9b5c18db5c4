"""The compiled ray drawing (``fusion.rays``) against OpenCV itself: ``cv2.polylines`` with
thickness 1 and ``LINE_8``, which the obstacle layer drew its clearing rays with before.

Exhaustively: every segment between two cells of a 7 x 6 window, each on its own canvas, both
directions. By hypothesis: bundles of rays from one cell to many, on windows of any shape, as
the layer draws them (one start, one canvas), including the long shallow and steep lines whose
error term ties.
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from navpatch.services.fusion.rays import draw_rays


def _opencv(shape, row, col, end_rows, end_cols) -> np.ndarray:
    out = np.zeros(shape, dtype=np.uint8)
    ends = zip(end_rows, end_cols, strict=True)
    segments = [np.array([[col, row], [c, r]], dtype=np.int32) for r, c in ends]
    cv2.polylines(out, segments, False, 1, 1, cv2.LINE_8)
    return out


def _ours(shape, row, col, end_rows, end_cols) -> np.ndarray:
    out = np.zeros(shape, dtype=np.uint8)
    draw_rays(out, row, col, np.asarray(end_rows, np.int64), np.asarray(end_cols, np.int64))
    return out


def test_every_segment_of_a_small_window_is_opencvs():
    shape = (6, 7)
    cells = list(itertools.product(range(shape[0]), range(shape[1])))
    for (r0, c0), (r1, c1) in itertools.product(cells, cells):
        ours = _ours(shape, r0, c0, [r1], [c1])
        assert np.array_equal(ours, _opencv(shape, r0, c0, [r1], [c1])), ((r0, c0), (r1, c1))


@st.composite
def _bundles(draw):
    h = draw(st.integers(1, 90))
    w = draw(st.integers(1, 90))
    row, col = draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1))
    ends = draw(
        st.lists(st.tuples(st.integers(0, h - 1), st.integers(0, w - 1)), min_size=1, max_size=60)
    )
    return (h, w), row, col, [r for r, _ in ends], [c for _, c in ends]


@settings(max_examples=300, deadline=None)
@given(_bundles())
def test_a_bundle_of_rays_is_opencvs(bundle):
    shape, row, col, end_rows, end_cols = bundle
    assert np.array_equal(
        _ours(shape, row, col, end_rows, end_cols), _opencv(shape, row, col, end_rows, end_cols)
    )


def test_a_ray_draws_both_ends_and_one_cell_per_major_step():
    # worked by hand: (0, 0) to (2, 5) has 6 columns, one cell each; rows step where the error
    # term err = 5 - 2 * 2 = 1 goes negative: 1, -3 (step), 3, -1 (step), 5 -> rows 0 0 1 1 2 2
    out = _ours((3, 6), 0, 0, [2], [5])
    assert out.sum() == 6
    assert [int(np.nonzero(out[:, c])[0][0]) for c in range(6)] == [0, 0, 1, 1, 2, 2]
