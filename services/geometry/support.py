"""One modality's support of a detection: its selected cluster moved into the map and the region
its action makes of it (SPEC: clusters, region; REMOVE regions from LiDAR only), with the
per-frame quantities every detection of a frame shares (``Frame``)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from navpatch.shared.grid import Region
from navpatch.shared.messages import DepthImage, Detection
from navpatch.shared.schemas import MAP_LIMIT_M, Action, Modality

from .cluster import Clusters
from .config import GeometryConfig
from .kernels import selected_ground
from .observations import Support
from .points import ProjectedPoints
from .regions import add_region, extend_region, remove_region


@dataclass(frozen=True)
class Frame:
    """Per-frame quantities shared by every detection of the frame."""

    T_map_cam: np.ndarray
    robot_xy: np.ndarray
    robot_yaw: float
    lidar: ProjectedPoints | None
    depth: DepthImage | None
    T_cam_depth: np.ndarray | None
    # depth aligned to the camera: T_cam_depth is exactly the identity, and applying it would
    # give back the same numbers (x * 1 + y * 0 + z * 0 + 0, never -0.0 here), so it is skipped
    depth_is_camera: bool = False


def _region(
    det: Detection,
    modality: Modality,
    xy: np.ndarray,
    anchor: np.ndarray,
    frame: Frame,
    cfg: GeometryConfig,
    counters: Counter[str],
) -> Region | None:
    """The region of one modality's selected cluster for the detection's action; ``anchor``:
    the mean of ``xy``."""
    res = cfg.grid_resolution_m
    if det.action is Action.ADD:
        return add_region(xy, res)
    if det.action is Action.REMOVE:  # LiDAR only: ``support`` stops the depth modality earlier
        return remove_region(xy, res, cfg.remove_closing_kernel_cells, cfg.remove_margin_m)
    if det.mode is None or det.extent is None:
        counters["extend_without_mode"] += 1
        return None
    e = cfg.extent_m(det.extent)
    pct = cfg.r_obj_percentile
    return extend_region(xy, frame.robot_xy, frame.robot_yaw, det.mode, e, res, pct, anchor)


def support(
    det: Detection,
    modality: Modality,
    cand_cam: np.ndarray,
    clusters: Clusters,
    frame: Frame,
    cfg: GeometryConfig,
    counters: Counter[str],
) -> Support:
    """One modality's selected cluster and its region (SPEC: clusters, region; REMOVE regions
    come from LiDAR only). For EXTEND and REMOVE the cluster's floor-plane points are left out
    of the region and anchor; fewer than ``min_selected_cluster_points`` left: no region
    (``cluster_on_floor``)."""
    n_clu = clusters.selected_size
    no_region = det.action is Action.REMOVE and modality is not Modality.LIDAR  # SPEC
    if n_clu < cfg.min_selected_cluster_points or no_region:
        return Support(modality, len(cand_cam), n_clu, None, None)
    # ground points farther than MAP_LIMIT_M from the map origin are dropped and counted: the
    # cell lattice's integer keys would overflow on them (poses are bounded by the schema, but far
    # depth or LiDAR returns along a steep ray can still land there); one compiled pass
    use_floor = det.action is not Action.ADD and cfg.floor_band_m is not None
    selected = -1 if clusters.selects_all else clusters.selected
    xy, anchor, beyond = selected_ground(
        cand_cam,
        clusters.labels,
        selected,
        frame.T_map_cam,
        cfg.floor_band_m or 0.0,
        use_floor,
        MAP_LIMIT_M,
    )
    if beyond:
        counters["points_beyond_map_limit"] += beyond
        if beyond == n_clu:
            return Support(modality, len(cand_cam), n_clu, None, None)
    if use_floor and len(xy) < cfg.min_selected_cluster_points:  # SPEC: EXTEND shapes
        counters["cluster_on_floor"] += 1  # n_clu and q stay the cluster's
        return Support(modality, len(cand_cam), n_clu, None, None)
    region = _region(det, modality, xy, anchor, frame, cfg, counters)
    return Support(modality, len(cand_cam), n_clu, region, anchor)
