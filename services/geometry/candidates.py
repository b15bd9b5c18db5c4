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

import numpy as np

from navpatch.shared.schemas import Modality

from .config import GeometryConfig
from .points import ProjectedPoints, depth_block, transform_points

POINT_RANGE_LIMIT_M = 1.0e4
"""m; camera-frame candidates farther than this on any axis are dropped (``points_beyond_range``):
no LiDAR or depth camera sees 10 km, and the clustering's voxel keys would overflow on the
coordinates a corrupt scan or intrinsics can produce."""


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
    masks: list[np.ndarray],
    lidar: ProjectedPoints | None,
    depth_m: np.ndarray | None,
    depth_intrinsics,
    T_cam_depth: np.ndarray | None,
    cfg: GeometryConfig,
    counters: Counter[str],
) -> list[list[tuple[Modality, np.ndarray]]]:
    """Per (H, W) boolean mask, its (modality, (N, 3) camera-frame candidates), LiDAR first;
    ``T_cam_depth`` None: the depth image is aligned to the camera (no transform); ``depth_m``
    None: no depth."""
    out: list[list[tuple[Modality, np.ndarray]]] = [[] for _ in masks]
    if lidar is not None:
        near = all_near(lidar.points_cam)
        for per_mask, mask in zip(out, masks, strict=True):
            cand = lidar.in_mask(mask)
            per_mask.append((Modality.LIDAR, cand if near else within_range(cand, counters)))
    if depth_m is not None and masks:
        block, cuts = depth_block(
            depth_m,
            depth_intrinsics,
            [np.flatnonzero(m.reshape(-1)) for m in masks],  # row-major pixel indices
            cfg.depth_min_m,
            cfg.depth_max_m,
            cfg.max_depth_points,
        )
        sets = np.split(block, cuts)
        if T_cam_depth is not None:
            # each mask's points on their own, as one transform of each would give them
            sets = [transform_points(np.ascontiguousarray(c), T_cam_depth) for c in sets]
            near = all(all_near(c) for c in sets)
        else:
            near = all_near(block)
        for per_mask, cand in zip(out, sets, strict=True):
            per_mask.append((Modality.DEPTH, cand if near else within_range(cand, counters)))
    return out
