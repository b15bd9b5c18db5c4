"""``stage_ms`` and ``fusion_ms.compose_only_*`` of ``navpatch bench latency``: each stage's
core alone on the benchmark frame, back to back and after the idle gap a service sees.

The detection-to-commit samples (``navpatch.bench``) time the path through the services; these
figures say what of it each core computes, and what the same compute costs when the caches have
had time to lose it (on a shared VM a tenth of a second is enough).
"""

from __future__ import annotations

import time

import numpy as np

from navpatch.shared.codec import decode, encode
from navpatch.shared.grid import GridSpec, Region
from navpatch.shared.schemas import PatchEventKind

FRAME_SPACING_S = 0.25
"""Sensor time between two frames of an instance (``navpatch.bench``'s trials)."""

IDLE_S = 0.15
"""How long a 6 Hz grounding-fed geometry worker waits between frames (about 1/6 s less its
own compute): ``stage_ms.geometry_after_idle`` sleeps this long before each call."""


def _median_ms(fn, n: int, idle_s: float = 0.0) -> float:
    times = []
    for _ in range(n):
        if idle_s:
            time.sleep(idle_s)
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def stage_compute(settings, frame, n: int = 30) -> dict[str, dict[str, float]]:
    """Median compute of each stage's core on the benchmark frame.

    * ``geometry``: ``observe`` called back to back (the figure issue 15's target is set on);
    * ``geometry_after_idle``: the same after ``IDLE_S`` asleep before each call, as the service
      computes at 6 Hz: on a shared VM the caches have lost the stage's code and data by then;
    * ``patches``: the same observations again every 0.25 s: after the second (the commit),
      updates that refresh the patches and change nothing;
    * ``patches_commit``: the update on the latency path, the second frame of fresh instances,
      which commits all four (the first frame is untimed);
    * the codec, encode and decode of the scan and of the detections.
    """
    from navpatch.services.geometry.core import observe
    from navpatch.services.patches.core import PatchCore

    pose, lidar, depth, dets = frame
    obs = observe(dets, lidar, depth, pose.pose, settings.geometry)
    core = PatchCore(settings.patches)
    stamps = iter(np.arange(0, 1e6, FRAME_SPACING_S))

    def geometry():
        observe(dets, lidar, depth, pose.pose, settings.geometry)

    def patches_update():
        core.update(obs.model_copy(update={"stamp": float(next(stamps))}))

    commit_times = []
    for _ in range(n):
        fresh = PatchCore(settings.patches)
        fresh.update(obs.model_copy(update={"stamp": 0.0}))
        second = obs.model_copy(update={"stamp": FRAME_SPACING_S})
        t0 = time.perf_counter()
        events, _ = fresh.update(second)
        commit_times.append((time.perf_counter() - t0) * 1e3)
        if sum(e.kind is PatchEventKind.COMMIT for e in events) != len(dets.detections):
            raise RuntimeError("the benchmark frame's second update did not commit every instance")
    out = {
        "geometry": {"median": _median_ms(geometry, n)},
        "patches": {"median": _median_ms(patches_update, n)},
        "patches_commit": {"median": float(np.median(commit_times))},
        "codec_lidar_20k": {"median": _median_ms(lambda: decode(encode(lidar), type(lidar)), n)},
        "codec_detections": {"median": _median_ms(lambda: decode(encode(dets), type(dets)), n)},
    }
    # last: after a run of sleeps the back-to-back loops above read up to twice their time
    out["geometry_after_idle"] = {"median": _median_ms(geometry, n, IDLE_S), "idle_s": IDLE_S}
    return out


def fusion_time(size: int, n_patches: int = 100, n: int = 30) -> dict[str, float]:
    """Median time of one frozen ``compose`` call (one scan, one stamp, ``n_patches`` patches):
    a part of the tick only; the tick itself is ``bench_fusion``'s."""
    from navpatch.services.fusion.config import FusionConfig
    from navpatch.services.fusion.core import FusionCore
    from navpatch.services.fusion.static_map import StaticMap

    rng = np.random.default_rng(0)
    grid = GridSpec("map", 0.05, 0.0, 0.0, size, size)
    costs = np.zeros(grid.shape, np.uint8)
    costs[:, :2] = costs[:, -2:] = costs[:2] = costs[-2:] = 254  # walls
    core = FusionCore(FusionConfig(), StaticMap(grid, costs))
    patches = []
    for k in range(n_patches):
        c = rng.integers(20, size - 20, 2)
        half = rng.integers(5, 10, 2)  # 100..400 cells
        ii, jj = np.mgrid[c[0] - half[0] : c[0] + half[0], c[1] - half[1] : c[1] + half[1]]
        cells = np.stack([ii.ravel(), jj.ravel()], 1)
        patches.append((("ADD", "REMOVE", "EXTEND")[k % 3], Region.from_cells(cells, 0.05)))
    core.set_patches(patches)
    ang = rng.uniform(0, 2 * np.pi, 20_000)
    rad = rng.uniform(1, 8, 20_000)
    centre = size * 0.025
    pts = np.stack([centre + rad * np.cos(ang), centre + rad * np.sin(ang), 0.3 + 0 * ang], 1)
    core.update_lidar(pts, np.array([centre, centre]), 0.0)
    return {"median": _median_ms(lambda: core.compose(0.1), n), "patches": n_patches}
