"""The candidate points of every detection of a frame, per modality (SPEC: points).

Per mask, LiDAR first: the scan's points (projected once per frame, ``points.project_lidar``)
whose pixel is in the mask, and the valid depth pixels inside the mask, back-projected (for all
the masks of the frame in one pass, ``points.depth_block``) and moved into the camera frame
unless the depth image is aligned to it. Candidates farther than ``POINT_RANGE_LIMIT_M`` from
the camera on some axis are dropped and counted (``points_beyond_range``); that test runs once
on all of a modality's points of the frame, and set by set only when some point fails it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from navpatch.shared.schemas import Modality

from .config import GeometryConfig
from .points import ProjectedPoints, depth_at_masks, mask_pixels, transform_points

POINT_RANGE_LIMIT_M = 1.0e4
"""m; camera-frame candidates farther than this on any axis are dropped (``points_beyond_range``):
no LiDAR or depth camera sees 10 km, and the clustering's voxel keys would overflow on the
coordinates a corrupt scan or intrinsics can produce."""


@dataclass(frozen=True)
class FrameMasks:
    """The packed masks of a frame's detections and their set pixels, found in one compiled
    pass (``kernels.mask_pixels``): what the candidates and the border term need of them,
    without unpacking a boolean image per mask."""

    bits: np.ndarray  # (K, B) packed, numpy's big bit order (``Mask.bits``)
    height: int
    width: int
    pixels: np.ndarray  # ascending row-major set pixels, mask after mask
    ends: np.ndarray  # (K,) where each mask's pixels end in ``pixels``
    n_int: np.ndarray  # (K,) set pixels at least the border band inside the image

    @classmethod
    def of(cls, bits: list[np.ndarray], height: int, width: int, band_px: int) -> FrameMasks:
        """The masks of ``bits`` (each ``ceil(height * width / 8)`` bytes), N_int for a border
        band of ``band_px`` (``quality.border_counts``)."""
        n_bytes = (height * width + 7) // 8
        b = np.stack(bits) if bits else np.zeros((0, n_bytes), dtype=np.uint8)
        pixels, ends, n_int = mask_pixels(b, height * width, width, max(int(band_px), 0))
        return cls(b, height, width, pixels, ends, n_int)

    def __len__(self) -> int:
        return self.bits.shape[0]

    def n_tot(self, k: int) -> int:
        """N_tot: set pixels of mask ``k``."""
        return int(self.ends[k] - (self.ends[k - 1] if k else 0))

    def array(self, k: int) -> np.ndarray:
        """Mask ``k`` as an (H, W) boolean image."""
        n = self.height * self.width
        return np.unpackbits(self.bits[k], count=n).view(bool).reshape(self.height, self.width)


def all_near(points: np.ndarray) -> bool:
    """Whether every coordinate lies within ``POINT_RANGE_LIMIT_M`` (False on NaN): two
    reductions instead of a mask."""
    lim = POINT_RANGE_LIMIT_M
    return points.size == 0 or bool(points.max() <= lim and points.min() >= -lim)


def within_range(cand: np.ndarray, counters: Counter[str]) -> np.ndarray:
    """Candidates within ``POINT_RANGE_LIMIT_M`` of the camera on every axis; the rest counted."""
    near = (np.abs(cand) <= POINT_RANGE_LIMIT_M).all(axis=1)  # also False for NaN
    if near.all():
        return cand
    counters["points_beyond_range"] += int(np.count_nonzero(~near))
    return cand[near]


def frame_candidates(
    masks: FrameMasks,
    lidar: ProjectedPoints | None,
    depth_m: np.ndarray | None,
    depth_intrinsics,
    T_cam_depth: np.ndarray | None,
    cfg: GeometryConfig,
    counters: Counter[str],
) -> list[list[tuple[Modality, np.ndarray]]]:
    """Per mask of the frame, its (modality, (N, 3) camera-frame candidates), LiDAR first;
    ``T_cam_depth`` None: the depth image is aligned to the camera (no transform); ``depth_m``
    None: no depth (else of the masks' shape)."""
    out: list[list[tuple[Modality, np.ndarray]]] = [[] for _ in range(len(masks))]
    if lidar is not None and len(masks):
        near = all_near(lidar.points_cam)
        if (masks.height, masks.width) == lidar.image_shape:
            found = lidar.in_masks(masks.bits)
        else:
            found = [lidar.in_mask(masks.array(k)) for k in range(len(masks))]
        for per_mask, cand in zip(out, found, strict=True):
            per_mask.append((Modality.LIDAR, cand if near else within_range(cand, counters)))
    if depth_m is not None and len(masks):
        block, ends = depth_at_masks(
            depth_m,
            depth_intrinsics,
            masks.pixels,
            masks.ends,
            cfg.depth_min_m,
            cfg.depth_max_m,
            cfg.max_depth_points,
        )
        starts = [0, *ends[:-1].tolist()]
        sets = [block[a:b] for a, b in zip(starts, ends.tolist(), strict=True)]
        if T_cam_depth is not None:
            # each mask's points on their own, as one transform of each would give them
            sets = [transform_points(np.ascontiguousarray(c), T_cam_depth) for c in sets]
            near = all(all_near(c) for c in sets)
        else:
            near = all_near(block)
        for per_mask, cand in zip(out, sets, strict=True):
            per_mask.append((Modality.DEPTH, cand if near else within_range(cand, counters)))
    return out
