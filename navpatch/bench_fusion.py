"""The fusion tick as the service runs it: scans in, the patch set changing, compose and encode.

``navpatch bench latency`` used to time ``FusionCore.compose`` alone, on one frozen scan at one
stamp. What the fusion service does per LiDAR scan is more: the ``FusionSchedule`` folds every
scan into the obstacle layer at its tick, rasterises the patch set when it changed, composes the
costmap, and the node encodes each costmap it publishes. This benchmark feeds a
``FusionSchedule`` exactly as ``FusionNode`` does (a scan, then the PatchSet of the same stamp,
as the patch service publishes one set per processed frame) and times each call:

* ``tick``: everything a published costmap costs: the call that produces it (add_scan +
  add_patch_set, which integrates the scans held since the last tick, rasterises a changed patch
  set and composes) plus encoding it; a scan between two ticks is only held (about 0.05 ms);
* its parts, summed per tick: ``scan`` (``update_scan``, for every scan the tick integrates),
  ``patches`` (``set_patches``), ``compose`` and ``encode``.

Two streams of ``n_scans`` scans at 10 Hz (costmaps at fusion's 5 Hz): ``realistic``, the
synthetic world's LiDAR (20 000 rays from a robot driving its scripted path through the room),
and ``scattered``, 20 000 returns spread uniformly 1 to 8 m around a moving sensor, the obstacle
layer's worst case. The patch set changes every fifth scan (``n_patches`` regions, a fifth of
them replaced by new ones). Beside it, the floor of the same machine in the same run: one copy
of the grid (``np.copyto``) and msgpack of its bytes, which any compose plus encode must pay.

The stream is built before the clock starts (only fusion is timed), and the process runs under
the allocator policy every service process runs under (``shared.memory``): with glibc's defaults
each 4 MB costmap buffer is fresh memory, and its page faults were most of the encode time.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np

from navpatch.services.fusion.config import FusionConfig
from navpatch.services.fusion.core import FusionCore
from navpatch.services.fusion.schedule import FusionSchedule
from navpatch.services.fusion.static_map import StaticMap
from navpatch.shared.codec import encode
from navpatch.shared.grid import GridSpec, Region
from navpatch.shared.memory import retain_freed_memory
from navpatch.shared.messages import LidarScan, Patch, PatchSet, RegionMsg
from navpatch.shared.schemas import Action, Transform

RES = 0.05
SCAN_HZ = 10.0


def stats_ms(ms: list[float]) -> dict[str, float]:
    """Median, p99 and count of timings in ms (the benchmarks' common summary)."""
    a = np.asarray(ms, dtype=np.float64)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "n": len(a)}


def _grid(size: int) -> StaticMap:
    grid = GridSpec("map", RES, 0.0, 0.0, size, size)
    costs = np.zeros(grid.shape, np.uint8)
    costs[:, :2] = costs[:, -2:] = costs[:2] = costs[-2:] = 254  # walls
    return StaticMap(grid, costs)


def _patch(k: int, stamp: float, rng: np.random.Generator, centre: np.ndarray) -> Patch:
    c = (centre / RES + rng.integers(-60, 60, 2)).astype(int)
    half = rng.integers(5, 10, 2)  # 100..400 cells
    ii, jj = np.mgrid[c[0] - half[0] : c[0] + half[0], c[1] - half[1] : c[1] + half[1]]
    region = Region.from_cells(np.stack([ii.ravel(), jj.ravel()], 1), RES)
    action = (Action.ADD, Action.REMOVE, Action.EXTEND)[k % 3]
    return Patch(
        instance_id=k,
        category="bench",
        action=action,
        mode="AROUND" if action is Action.EXTEND else None,
        extent="small" if action is Action.EXTEND else None,
        region=RegionMsg.from_region(region),
        anchor_xy=tuple(float(v) for v in c * RES),
        committed_at=0.0,
        updated_at=stamp,
        expires_at=stamp + 20.0,
    )


