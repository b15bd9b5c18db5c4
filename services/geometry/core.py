"""The geometry stage's pure core: detections + LiDAR + depth + pose -> observations in the map.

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

from navpatch.shared.messages import (
    DepthImage,
    Detection,
    Detections,
    InstanceObservation,
    LidarScan,
    ObservationSet,
    Pose,
)
from navpatch.shared.schemas import Modality, Transform
from navpatch.shared.view import view_change, view_of

from .candidates import FrameMasks, frame_candidates
from .cluster import Clusters, euclidean_clusters_many
from .config import GeometryConfig
from .extrinsics import camera_matrices, sensor_in_camera
from .observations import instance_message
from .points import project_lidar
from .quality import admit, modality_quality
from .support import Frame, support
from .sync import FrameSync, SyncedFrame


def _instance(
    index: int,
    det: Detection,
    n_int: int,
    n_tot: int,
    candidates: list[tuple[Modality, np.ndarray, Clusters]],
    frame: Frame,
    cfg: GeometryConfig,
    counters: Counter[str],
) -> InstanceObservation:
    """Everything geometry says about one detection, from its mask and clustered candidates."""
    supports = [support(det, m, c, k, frame, cfg, counters) for m, c, k in candidates]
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
    frame = Frame(
        T_map_cam=T_map_cam,
        robot_xy=robot_xy,
        robot_yaw=pose_map_base.yaw,
        lidar=projected,
        depth=depth if T_cam_depth is not None else None,
        T_cam_depth=T_cam_depth,
        depth_is_camera=T_cam_depth is not None and depth_is_camera,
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
