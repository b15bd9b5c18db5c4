"""The geometry stage's compiled per-point loops (numba): LiDAR projection, mask scanning and
gathering, depth back-projection, a selected cluster's ground points and anchor.

Each of these is a few passes over every point or pixel of a frame, which numpy spreads over a
dozen calls and as many temporary arrays; compiled, each is one pass with no temporary. On the
benchmark frame (a 20 000-point scan, a 424x240 depth image, four masks; 2-core machine) the
projection and the candidates of every mask took 0.78 ms as numpy and take about 0.15 ms.
``points`` and ``candidates`` keep the public functions and call these.

The arithmetic is the numpy code's, operation for operation (numba does not contract a
multiplication and an addition into one rounding unless asked to), except for the rigid
transforms, which numpy left to the BLAS, whose rounding depends on a row's place in its block.
Against the numpy version (2401 frames: the benchmark frame, synthetic scenes with every action,
mode and extent, inputs recorded from replays and simulated trials) every cell, count, score and
decision is the same; 134 frames' anchors differ, by at most 2.7e-15 m.

``shared.compiled.kernel`` caches the machine code on disk where a cache directory is writable;
``warm_up`` compiles or loads every kernel of the stage before a service declares itself ready.
"""

from __future__ import annotations

import math

import numpy as np

from navpatch.shared.compiled import kernel


@kernel
def project_rows(p, m, fx, fy, cx, cy, width, height, min_z):
    """(points, rows, cols): the (N, 3) points ``p`` moved by the 4x4 ``m`` into the camera
    frame, those with z > ``min_z`` whose pixel (floor of u = fx x / z + cx, v likewise) lies in
    the ``width`` x ``height`` image, in input order."""
    n = p.shape[0]
    out = np.empty((n, 3))
    rows = np.empty(n, dtype=np.int64)
    cols = np.empty(n, dtype=np.int64)
    c = 0
    for q in range(n):
        px, py, pz = np.float64(p[q, 0]), np.float64(p[q, 1]), np.float64(p[q, 2])
        z = m[2, 0] * px + m[2, 1] * py + m[2, 2] * pz + m[2, 3]
        if not z > min_z:
            continue
        iz = 1.0 / z
        x = m[0, 0] * px + m[0, 1] * py + m[0, 2] * pz + m[0, 3]
        u = fx * x * iz + cx
        if not (u >= 0 and u < width):
            continue
        y = m[1, 0] * px + m[1, 1] * py + m[1, 2] * pz + m[1, 3]
        v = fy * y * iz + cy
        if not (v >= 0 and v < height):
            continue
        out[c, 0], out[c, 1], out[c, 2] = x, y, z
        rows[c], cols[c] = np.int64(v), np.int64(u)  # u, v >= 0: truncation is floor
        c += 1
    return out[:c], rows[:c], cols[:c]


POPCOUNT = np.array([bin(b).count("1") for b in range(256)], dtype=np.int64)


@kernel
def mask_pixels(bits, n, width, band, popcount):
    """(pixels, ends, n_int): per row of the (K, B) packed masks (numpy's big bit order,
    ``Mask.bits``) of ``n`` pixels each, its set pixels' row-major indices ascending, one array
    mask after mask, where each mask's end, and how many lie at least ``band`` pixels inside
    every border of the ``width``-wide image (``quality.border_counts``'s N_int; bits past ``n``,
    the last byte's padding, are not pixels)."""
    k_masks, n_bytes = bits.shape
    height = n // width
    total = 0
    for k in range(k_masks):
        for b in range(n_bytes):
            total += popcount[bits[k, b]]
    pixels = np.empty(total, dtype=np.int64)
    ends = np.zeros(k_masks, dtype=np.int64)
    n_int = np.zeros(k_masks, dtype=np.int64)
    c = 0
    for k in range(k_masks):
        for b in range(n_bytes):
            byte = bits[k, b]
            if byte == 0:
                continue
            for bit in range(8):
                if byte & (0x80 >> bit):
                    p = 8 * b + bit
                    if p >= n:
                        break
                    pixels[c] = p
                    c += 1
                    r, col = p // width, p % width
                    if band <= r < height - band and band <= col < width - band:
                        n_int[k] += 1
        ends[k] = c
    return pixels[:c], ends, n_int


