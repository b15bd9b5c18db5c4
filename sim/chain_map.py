"""The no-path part of a failure chain: the final costmap composed again without patches.

The trial's driver sees fusion's composed costmap only, where an ADD or EXTEND cell is LETHAL
whatever lies under it. To know what the map would have been without a patch, the driver keeps
the LiDAR scans and poses it published over the obstacle layer's decay window (``ScanLog``) and,
once, at the end of a trial that failed without a path, replays them into a fresh
``FusionCore`` built from the trial's own fusion settings and static map (``ShadowFusion``).
Its ``compose`` with every active patch reproduces the final costmap (``replay_exact`` records
whether it does, cell for cell); left without some patches it is that map without them. Scans
older than the decay window are not replayed: their marks are dead at the final tick, and what
they cleared was marked earlier still. It runs on the driver's side, so it is the same in
process and over Zenoh, and it costs one replay (tens of scans) plus one plan per candidate.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from navpatch.services.fusion.config import FusionConfig
from navpatch.services.fusion.core import FusionCore
from navpatch.shared.messages import Costmap, LidarScan, Pose
from navpatch.shared.schemas import Action
from navpatch.shared.timeline import PoseHistory

from .failure_chain import BLOCKING, VlmContext, find_blocking, patch_summary
from .metrics import MATCH_TOLERANCE_M, GroundTruthObject, point_polygon_distance
from .navconfig import NavConfig
from .planner import GlobalPlanner

SPARE_S = 1.0
"""s of scans and poses kept beyond the obstacle decay (a tick lags the newest scan)."""


class ScanLog:
    """The scans and poses the driver published over the last ``keep_s`` of sensor time."""

    def __init__(self, keep_s: float):
        self.keep_s = keep_s
        self.scans: deque[LidarScan] = deque()
        self.poses: deque[Pose] = deque()

    def add(self, item: LidarScan | Pose) -> None:
        q = self.scans if isinstance(item, LidarScan) else self.poses
        q.append(item)
        while q and q[0].stamp < item.stamp - self.keep_s:
            q.popleft()


class ShadowFusion:
    """A fresh fusion core with the logged scans folded in up to ``tick`` (see the module)."""

    def __init__(self, config: FusionConfig, log: ScanLog, tick: float):
        self.core, self.tick = FusionCore(config), tick
        poses = PoseHistory(horizon_s=log.keep_s + SPARE_S)
        for pose in log.poses:
            poses.add(pose)
        oldest = tick - config.obstacle_decay_s - SPARE_S
        for scan in log.scans:
            if not oldest <= scan.stamp <= tick + 1e-9:
                continue
            base = poses.matrix_at(scan.stamp)
            if base is None:
                continue
            self.core.update_scan(scan.points, base @ scan.extrinsic.matrix(), scan.stamp)

    def compose(self, patches: Sequence[Any]) -> Costmap:
        self.core.set_patches([(p.action, p.region.to_region()) for p in patches])
        grid = self.core.grid
        data = self.core.compose(self.tick)
        return Costmap(stamp=self.tick, frame_id=grid.frame_id, seq=0, grid=grid, data=data)


def no_path_chain(
    config: FusionConfig,
    log: ScanLog,
    costmap: Costmap,
    patches: Sequence[Any],
    start_xy,
    goal_xy,
    objects: Sequence[GroundTruthObject],
    must_pass: Sequence[GroundTruthObject],
    vlm: VlmContext,
    nav: NavConfig | None = None,
) -> dict[str, Any]:
    """What blocked the path at the end (``failure_chain.find_blocking`` on the replayed map).

    ``patches``: the patch set fusion composed ``costmap`` from. With fusion's
    ``apply_patches`` off (geometric-only) no patch is on the map, so none can block.
    """
    shadow = ShadowFusion(config, log, costmap.stamp)
    applied = list(patches) if config.apply_patches else []
    planner = GlobalPlanner(nav or NavConfig())

    def has_path(left_out: Sequence[int]) -> bool:
        kept = [p for i, p in enumerate(applied) if i not in left_out]
        return planner.plan(shadow.compose(kept), start_xy, goal_xy) is not None

    exact = bool(np.array_equal(shadow.compose(applied).data, costmap.data))
    candidates = [i for i, p in enumerate(applied) if p.action in BLOCKING]
    found = find_blocking(has_path, candidates)
    out = {
        "cause": found["cause"],
        "blocking": [patch_summary(applied[i], objects, vlm) for i in found["blocking"]],
        "candidates": len(candidates),
        "plans": found["plans"],
        "replay_exact": exact,
        "patches_applied": config.apply_patches,
    }

    def remove_on(obj: GroundTruthObject, among: Sequence[Any]) -> bool:
        return any(
            p.action is Action.REMOVE
            and point_polygon_distance(p.anchor_xy, obj.footprint) <= MATCH_TOLERANCE_M
            for p in among
        )

    # remove_active: a REMOVE patch on the object is on the map; remove_in_patch_set: the patch
    # service holds one (they differ only where fusion does not apply patches)
    out["must_pass"] = [
        {"object": o.category, "index": o.index, "remove_active": remove_on(o, applied)}
        | {"remove_in_patch_set": remove_on(o, patches)}
        for o in must_pass
    ]
    return out
