"""The geometry stage's pure core: detections + LiDAR + depth + pose -> observations in the map.

``observe`` does the work of one synchronised frame; per detection it reads like SPEC's table:
mask -> candidates per modality -> cluster (camera frame, distances to the camera) -> region
per action in the map (REMOVE from LiDAR only) -> quality -> admission. ``GeometryCore`` wraps
it with ``FrameSync``: each push may complete waiting detection frames and returns the finished
``ObservationSet`` messages, one per processed ``Detections`` (also when it holds no detection).
No I/O, no clock: the node feeds decoded messages and publishes what comes back.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from navpatch.shared.grid import Region
from navpatch.shared.messages import (
    DepthImage,
    Detection,
    Detections,
    InstanceObservation,
    LidarScan,
    ModalityObservation,
    ObservationSet,
    Pose,
    RegionMsg,
)
from navpatch.shared.schemas import Action, Modality, Transform

from .cluster import euclidean_clusters
from .config import GeometryConfig
from .points import ProjectedPoints, depth_candidates, project_lidar, transform_points
from .quality import admit, border_counts, modality_quality
from .regions import add_region, extend_region, ground_xy, remove_region
from .sync import FrameSync, SyncedFrame


@dataclass(frozen=True)
class _Support:
    """One modality's result for one detection, before it becomes a message."""

    modality: Modality
    n_cand: int
    n_clu: int
    region: Region | None
    anchor_xy: np.ndarray | None


@dataclass(frozen=True)
class _Frame:
    """Per-frame quantities shared by every detection of the frame."""

    T_map_cam: np.ndarray
    robot_xy: np.ndarray
    robot_yaw: float
    lidar: ProjectedPoints | None
    depth: DepthImage | None
    T_cam_depth: np.ndarray | None


class _Messages:
    """``RegionMsg`` of each region of one instance, encoded once per distinct region.

    Built with ``model_construct``: the fields are exactly those ``RegionMsg.from_region``
    computes, from a region whose cells are valid by construction, so validating them again
    here would only repeat what every receiving service does when it decodes the message.
    """

    def __init__(self) -> None:
        self._done: dict[int, tuple[Region, dict]] = {}

    def __call__(self, region: Region | None) -> RegionMsg | None:
        if region is None or region.is_empty:
            return None
        entry = self._done.get(id(region))
        if entry is None:
            i0, j0, w, h = region.bbox()
            cells = region.cells
            idx = (cells[:, 1] - j0).astype(np.int64) * w + (cells[:, 0] - i0)
            fields = dict(
                frame_id=region.frame_id,
                resolution_m=float(region.resolution_m),
                i0=i0,
                j0=j0,
                width=w,
                height=h,
                indices=idx.astype(np.uint32),
            )
            fields["indices"].setflags(write=False)  # shared by the messages of one region
            entry = self._done[id(region)] = (region, fields)  # keeps the id's region alive
        return RegionMsg.model_construct(**entry[1])


def _region(
    det: Detection,
    modality: Modality,
    xy: np.ndarray,
    frame: _Frame,
    cfg: GeometryConfig,
    counters: Counter[str],
) -> Region | None:
    """The region of one modality's selected cluster for the detection's action."""
    res = cfg.grid_resolution_m
    if det.action is Action.ADD:
        return add_region(xy, res)
    if det.action is Action.REMOVE:
        if modality is not Modality.LIDAR:
            return None  # SPEC: REMOVE regions come from LiDAR only
        return remove_region(xy, res, cfg.remove_closing_kernel_cells, cfg.remove_margin_m)
    if det.mode is None or det.extent is None:
        counters["extend_without_mode"] += 1
        return None
    e = cfg.extent_m(det.extent)
    return extend_region(xy, frame.robot_xy, frame.robot_yaw, det.mode, e, res)


def _support(
    det: Detection,
    modality: Modality,
    cand_cam: np.ndarray,
    frame: _Frame,
    cfg: GeometryConfig,
    counters: Counter[str],
) -> _Support:
    """Cluster one modality's candidates and build its region (SPEC: clusters, region)."""
    clusters = euclidean_clusters(cand_cam, cfg.cluster_distance_m, cfg.min_cluster_points)
    n_clu = clusters.selected_size
    if n_clu < cfg.min_selected_cluster_points:
        return _Support(modality, len(cand_cam), n_clu, None, None)
    selected = cand_cam if clusters.selects_all else cand_cam[clusters.selected_indices]
    xy = ground_xy(transform_points(selected, frame.T_map_cam))
    region = _region(det, modality, xy, frame, cfg, counters)
    return _Support(modality, len(cand_cam), n_clu, region, xy.mean(axis=0))


