"""3D support of an instance: the LiDAR and depth points that fall inside its mask (SPEC: points).

Candidates are returned in the camera optical frame (z forward, x right, y down),
where clustering measures distances to the camera. Pixel convention: a point projects to
``u = fx*x/z + cx``, ``v = fy*y/z + cy`` and lands in column ``floor(u)``, row ``floor(v)``; a
depth pixel is back-projected through its centre ``(col + 0.5, row + 0.5)``, so projection and
back-projection are inverse to each other. The per-point loops are compiled (``kernels``);
decoded message arrays are read-only and are never written to.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from navpatch.shared.schemas import Intrinsics

from .kernels import POPCOUNT, depth_at_pixels, gather_in_masks, project_rows
from .kernels import mask_pixels as _mask_pixels


def transform_points(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Apply a 4x4 homogeneous transform to (N, 3) points (float64 result)."""
    m = np.asarray(matrix, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return p @ m[:3, :3].T + m[:3, 3]


@dataclass(frozen=True)
class ProjectedPoints:
    """Camera-frame points in front of the camera whose projection lies inside the image."""

    points_cam: np.ndarray  # (N, 3) float64
    rows: np.ndarray  # (N,) int64 pixel row of each point
    cols: np.ndarray  # (N,) int64 pixel column of each point
    image_shape: tuple[int, int] | None = None  # (H, W) holding every (row, col), when known

    @cached_property
    def pixels(self) -> np.ndarray:
        """(N,) row-major pixel index of each point in an ``image_shape`` image."""
        return self.rows * self.image_shape[1] + self.cols

    def in_masks(self, bits: np.ndarray) -> list[np.ndarray]:
        """Per row of the (K, B) packed masks (``Mask.bits``, numpy's big bit order) of the
        image's shape, the (M_k, 3) points whose pixel is set in it: C-ordered slices of one
        block (``kernels.gather_in_masks``)."""
        block, ends = gather_in_masks(self.points_cam, self.pixels, np.ascontiguousarray(bits))
        starts = [0, *ends[:-1].tolist()]
        return [block[a:b] for a, b in zip(starts, ends.tolist(), strict=True)]

    def in_mask(self, mask: np.ndarray) -> np.ndarray:
        """(M, 3) the points whose pixel is True in a (H, W) boolean mask (pixels outside the
        mask's shape count as False, so a mask smaller than the intrinsics is safe).

        A mask of the image's own shape is read through the flat pixel indices, computed once
        for all the masks of a frame. Rows are gathered by ``compress``: the same rows as a
        boolean index, three times faster on C-ordered points.
        """
        m = np.asarray(mask, dtype=bool)
        if m.shape == self.image_shape:
            return self.in_masks(np.packbits(m.reshape(1, -1), axis=1))[0]
        h, w = m.shape
        ok = (self.rows < h) & (self.cols < w)
        hit = np.zeros(self.rows.shape, dtype=bool)
        hit[ok] = m[self.rows[ok], self.cols[ok]]
        return self.points_cam[hit]


def project_points(
    points_cam: np.ndarray, intrinsics: Intrinsics, min_z_m: float = 0.01
) -> ProjectedPoints:
    """Project camera-frame points; keep those with ``z > min_z_m`` that land inside the image."""
    p = np.ascontiguousarray(np.asarray(points_cam, dtype=np.float64).reshape(-1, 3))
    return project_lidar(p, np.eye(4), intrinsics, min_z_m)


def project_lidar(
    points_lidar: np.ndarray,
    T_cam_from_lidar: np.ndarray,
    intrinsics: Intrinsics,
    min_z_m: float = 0.01,
) -> ProjectedPoints:
    """A LiDAR scan moved into the camera frame and projected; done once per frame (compiled:
    ``kernels.project_rows``; the points are C-ordered rows, which every mask gathers)."""
    k = intrinsics
    p = np.ascontiguousarray(np.asarray(points_lidar).reshape(-1, 3))
    if p.dtype not in (np.float32, np.float64):
        p = p.astype(np.float64)
    m = np.ascontiguousarray(T_cam_from_lidar, dtype=np.float64)
    points, rows, cols = project_rows(p, m, k.fx, k.fy, k.cx, k.cy, k.width, k.height, min_z_m)
    return ProjectedPoints(points, rows, cols, (k.height, k.width))


def lidar_candidates(
    points_lidar: np.ndarray,
    T_cam_from_lidar: np.ndarray,
    intrinsics: Intrinsics,
    mask: np.ndarray,
    min_z_m: float = 0.01,
) -> np.ndarray:
    """(M, 3) camera-frame LiDAR points that project into True pixels of ``mask``.

    A frame with several masks should call ``project_lidar`` once and ``in_mask`` per mask;
    this function is that recipe for a single mask.
    """
    return project_lidar(points_lidar, T_cam_from_lidar, intrinsics, min_z_m).in_mask(mask)


def regular_stride(n: int, max_points: int) -> np.ndarray:
    """Indices of every k-th of ``n`` items, ``k = ceil(n / max_points)``: at most ``max_points``.

    Deterministic and spatially regular on a row-major pixel list, so a capped mask is thinned
    evenly instead of being cut off at some row.
    """
    if n <= max_points:
        return np.arange(n)
    k = -(-n // max_points)
    return np.arange(0, n, k)


def depth_block(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    masks: np.ndarray,
    min_m: float,
    max_m: float,
    max_points: int,
) -> tuple[np.ndarray, list[int]]:
    """The ``depth_candidates`` of every row of the (K, H*W) boolean ``masks`` (row-major
    pixels of the depth image's shape), stacked in one (M, 3) C-ordered array, and the rows
    where each mask's points end (the last mask's end left out, as ``np.split`` takes them)."""
    m = np.packbits(np.asarray(masks, dtype=bool).reshape(len(masks), -1), axis=1)
    pixels, ends, _ = mask_pixels(m, np.asarray(depth).size, np.asarray(depth).shape[1], 0)
    block, ends = depth_at_masks(depth, intrinsics, pixels, ends, min_m, max_m, max_points)
    return block, ends[:-1].tolist()


def mask_pixels(bits: np.ndarray, n: int, width: int, band: int):
    """``kernels.mask_pixels`` of (K, B) packed masks of ``n`` pixels in ``width``-wide rows:
    (ascending set pixels, mask after mask; each mask's end; each mask's N_int for ``band``)."""
    return _mask_pixels(np.ascontiguousarray(bits), n, width, band, POPCOUNT)


def depth_at_masks(depth, intrinsics, pixels, ends, min_m, max_m, max_points):
    """``kernels.depth_at_pixels`` on a depth image: (block, each mask's end in it)."""
    d = np.asarray(depth)
    if d.dtype not in (np.float32, np.float64):
        d = d.astype(np.float64)
    flat = np.ascontiguousarray(d).reshape(-1)
    k = intrinsics
    return depth_at_pixels(
        flat,
        d.shape[1],
        pixels,
        ends,
        float(min_m),
        float(max_m),
        int(max_points),
        k.fx,
        k.fy,
        k.cx,
        k.cy,
    )


def depth_candidates(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    mask: np.ndarray,
    min_m: float,
    max_m: float,
    max_points: int,
) -> np.ndarray:
    """(M, 3) camera-frame points back-projected from the valid depth pixels inside ``mask``.

    Valid: finite, positive and within ``[min_m, max_m]`` (0, NaN and inf mark invalid pixels).
    More than ``max_points`` valid pixels are thinned by ``regular_stride`` in row-major order.
    """
    m = np.asarray(mask, dtype=bool).reshape(1, -1)
    return depth_block(depth, intrinsics, m, min_m, max_m, max_points)[0]
