"""3D support of an instance: the LiDAR and depth points that fall inside its mask (SPEC: points).

Candidates are returned in the camera optical frame (z forward, x right, y down),
where clustering measures distances to the camera. Pixel convention: a point projects to
``u = fx*x/z + cx``, ``v = fy*y/z + cy`` and lands in column ``floor(u)``, row ``floor(v)``; a
depth pixel is back-projected through its centre ``(col + 0.5, row + 0.5)``, so projection and
back-projection are inverse to each other. Everything is vectorised numpy; decoded message arrays
are read-only and are never written to.
"""

from __future__ import annotations

from dataclasses import dataclass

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

    def in_mask(self, mask: np.ndarray) -> np.ndarray:
        """(M, 3) the points whose pixel is True in a (H, W) boolean mask (pixels outside the
        mask's shape count as False, so a mask smaller than the intrinsics is safe)."""
        m = np.asarray(mask, dtype=bool)
        h, w = m.shape
        ok = (self.rows < h) & (self.cols < w)
        hit = np.zeros(self.rows.shape, dtype=bool)
        hit[ok] = m[self.rows[ok], self.cols[ok]]
        return self.points_cam[hit]


def _transform_rows(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """(3, N) transformed coordinates, one row per axis: numpy is fastest on contiguous rows."""
    m = np.asarray(matrix, dtype=np.float64)
    p = np.asarray(points).reshape(-1, 3)
    return m[:3, :3] @ p.T.astype(np.float64) + m[:3, 3:4]


def _project_rows(xyz: np.ndarray, k: Intrinsics, min_z_m: float) -> ProjectedPoints:
    """Project (3, N) camera-frame coordinates; keep z > min_z_m and pixels inside the image."""
    x, y, z = xyz
    iz = np.where(z > min_z_m, 1.0 / np.maximum(z, min_z_m), np.nan)  # NaN fails every test
    u = k.fx * x * iz + k.cx
    v = k.fy * y * iz + k.cy
    idx = np.flatnonzero((u >= 0) & (u < k.width) & (v >= 0) & (v < k.height))
    # u, v >= 0 here, so truncation is floor
    return ProjectedPoints(xyz[:, idx].T, v[idx].astype(np.int64), u[idx].astype(np.int64))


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
    d = np.asarray(depth)
    idx = np.flatnonzero(np.asarray(mask, dtype=bool).ravel())  # row-major pixel indices
    z = d.ravel()[idx].astype(np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(z) & (z > 0) & (z >= min_m) & (z <= max_m)
    idx, z = idx[valid], z[valid]
    keep = regular_stride(z.size, max_points)
    idx, z = idx[keep], z[keep]
    rows, cols = np.divmod(idx, d.shape[1])
    k = intrinsics
    x = (cols + 0.5 - k.cx) * z / k.fx
    y = (rows + 0.5 - k.cy) * z / k.fy
    return np.stack([x, y, z], axis=1)