def _instance(
    index: int, det: Detection, frame: _Frame, cfg: GeometryConfig, counters: Counter[str]
) -> InstanceObservation:
    """Everything geometry says about one detection."""
    mask = det.mask.to_array()
    n_int, n_tot = border_counts(mask, cfg.border_band_px)
    supports: list[_Support] = []
    if frame.lidar is not None:
        supports.append(
            _support(det, Modality.LIDAR, frame.lidar.in_mask(mask), frame, cfg, counters)
        )
    if frame.depth is not None:
        cand = depth_candidates(
            frame.depth.depth_m,
            frame.depth.intrinsics,
            mask,
            cfg.depth_min_m,
            cfg.depth_max_m,
            cfg.max_depth_points,
        )
        cand = transform_points(cand, frame.T_cam_depth)
        supports.append(_support(det, Modality.DEPTH, cand, frame, cfg, counters))

    qualities = [
        modality_quality(n_int, n_tot, s.n_cand, s.n_clu, cfg.n_ref(s.modality)) for s in supports
    ]
    admission = admit(
        [(q.q, s.region) for q, s in zip(qualities, supports, strict=True)], cfg.q_min
    )
    msg = _Messages()
    modalities = [
        ModalityObservation.model_construct(
            modality=s.modality,
            n_tot_px=n_tot,
            n_int_px=n_int,
            n_cand=s.n_cand,
            n_clu=s.n_clu,
            q_bnd=q.q_bnd,
            q_pts=q.q_pts,
            q_clu=q.q_clu,
            q=q.q,
            passed=ok,
            region=msg(s.region),
        )
        for s, q, ok in zip(supports, qualities, admission.passed, strict=True)
    ]
    with_region = [
        (q.q, k)
        for k, (q, s) in enumerate(zip(qualities, supports, strict=True))
        if s.region is not None and not s.region.is_empty
    ]
    candidate: Region | None = None
    if [k for _, k in with_region] == [k for k, ok in enumerate(admission.passed) if ok]:
        candidate = admission.region  # every modality with a region passed: the same union
    else:
        for _, k in with_region:
            r = supports[k].region
            candidate = r if candidate is None else candidate.union(r)
    anchor = None
    if with_region:
        best = max(with_region, key=lambda e: (e[0], -e[1]))[1]  # best q, first on a tie
        anchor = tuple(float(v) for v in supports[best].anchor_xy)
    return InstanceObservation.model_construct(
        detection_index=index,
        category=det.category,
        phrase=det.phrase,
        action=det.action,
        mode=det.mode,
        extent=det.extent,
        score=det.score,
        modalities=modalities,
        admitted=admission.admitted,
        region=msg(admission.region),
        candidate_region=msg(candidate),
        weight=admission.weight,
        anchor_xy=anchor,
    )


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
    T_base_cam = detections.camera_extrinsic.matrix()
    T_cam_base = np.linalg.inv(T_base_cam)
    robot_xy = np.asarray(pose_map_base.translation[:2], dtype=np.float64)

    projected = None
    if lidar is not None and detections.detections:
        T_cam_lidar = T_cam_base @ lidar.extrinsic.matrix()
        projected = project_lidar(
            lidar.points, T_cam_lidar, detections.intrinsics, config.projection_min_z_m
        )
    T_cam_depth = None
    if depth is not None and detections.detections:
        if depth.depth_m.shape != (detections.image_height, detections.image_width):
            counters["depth_size_mismatch"] += 1
            depth = None
        else:
            T_cam_depth = T_cam_base @ depth.extrinsic.matrix()
    frame = _Frame(
        T_map_cam=T_map_base @ T_base_cam,
        robot_xy=robot_xy,
        robot_yaw=pose_map_base.yaw,
        lidar=projected,
        depth=depth if T_cam_depth is not None else None,
        T_cam_depth=T_cam_depth,
    )
    observations = [
        _instance(k, det, frame, config, counters) for k, det in enumerate(detections.detections)
    ]
    # model_construct as for the regions (``_Messages``): every field is already valid
    return ObservationSet.model_construct(
        stamp=detections.stamp,
        frame_id="map",
        image_seq=detections.image_seq,
        robot_xy=(float(robot_xy[0]), float(robot_xy[1])),
        observations=observations,
    )


class GeometryCore:
    """Synchronisation plus ``observe``: push messages, get finished ``ObservationSet``s back.

    ``rejected`` counts what was refused or dropped (``stale_stamp_<stream>``, ``no_pose``,
    ``depth_size_mismatch``, ``extend_without_mode``); ``counts`` counts processed frames
    (``frames``, ``expired_frames``, ``frames_without_lidar``, ``frames_without_depth``,
    ``instances``, ``admitted``) for the node's heartbeat.
    """

    def __init__(self, config: GeometryConfig | None = None):
        self.config = config or GeometryConfig()
        self.sync = FrameSync(self.config)
        self.rejected: Counter[str] = self.sync.rejected
        self.counts: Counter[str] = Counter()

    def push_lidar(self, scan: LidarScan) -> list[ObservationSet]:
        """Take a LiDAR scan; return the observation sets of the frames it completed."""
        return self._drain() if self.sync.push_lidar(scan) else []

    def push_depth(self, depth: DepthImage) -> list[ObservationSet]:
        """Take a depth image; return the observation sets of the frames it completed."""
        return self._drain() if self.sync.push_depth(depth) else []

    def push_pose(self, pose: Pose) -> list[ObservationSet]:
        """Take a robot pose; return the observation sets of the frames it completed."""
        return self._drain() if self.sync.push_pose(pose) else []

    def push_detections(self, detections: Detections) -> list[ObservationSet]:
        """Take a detection frame; return the observation sets of the frames it completed."""
        return self._drain() if self.sync.push_detections(detections) else []

    def flush(self) -> list[ObservationSet]:
        """Process every waiting frame with what exists (end of a run)."""
        return [self._process(f) for f in self.sync.flush()]

    def _drain(self) -> list[ObservationSet]:
        return [self._process(f) for f in self.sync.pop_due()]

    def _process(self, frame: SyncedFrame) -> ObservationSet:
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
        out = observe(frame.detections, frame.lidar, frame.depth, frame.pose, cfg, self.rejected)
        self.counts["instances"] += len(out.observations)
        self.counts["admitted"] += sum(o.admitted for o in out.observations)
        return out