@kernel
def gather_in_masks(points, pixels, bits):
    """(block, ends): the rows of (N, 3) float64 ``points`` whose flat ``pixels`` are set in
    each row of the (K, B) packed masks (big bit order), mask after mask in one C-ordered block,
    and where each mask's rows end."""
    k_masks, n = bits.shape[0], pixels.size
    ends = np.zeros(k_masks, dtype=np.int64)
    total = 0
    for k in range(k_masks):
        for q in range(n):
            p = pixels[q]
            total += (bits[k, p >> 3] >> (7 - (p & 7))) & 1
        ends[k] = total
    block = np.empty((total, 3))
    c = 0
    for k in range(k_masks):
        for q in range(n):
            p = pixels[q]
            if (bits[k, p >> 3] >> (7 - (p & 7))) & 1:
                block[c, 0], block[c, 1], block[c, 2] = points[q, 0], points[q, 1], points[q, 2]
                c += 1
    return block, ends


@kernel
def _valid(z, lo, hi, positive_floor, finite_only) -> bool:
    ok = (z >= lo and z <= hi) if positive_floor else (z > 0 and z <= hi)
    return ok and (not finite_only or math.isfinite(z))


@kernel
def depth_at_pixels(flat, width, pixels, ends, lo, hi, max_points, fx, fy, cx, cy):
    """(block, ends): per mask of ascending row-major ``pixels`` (mask k's end at ``ends[k]``),
    the valid pixels of the flat depth image (``points.depth_block``'s rule: in [lo, hi], or in
    (0, hi] for lo <= 0, finite when hi is not), every k-th of them kept when more than
    ``max_points`` are (k = ceil(n / max_points)), back-projected through the pixel centre: one
    C-ordered block, mask after mask, and where each mask's rows end."""
    positive_floor, finite_only = lo > 0, not math.isfinite(hi)
    ok = np.empty(pixels.size, dtype=np.bool_)
    block = np.empty((pixels.size, 3))
    out_ends = np.zeros(ends.size, dtype=np.int64)
    c, start = 0, 0
    for k in range(ends.size):
        valid = 0
        for q in range(start, ends[k]):
            ok[q] = _valid(flat[pixels[q]], lo, hi, positive_floor, finite_only)
            valid += ok[q]
        stride = -(-valid // max_points) if valid > max_points else 1
        seen = 0
        for q in range(start, ends[k]):
            if not ok[q]:
                continue
            if seen % stride == 0:
                z = np.float64(flat[pixels[q]])
                f = np.float64(pixels[q])
                row = math.floor((f + 0.5) / width)
                col = f - row * width
                block[c, 0] = (col + 0.5 - cx) * z / fx
                block[c, 1] = (row + 0.5 - cy) * z / fy
                block[c, 2] = z
                c += 1
            seen += 1
        out_ends[k] = c
        start = ends[k]
    return block[:c], out_ends


@kernel
def selected_ground(cand, labels, selected, m, floor_band, use_floor, limit):
    """(xy, anchor, beyond): the map (x, y) of the (N, 3) camera-frame ``cand`` points of
    cluster ``selected`` (every point when it is -1), moved by the 4x4 ``m``; without those whose
    x or y lies beyond ``limit`` (counted: ``beyond``; also NaN), nor, when ``use_floor``, those
    whose map z is under ``floor_band``; and their mean, summed row after row as
    ``regions.mean_xy`` (NaN when none is left)."""
    n = cand.shape[0]
    xy = np.empty((n, 2))
    c = 0
    beyond = 0
    for q in range(n):
        if selected >= 0 and labels[q] != selected:
            continue
        px, py, pz = cand[q, 0], cand[q, 1], cand[q, 2]
        x = m[0, 0] * px + m[0, 1] * py + m[0, 2] * pz + m[0, 3]
        y = m[1, 0] * px + m[1, 1] * py + m[1, 2] * pz + m[1, 3]
        if not (abs(x) <= limit and abs(y) <= limit):
            beyond += 1
            continue
        if use_floor and not (m[2, 0] * px + m[2, 1] * py + m[2, 2] * pz + m[2, 3] >= floor_band):
            continue
        xy[c, 0], xy[c, 1] = x, y
        c += 1
    anchor = np.full(2, np.nan)
    if c:
        sx, sy = xy[0, 0], xy[0, 1]
        for q in range(1, c):
            sx += xy[q, 0]
            sy += xy[q, 1]
        anchor[0], anchor[1] = sx / c, sy / c
    return xy[:c], anchor, beyond


@kernel
def shape_keys(disc, c0, c1, u0, u1, half_along, half_across, radius, res, box, foot, eps):
    """Ascending cell keys (``shared.grid.cell_keys``) of an EXTEND shape joined with the cells
    of the (N, 2) ``foot`` points (none: N = 0), ``regions``' rule: a cell is in the shape when
    its centre is, the disc's test ``dx*dx + dy*dy <= radius*radius + eps``, the rectangle's
    ``|d . u| <= half_along + eps`` and ``|d . v| <= half_across + eps`` (v = u turned left);
    ``box``: the shape's (i0, j0, i1, j1) cells. The same float operations as the numpy rasters,
    on one raster covering shape and footprint, read out in key order (j's low word is unsigned:
    within an i, j >= 0 first, then the negative j)."""
    si0, sj0, si1, sj1 = box[0], box[1], box[2], box[3]
    n = foot.shape[0]
    fi = np.empty(n, dtype=np.int64)
    fj = np.empty(n, dtype=np.int64)
    i0, j0, i1, j1 = si0, sj0, si1, sj1
    for q in range(n):
        fi[q] = np.int64(math.floor(foot[q, 0] / res))
        fj[q] = np.int64(math.floor(foot[q, 1] / res))
        i0, i1 = min(i0, fi[q]), max(i1, fi[q])
        j0, j1 = min(j0, fj[q]), max(j1, fj[q])
    raster = np.zeros((i1 - i0 + 1, j1 - j0 + 1), dtype=np.bool_)
    r2 = radius * radius + eps
    for i in range(si0, si1 + 1):
        dx = (np.float64(i) + 0.5) * res - c0
        for j in range(sj0, sj1 + 1):
            dy = (np.float64(j) + 0.5) * res - c1
            if disc:
                inside = dx * dx + dy * dy <= r2
            else:
                inside = (
                    abs(dx * u0 + dy * u1) <= half_along + eps
                    and abs(dx * -u1 + dy * u0) <= half_across + eps
                )
            if inside:
                raster[i - i0, j - j0] = True
    for q in range(n):
        raster[fi[q] - i0, fj[q] - j0] = True
    keys = np.empty(raster.size, dtype=np.int64)
    c = 0
    for i in range(i0, i1 + 1):
        for lo, hi in ((max(j0, 0), j1), (j0, min(j1, -1))):
            for j in range(lo, hi + 1):
                if raster[i - i0, j - j0]:
                    keys[c] = (i << 32) | (j & 0xFFFFFFFF)
                    c += 1
    return keys[:c]


def warm_up() -> None:
    """Compile (or load from the cache) the kernels for the types the stage passes them (the
    wire's float32 scans and depth, float64 points elsewhere), so that the first frame a service
    takes does not wait for the compiler."""
    from .cluster import select_clusters
    from .linking import warm_up as warm_linking

    eye = np.eye(4)
    bits = np.full((1, 1), 0xF0, dtype=np.uint8)
    pixels, ends, _ = mask_pixels(bits, 4, 2, 0, POPCOUNT)
    for dtype in (np.float32, np.float64):
        p = np.ones((2, 3), dtype=dtype)
        project_rows(p, eye, 1.0, 1.0, 1.0, 1.0, 2, 2, 0.01)
        depth_at_pixels(np.ones(4, dtype=dtype), 2, pixels, ends, 0.2, 6.0, 10, *(1.0,) * 4)
    gather_in_masks(np.ones((2, 3)), np.zeros(2, dtype=np.int64), bits)
    selected_ground(np.ones((2, 3)), np.zeros(2, dtype=np.int64), -1, eye, 0.05, True, 1e6)
    box = np.zeros(4, dtype=np.int64)
    for disc in (True, False):
        shape_keys(disc, *(0.0,) * 7, 0.05, box, np.zeros((1, 2)), 1e-9)
    warm_linking()
    select_clusters(np.zeros(3, dtype=np.int64), np.ones(3), np.array([3]), 1)