def _streams(kind: str, n_scans: int, centre: np.ndarray, rng: np.random.Generator):
    """(stamp, LidarScan in the lidar frame, map_from_base 4x4) for each scan of ``kind``."""
    if kind == "realistic":
        from navpatch.synthetic import SyntheticScenario  # the test world: a benchmark may use it

        duration_s = n_scans / SCAN_HZ
        scenario = SyntheticScenario(rate_hz=SCAN_HZ, lidar_rays=20_000, duration_s=duration_s)
        offset = centre - np.array([4.0, 3.0])  # the 8 x 6 m room in the middle of the grid
        for k in range(n_scans):
            frame = scenario.frame(k)
            pose = frame.pose.pose.matrix()
            pose[:2, 3] += offset
            yield frame.stamp, frame.lidar, pose
        return
    for k in range(n_scans):
        t = k / SCAN_HZ
        ang, rad = rng.uniform(0, 2 * np.pi, 20_000), rng.uniform(1, 8, 20_000)
        pts = np.stack([rad * np.cos(ang), rad * np.sin(ang), 0.3 + 0 * ang], 1)
        x, y = centre + np.array([0.08 * k, 0.0])  # a sensor moving at 0.8 m/s, turning
        pose = Transform.from_xy_yaw(float(x), float(y), 0.02 * k).matrix()
        scan = LidarScan(stamp=t, frame_id="lidar", extrinsic=Transform(), points=pts)
        yield t, scan, pose


def tick_stream(size: int, kind: str, n_scans: int = 60, n_patches: int = 100) -> dict[str, Any]:
    """Whole-tick and part times (ms) of one stream on a ``size`` x ``size`` grid."""
    allocator_policy = retain_freed_memory()  # as every service process does (runtime.main)
    rng = np.random.default_rng(0)
    centre = np.array([size * RES / 2, size * RES / 2])
    core = FusionCore(FusionConfig(), _grid(size))
    poses: dict[float, np.ndarray] = {}
    schedule = FusionSchedule(core, lambda t: poses.get(round(t, 6)))
    parts: dict[str, float] = defaultdict(float)

    def timed(name: str, fn: Callable) -> Callable:
        def wrapper(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                parts[name] += (time.perf_counter() - t0) * 1e3

        return wrapper

    core.update_scan = timed("scan", core.update_scan)
    core.set_patches = timed("patches", core.set_patches)
    core.compose = timed("compose", core.compose)
    patches = [_patch(k, 0.0, rng, centre) for k in range(n_patches)]
    ticks, per_part, costmaps = [], defaultdict(list), 0
    stream = list(_streams(kind, n_scans, centre, rng))  # built first: only fusion is timed
    for i, (t, scan, pose) in enumerate(stream):
        poses[round(t, 6)] = pose
        if i % 5 == 0 and i:  # a fifth of the patches replaced
            for k in rng.choice(n_patches, n_patches // 5, replace=False):
                patches[k] = _patch(int(k) + 1000 * i, t, rng, centre)
        ps = PatchSet(stamp=t, frame_id="map", seq=i, strategy="bench", patches=list(patches))
        parts.clear()
        t0 = time.perf_counter()
        out = schedule.add_scan(scan) + schedule.add_patch_set(ps)
        te = time.perf_counter()
        for cm in out:
            encode(cm)
        parts["encode"] = (time.perf_counter() - te) * 1e3
        if not out:  # a scan between two ticks is only held: its work is done at the tick
            continue
        ticks.append((time.perf_counter() - t0) * 1e3)
        costmaps += len(out)
        for name in ("scan", "patches", "compose", "encode"):
            per_part[name].append(parts.get(name, 0.0))
    warm = slice(3, None)  # the first ticks fill caches and the obstacle layer
    return {
        **stats_ms(ticks[warm]),
        "parts": {k: stats_ms(v[warm]) for k, v in per_part.items()},
        "scans": n_scans,
        "costmaps": costmaps,
        "ticks_timed": len(ticks[warm]),
        "points_per_scan": 20_000,
        "patches": n_patches,
        "allocator_policy": allocator_policy,
    }


def floor_ms(size: int, n: int = 30) -> dict[str, float]:
    """What any tick must pay at least: one grid copy and msgpack of the grid's bytes."""
    a, b = np.zeros((size, size), np.uint8), np.ones((size, size), np.uint8)
    copy, pack = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        np.copyto(a, b)
        t1 = time.perf_counter()
        msgpack.packb(a.tobytes())
        t2 = time.perf_counter()
        copy.append((t1 - t0) * 1e3)
        pack.append((t2 - t1) * 1e3)
    return {"copy_grid": float(np.median(copy)), "msgpack_grid": float(np.median(pack))}


def fusion_tick_bench(sizes=(400, 2000), n_scans: int = 60) -> dict[str, Any]:
    """``fusion_ms.tick_<size>`` and ``tick_<size>_scattered`` with their parts and the floor."""
    out: dict[str, Any] = {}
    for size in sizes:
        out[f"tick_{size}"] = tick_stream(size, "realistic", n_scans)
        out[f"tick_{size}_scattered"] = tick_stream(size, "scattered", n_scans)
        out[f"floor_{size}"] = floor_ms(size)
    out["target_2000"] = {"median": 10.0, "p99": 20.0, "stream": "realistic"}
    return out
