"""The obstacle layer's ray drawing, compiled (numba): OpenCV's 8-connected line, cell for cell.

Clearing draws one ray per distinct endpoint cell from the sensor's cell. ``cv2.polylines``
drew them well for a wall scan (a few thousand rays), but a scan of 20k returns scattered over
an area (vegetation, rain, a crowd) is 20k distinct rays, and there the list of 20k arrays that
``polylines`` takes and its per-line setup cost more than the cells drawn. On the latency
benchmark's scattered stream (20k returns 1 to 8 m around the sensor; 2-core machine, the two
versions one after the other, twice) folding a scan took 22-24 ms with ``cv2.polylines`` and
takes 10-12 ms with this loop (17 000 rays, 1.4 million cell writes); the realistic
stream's scan went from 3.9-4.4 to 3.5-4.0 ms.

The cells are OpenCV's ``LineIterator`` with ``connectivity=8`` and ``leftToRight=True`` (what
``cv2.line`` and ``cv2.polylines`` draw with thickness 1, ``LINE_8``, no shift): the points are
ordered left to right, the longer axis steps every cell, and the shorter one steps when the
error term ``err`` (starting at ``major - 2 * minor``) is negative, after which ``err`` gains
``2 * major - 2 * minor``, else it loses ``2 * minor``. Both endpoints are drawn. The tests
check this against ``cv2.polylines`` itself, exhaustively on a small window and on random ones.
"""

from __future__ import annotations

import numpy as np

from navpatch.shared.compiled import kernel


@kernel
def draw_rays(drawn, row, col, end_rows, end_cols):
    """Set to 1 the cells of ``drawn`` (2D C-ordered uint8) on the 8-connected line from
    (``row``, ``col``) to each (``end_rows[k]``, ``end_cols[k]``), both ends included; every
    cell must lie inside ``drawn`` (no clipping). Walks the flat buffer as OpenCV does: one
    major step per cell, plus a minor one when ``err`` is negative."""
    width = drawn.shape[1]
    flat = drawn.reshape(-1)
    for k in range(end_rows.size):
        ax, ay, bx, by = col, row, end_cols[k], end_rows[k]
        if bx < ax:  # left to right
            ax, ay, bx, by = bx, by, ax, ay
        dx, dy, row_step = bx - ax, by - ay, width
        if dy < 0:
            dy, row_step = -dy, -width
        if dy > dx:  # steep: rows are the major axis
            major, minor, n_major, n_minor = row_step, 1, dy, dx
        else:
            major, minor, n_major, n_minor = 1, row_step, dx, dy
        err = n_major - 2 * n_minor
        p = ay * width + ax
        for _ in range(n_major + 1):
            flat[p] = 1
            if err < 0:
                err += 2 * n_major - 2 * n_minor
                p += major + minor
            else:
                err -= 2 * n_minor
                p += major


def warm_up() -> None:
    """Compile (or load from the cache) the kernel for the types the layer passes it, so that
    the first scan a service takes does not wait for the compiler."""
    draw_rays(np.zeros((2, 2), dtype=np.uint8), 0, 0, np.ones(1, np.int64), np.ones(1, np.int64))
