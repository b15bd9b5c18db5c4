"""3D support of an instance: the LiDAR and depth points that fall inside its mask (SPEC: points).

Candidates are returned in the camera optical frame (z forward, x right, y down),
where clustering measures distances to the camera. Pixel convention: a point projects to
``u = fx*x/z + cx``, ``v = fy*y/z + cy`` and lands in column ``floor(u)``, row ``floor(v)``; a
depth pixel is back-projected through its centre ``(col + 0.5, row + 0.5)``, so projection and
back-projection are inverse to each other. Everything is vectorised numpy; decoded message arrays
are read-only and are never written to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from navpatch.shared.schemas import Intrinsics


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

    def in_mask(self, mask: np.ndarray) -> np.ndarray:
        """(M, 3) the points whose pixel is True in a (H, W) boolean mask (pixels outside the
        mask's shape count as False, so a mask smaller than the intrinsics is safe).

        A mask of the image's own shape is read through the flat pixel indices, computed once
        for all the masks of a frame. Rows are gathered by ``compress``: the same rows as a
        boolean index, three times faster on C-ordered points.
        """
        m = np.asarray(mask, dtype=bool)
        if m.shape == self.image_shape:
            return self.points_cam.compress(m.reshape(-1).take(self.pixels), axis=0)
        h, w = m.shape
        ok = (self.rows < h) & (self.cols < w)
        hit = np.zeros(self.rows.shape, dtype=bool)
        hit[ok] = m[self.rows[ok], self.cols[ok]]
        return self.points_cam[hit]


def _transform_rows(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """(3, N) transformed coordinates, one row per axis: numpy is fastest on contiguous rows."""
    m = np.asarray(matrix, dtype=np.float64)
    p = np.asarray(points).reshape(-1, 3)
    xyz = m[:3, :3] @ p.T.astype(np.float64)
    xyz += m[:3, 3:4]
    return xyz


def _project_rows(xyz: np.ndarray, k: Intrinsics, min_z_m: float) -> ProjectedPoints:
    """Project (3, N) camera-frame coordinates; keep z > min_z_m and pixels inside the image.

    Each test narrows the points the next one computes on (most of a scan is behind the camera
    or beside the image), with the same per-point arithmetic as projecting them all.
    """
    idx = np.flatnonzero(xyz[2] > min_z_m)
    iz = 1.0 / xyz[2].take(idx)
    u = k.fx * xyz[0].take(idx) * iz + k.cx
    keep = np.flatnonzero((u >= 0) & (u < k.width))
    idx, iz, u = idx.take(keep), iz.take(keep), u.take(keep)
    v = k.fy * xyz[1].take(idx) * iz + k.cy
    keep = np.flatnonzero((v >= 0) & (v < k.height))
    idx, u, v = idx.take(keep), u.take(keep), v.take(keep)
    # C-ordered points: every mask of the frame gathers rows of them (``in_mask``)
    points = np.empty((idx.size, 3))
    points[:, 0], points[:, 1], points[:, 2] = xyz[0].take(idx), xyz[1].take(idx), xyz[2].take(idx)
    # u, v >= 0 here, so truncation is floor
    return ProjectedPoints(points, v.astype(np.int64), u.astype(np.int64), (k.height, k.width))


def project_points(
    points_cam: np.ndarray, intrinsics: Intrinsics, min_z_m: float = 0.01
) -> ProjectedPoints:
    """Project camera-frame points; keep those with ``z > min_z_m`` that land inside the image."""
    xyz = np.ascontiguousarray(np.asarray(points_cam, dtype=np.float64).reshape(-1, 3).T)
    return _project_rows(xyz, intrinsics, min_z_m)


def project_lidar(
    points_lidar: np.ndarray,
    T_cam_from_lidar: np.ndarray,
    intrinsics: Intrinsics,
    min_z_m: float = 0.01,
) -> ProjectedPoints:
    """A LiDAR scan moved into the camera frame and projected; done once per frame."""
    return _project_rows(_transform_rows(points_lidar, T_cam_from_lidar), intrinsics, min_z_m)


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


def _valid_pixels(
    flat_depth: np.ndarray, idx: np.ndarray, min_m: float, max_m: float, max_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """(row-major pixel index, depth) of the valid depth pixels among a mask's ascending
    row-major pixel indices ``idx``, thinned to at most ``max_points`` (see
    ``depth_candidates``)."""
    z = flat_depth.take(idx)
    # float64 bounds compare exactly as on float64 depth; z >= min_m > 0 already excludes NaN,
    # -inf and 0, and z <= max_m excludes +inf
    lo, hi = np.float64(min_m), np.float64(max_m)
    valid = (z >= lo) & (z <= hi) if min_m > 0 else (z > 0) & (z <= hi)
    if not math.isfinite(max_m):
        valid &= np.isfinite(z)
    idx, z = idx[valid], z[valid]
    if z.size > max_points:
        keep = regular_stride(z.size, max_points)
        idx, z = idx.take(keep), z.take(keep)
    return idx, z


def depth_block(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    mask_pixels: list[np.ndarray],
    min_m: float,
    max_m: float,
    max_points: int,
) -> tuple[np.ndarray, list[int]]:
    """The ``depth_candidates`` of every mask of a frame, given as its ascending row-major
    pixel indices, stacked in one (M, 3) C-ordered array, and the rows where each mask's points
    end (the last mask's end left out, as ``np.split`` takes them).

    The valid pixels are found mask by mask; the back-projection, elementwise, runs once on
    all of them (the same operations on each pixel, so the same numbers), which saves the
    fixed cost of its dozen numpy calls for every mask but one. Each coordinate is written
    straight into its column (``out=``) instead of being stacked after.
    """
    d = np.asarray(depth)
    flat = d.reshape(-1)
    found = [_valid_pixels(flat, i, min_m, max_m, max_points) for i in mask_pixels]
    if not found:
        return np.zeros((0, 3)), []
    idx = np.concatenate([i for i, _ in found])
    z = np.concatenate([v for _, v in found]).astype(np.float64)
    # row and column as exact floats, without integer division: (idx + 0.5) / W lies at least
    # 0.5 / W inside its row's interval, far beyond rounding for any image size
    f = idx.astype(np.float64)
    rows = np.floor((f + 0.5) / d.shape[1])
    cols = f - rows * d.shape[1]
    k = intrinsics
    out = np.empty((z.size, 3))
    # x = (cols + 0.5 - cx) * z / fx and y likewise, operation for operation
    cols += 0.5
    cols -= k.cx
    cols *= z
    np.divide(cols, k.fx, out=out[:, 0])
    rows += 0.5
    rows -= k.cy
    rows *= z
    np.divide(rows, k.fy, out=out[:, 1])
    out[:, 2] = z
    return out, np.cumsum([i.size for i, _ in found[:-1]]).tolist()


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
    idx = np.flatnonzero(np.asarray(mask, dtype=bool).reshape(-1))  # row-major pixel indices
    return depth_block(depth, intrinsics, [idx], min_m, max_m, max_points)[0]
