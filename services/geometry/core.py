"""The geometry stage's pure core: detections + LiDAR + depth + pose -> observations in the map.

Over 300 lines because ``observe`` keeps SPEC's order in one place; its steps are modules.

``observe`` does the work of one synchronised frame, in SPEC's order: per detection, mask ->
candidates per modality; then the clusters of every candidate set of the frame in one pass
(camera frame, distances to the camera; one pass because the voxel search costs mostly its fixed
overhead, see ``linking``); then per detection, region per action in the map (REMOVE from LiDAR
only) -> quality -> admission. Frame-wide work is done once: the scan is transformed and
projected once, the depth pixels of every mask are back-projected in one pass (``candidates``),
a depth image aligned to the camera needs no transform at all, and the extrinsics' matrices are
computed once per distinct extrinsic (``extrinsics``). The set
also says how far the frame's camera view (synced pose, then the camera extrinsic) lies from the
view of the VLM image its proposals came from (``view_change``, ``shared.view``), so that
navpatch-plus can tell a stale phrase. ``GeometryCore`` wraps it with ``FrameSync``: each push
may complete waiting detection frames and returns the finished ``ObservationSet`` messages, one
per processed ``Detections`` (also when it holds no detection), with what it refused and
discarded (``GeometryResult``). No I/O, no clock: the node feeds decoded messages, publishes
what comes back and counts the rest.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from navpatch.shared.grid import Region
from navpatch.shared.messages import (
    DepthImage,
    Detection,
    Detections,
    InstanceObservation,
    LidarScan,
    ObservationSet,
    Pose,
)
from navpatch.shared.schemas import MAP_LIMIT_M, Action, Modality, Transform
from navpatch.shared.view import view_change, view_of

from .candidates import POINT_RANGE_LIMIT_M, FrameMasks, frame_candidates
from .cluster import Clusters, euclidean_clusters_many
from .config import GeometryConfig
from .extrinsics import camera_matrices, sensor_in_camera
from .kernels import selected_ground
from .observations import Support, instance_message
from .points import ProjectedPoints, project_lidar
from .quality import admit, modality_quality
from .regions import add_region, extend_region, ground_xy, mean_xy, remove_region
from .sync import FrameSync, SyncedFrame

# Ground points farther than MAP_LIMIT_M from the map origin are dropped (counted as
# ``points_beyond_map_limit``): the cell lattice's integer keys would overflow on them. Poses are
# bounded by the schema, but far depth or LiDAR returns along a steep ray can still land there.
# Candidates lie within POINT_RANGE_LIMIT_M of the camera on every axis, so their map (x, y) lie
# within sqrt(3) times that of the camera's position: with the camera farther than
# _MAP_MARGIN_M inside the limit, no point can pass it and the test is skipped (``map_bounded``).
_MAP_MARGIN_M = 10 * POINT_RANGE_LIMIT_M


@dataclass(frozen=True)
class _Frame:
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
    map_bounded: bool = False  # no candidate can reach MAP_LIMIT_M (see _MAP_MARGIN_M)


def _region(
    det: Detection,
    modality: Modality,
    xy: np.ndarray,
    anchor: np.ndarray,
    frame: _Frame,
    cfg: GeometryConfig,
    counters: Counter[str],
) -> Region | None:
    """The region of one modality's selected cluster for the detection's action; ``anchor``:
    the mean of ``xy``."""
    res = cfg.grid_resolution_m
    if det.action is Action.ADD:
        return add_region(xy, res)
    if det.action is Action.REMOVE:  # LiDAR only: ``_support`` stops the depth modality earlier
        return remove_region(xy, res, cfg.remove_closing_kernel_cells, cfg.remove_margin_m)
    if det.mode is None or det.extent is None:
        counters["extend_without_mode"] += 1
        return None
    e = cfg.extent_m(det.extent)
    pct = cfg.r_obj_percentile
    return extend_region(xy, frame.robot_xy, frame.robot_yaw, det.mode, e, res, pct, anchor)


def _support(
    det: Detection,
    modality: Modality,
    cand_cam: np.ndarray,
    clusters: Clusters,
    frame: _Frame,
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
    use_floor = det.action is not Action.ADD and cfg.floor_band_m is not None
    if frame.map_bounded:  # every step below in one compiled pass (``kernels``)
        selected = -1 if clusters.selects_all else clusters.selected
        xy, anchor = selected_ground(
            cand_cam, clusters.labels, selected, frame.T_map_cam, cfg.floor_band_m or 0.0, use_floor
        )
        if use_floor and len(xy) < cfg.min_selected_cluster_points:
            counters["cluster_on_floor"] += 1
            return Support(modality, len(cand_cam), n_clu, None, None)
        region = _region(det, modality, xy, anchor, frame, cfg, counters)
        return Support(modality, len(cand_cam), n_clu, region, anchor)
    if clusters.selects_all:  # the same C-ordered points that gathering them would copy
        selected = np.ascontiguousarray(cand_cam)
    else:
        # ``compress``: the rows a boolean index takes, three times faster on (N, 3) points
        selected = cand_cam.compress(clusters.labels == clusters.selected, axis=0)
    # ``transform_points`` on (N, 3) float64 points, without its conversions
    T = frame.T_map_cam
    points = selected @ T[:3, :3].T + T[:3, 3]
    xy = points[:, :2]  # ``ground_xy``
    if not frame.map_bounded:
        inside = (np.abs(xy) <= MAP_LIMIT_M).all(axis=1)  # also False for NaN
        if not inside.all():
            counters["points_beyond_map_limit"] += int(np.count_nonzero(~inside))
            points = points[inside]
            if len(points) == 0:
                return Support(modality, len(cand_cam), n_clu, None, None)
            xy = ground_xy(points)
    if use_floor:  # SPEC: EXTEND shapes
        # ``off_floor``: the kept (x, y), a C-ordered copy as a boolean index gives
        xy = xy.compress(points[:, 2] >= cfg.floor_band_m, axis=0)
        if len(xy) < cfg.min_selected_cluster_points:  # n_clu and q stay the cluster's
            counters["cluster_on_floor"] += 1
            return Support(modality, len(cand_cam), n_clu, None, None)
    anchor = mean_xy(xy)
    region = _region(det, modality, xy, anchor, frame, cfg, counters)
    return Support(modality, len(cand_cam), n_clu, region, anchor)


def _instance(
    index: int,
    det: Detection,
    n_int: int,
    n_tot: int,
    candidates: list[tuple[Modality, np.ndarray, Clusters]],
    frame: _Frame,
    cfg: GeometryConfig,
    counters: Counter[str],
) -> InstanceObservation:
    """Everything geometry says about one detection, from its mask and clustered candidates."""
    supports = [_support(det, m, c, k, frame, cfg, counters) for m, c, k in candidates]
    qualities = [
        modality_quality(n_int, n_tot, s.n_cand, s.n_clu, cfg.n_ref(s.modality)) for s in supports
    ]
    admission = admit(
        [(q.q, s.region) for q, s in zip(qualities, supports, strict=True)], cfg.q_min
    )
    return instance_message(index, det, n_int, n_tot, supports, qualities, admission)


def observe(
    detections: Detections,
    lidar: LidarScan | None,
    depth: DepthImage | None,
    pose_map_base: Transform,
    config: GeometryConfig,
    counters: Counter[str] | None = None,
) -> ObservationSet:
    """The observations of one synchronised detection frame, in the map frame.

    ``counters`` (optional) collects what was skipped, e.g. a depth image whose size differs
    from the detection masks (``depth_size_mismatch``).
    """
    counters = Counter() if counters is None else counters
    T_map_base = pose_map_base.matrix()
    T_base_cam, _ = camera_matrices(detections.camera_extrinsic)
    robot_xy = np.asarray(pose_map_base.translation[:2], dtype=np.float64)

    projected = None
    if lidar is not None and detections.detections:
        T_cam_lidar, _ = sensor_in_camera(detections.camera_extrinsic, lidar.extrinsic)
        projected = project_lidar(
            lidar.points, T_cam_lidar, detections.intrinsics, config.projection_min_z_m
        )
    T_cam_depth, depth_is_camera = None, False
    if depth is not None and detections.detections:
        if depth.depth_m.shape != (detections.image_height, detections.image_width):
            counters["depth_size_mismatch"] += 1
            depth = None
        else:
            T_cam_depth, depth_is_camera = sensor_in_camera(
                detections.camera_extrinsic, depth.extrinsic
            )
    T_map_cam = T_map_base @ T_base_cam
    frame = _Frame(
        T_map_cam=T_map_cam,
        robot_xy=robot_xy,
        robot_yaw=pose_map_base.yaw,
        lidar=projected,
        depth=depth if T_cam_depth is not None else None,
        T_cam_depth=T_cam_depth,
        depth_is_camera=T_cam_depth is not None and depth_is_camera,
        map_bounded=max(abs(float(T_map_cam[0, 3])), abs(float(T_map_cam[1, 3])))
        <= MAP_LIMIT_M - _MAP_MARGIN_M,
    )
    masks = FrameMasks.of(
        [d.mask.bits for d in detections.detections],
        detections.image_height,
        detections.image_width,
        config.border_band_px,
    )
    candidates = frame_candidates(
        masks,
        frame.lidar,
        None if frame.depth is None else frame.depth.depth_m,
        None if frame.depth is None else frame.depth.intrinsics,
        None if frame.depth_is_camera else frame.T_cam_depth,
        config,
        counters,
    )
    # every candidate set of the frame is clustered in one pass (see ``linking``)
    clusters = iter(
        euclidean_clusters_many(
            [c for per_mask in candidates for _, c in per_mask],
            config.cluster_distance_m,
            config.min_cluster_points,
        )
    )
    observations = [
        _instance(
            k,
            det,
            int(masks.n_int[k]),
            masks.n_tot(k),
            [(m, c, next(clusters)) for m, c in cands],
            frame,
            config,
            counters,
        )
        for k, (det, cands) in enumerate(zip(detections.detections, candidates, strict=True))
    ]
    then = detections.proposal_view
    return ObservationSet(
        stamp=detections.stamp,
        frame_id="map",
        image_seq=detections.image_seq,
        robot_xy=(float(robot_xy[0]), float(robot_xy[1])),
        observations=observations,
        view_change=None if then is None else view_change(view_of(frame.T_map_cam), then),
    )


@dataclass(frozen=True)
class GeometryResult:
    """What one push gives back: the observation sets of the frames it completed (in order),
    why the pushed message itself was refused (``stale_stamp_<stream>``; None: it was taken),
    and the parts of those frames that could not be used, by reason (``no_pose`` frames,
    ``depth_size_mismatch``, ``extend_without_mode``, ``points_beyond_range``,
    ``points_beyond_map_limit``, ``cluster_on_floor``: an EXTEND or REMOVE modality left
    without a region)."""

    observations: list[ObservationSet] = field(default_factory=list)
    rejected: str | None = None
    discarded: Counter[str] = field(default_factory=Counter)


class GeometryCore:
    """Synchronisation plus ``observe``: push messages, get a ``GeometryResult`` back (the
    finished ``ObservationSet``s, and what was refused or discarded, for the node to count).

    ``counts`` counts processed frames (``frames``, ``expired_frames``, ``frames_without_lidar``,
    ``frames_without_depth``, ``instances``, ``admitted``) for the node's heartbeat.
    """

    def __init__(self, config: GeometryConfig | None = None):
        self.config = config or GeometryConfig()
        self.sync = FrameSync(self.config)
        self.counts: Counter[str] = Counter()

    def push_lidar(self, scan: LidarScan) -> GeometryResult:
        """Take a LiDAR scan; return the frames it completed."""
        return self._drain(self.sync.push_lidar(scan))

    def push_depth(self, depth: DepthImage) -> GeometryResult:
        """Take a depth image; return the frames it completed."""
        return self._drain(self.sync.push_depth(depth))

    def push_pose(self, pose: Pose) -> GeometryResult:
        """Take a robot pose; return the frames it completed."""
        return self._drain(self.sync.push_pose(pose))

    def push_detections(self, detections: Detections) -> GeometryResult:
        """Take a detection frame; return the frames it completed."""
        return self._drain(self.sync.push_detections(detections))

    def flush(self) -> GeometryResult:
        """Process every waiting frame with what exists (end of a run)."""
        return self._complete(self.sync.flush)

    def _drain(self, refused: str | None) -> GeometryResult:
        if refused is not None:  # a refused message completes nothing
            return GeometryResult(rejected=refused)
        return self._complete(self.sync.pop_due)

    def _complete(self, take: Callable[[Counter[str]], list[SyncedFrame]]) -> GeometryResult:
        discarded: Counter[str] = Counter()
        frames = take(discarded)
        return GeometryResult([self._process(f, discarded) for f in frames], None, discarded)

    def _process(self, frame: SyncedFrame, discarded: Counter[str]) -> ObservationSet:
        cfg = self.config
        self.counts["frames"] += 1
        self.counts["expired_frames"] += int(frame.expired)
        has_work = bool(frame.detections.detections)
        self.counts["frames_without_lidar"] += int(
            has_work and cfg.use_lidar and frame.lidar is None
        )
        self.counts["frames_without_depth"] += int(
            has_work and cfg.use_depth and frame.depth is None
        )
        out = observe(frame.detections, frame.lidar, frame.depth, frame.pose, cfg, discarded)
        self.counts["instances"] += len(out.observations)
        self.counts["admitted"] += sum(o.admitted for o in out.observations)
        return out
