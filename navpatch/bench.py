"""``navpatch bench latency``: detection-to-commit latency, per-stage compute, fusion time.

The frame is the synthetic scenario's frame 30 re-cast with enough LiDAR rays for a 20k-point
scan, a 424x240 aligned depth image, and four detected instances (cone, curtain, cable, box).
A trial sends that frame every 0.25 s of sensor time until each of the four instances has
committed; the next trial starts 30 s of sensor time later, so the previous patches have been
revoked and the instances commit afresh. A sample is the time from putting the ``Detections``
message to receiving a ``COMMIT`` event it caused, through the geometry and patch services:

* ``zenoh``: both services as separate processes in peer mode, meeting at a router in this
  process and then linked directly, all on loopback (as the robot's services run on one host);
* ``zenoh_via_router``: the same in client mode, every message through the router (as services
  on different hosts, or behind access control, run);
* ``inproc``: the same nodes on the in-process bus (codec included, no transport), each sample
  put as soon as the bus has drained: the compute of the path, hot;
* ``inproc_after_gap``: the same after ``SENSOR_GAP_S`` idle before each sample, as long as the
  Zenoh runs wait for the sensors to be taken in: the compute of the path as the services over
  Zenoh find it, so that ``zenoh`` minus it is what the transport adds.

Beside it, in the same run, ``hop_ms`` (``bench_hop``): one hop between two processes, bare
zenoh-python beside the project's bus (Service shell, inbox, codec, validation), 2 kB and 240 kB.

Writes ``DIR/latency.json`` (the raw samples too) and the effective configuration beside it as
``DIR/config.json``, then their histogram as ``DIR/latency.png`` (``navpatch.plots``). A fourth
Zenoh run, peer mode again with the services tracing (``shared.trace``), gives
``detection_to_commit_steps_ms``: where each committing frame's time goes (``bench_steps``), and
its own samples beside them, to show what the tracing costs. The JSON's
``targets`` holds issue 15's targets beside the figures of the run (``bench_targets``). Each
stage's core alone is ``bench_stages``'s.
"""

from __future__ import annotations

import asyncio
import json
import os
import platform
import time
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np

from navpatch.bench_fusion import fusion_tick_bench, stats_ms
from navpatch.bench_hop import hop_bench
from navpatch.bench_stages import FRAME_SPACING_S, fusion_time, stage_compute
from navpatch.bench_steps import fresh_trace_dir, load_traces, steps_ms
from navpatch.bench_targets import verdict
from navpatch.nodes import build_node
from navpatch.plots import SAMPLES_KEY, latency_png, optional
from navpatch.settings import effective_config, load_settings
from navpatch.shared import trace
from navpatch.shared.bus import Bus, InprocBus
from navpatch.shared.codec import decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import PatchEvent, PatchSet
from navpatch.shared.schemas import PatchEventKind

FRAME_INDEX = 30
LIDAR_POINTS = 20_000
TRIAL_PERIOD_S = 30.0
SENSOR_GAP_S = 0.03
"""s between putting a frame's sensor messages and its detections over Zenoh: the services take
the sensors in first, as on a robot where they stream continuously."""


def bench_frame():
    """(pose, lidar, depth, detections) of the benchmark frame."""
    from navpatch.services.grounding.config import GroundingConfig
    from navpatch.services.grounding.core import GroundingCore
    from navpatch.shared.messages import Proposal
    from navpatch.synthetic import SyntheticScenario
    from navpatch.synthetic.backends import synthetic_grounding

    scenario = SyntheticScenario(seed=0, lidar_rays=30_000)
    frame = scenario.frame(FRAME_INDEX)
    pts = frame.lidar.points
    if len(pts) < LIDAR_POINTS:
        raise RuntimeError(f"benchmark scan has only {len(pts)} points")
    keep = np.linspace(0, len(pts) - 1, LIDAR_POINTS).astype(int)  # even thinning of the sweep
    lidar = frame.lidar.model_copy(update={"points": pts[keep]})
    proposals = [
        Proposal(
            category=a["category"],
            phrase=a["phrase"],
            action=a["action"],
            confidence=0.9,
            mode=a.get("mode"),
            extent=a.get("extent"),
        )
        for a in scenario.vlm_script()["answers"][0]["proposals"]
    ]
    backend = synthetic_grounding(seed=0)
    found = backend.detect(frame.rgb, proposals)
    dets = GroundingCore(GroundingConfig()).build(frame.rgb, None, found)
    if len(dets.detections) != 4:
        raise RuntimeError(f"benchmark frame has {len(dets.detections)} detections, not 4")
    return frame.pose, lidar, frame.depth, dets


def _stamped(msg, stamp: float, **extra):
    return msg.model_copy(update={"stamp": stamp, **extra})


async def _measure(
    bus: Bus,
    keys: Keys,
    frame,
    trials: int,
    settle,
    gap_s: float = 0.0,
    frames: list[tuple[float, float, float]] | None = None,
) -> list[float]:
    """The samples, ms; ``frames`` (if given) gets (stamp, t0, first commit received) of each
    committing frame, for the steps of a traced run."""
    pose, lidar, depth, dets = frame
    pubs = {
        k: bus.publisher(k, block_on_congestion=True) for k in (keys.pose, keys.lidar, keys.depth)
    }
    det_pub = bus.publisher(keys.detections, block_on_congestion=True)
    commits: list[tuple[float, float]] = []  # (event stamp, receive time)
    done: dict[int, asyncio.Event] = {}
    expected: dict[int, int] = {}  # COMMITs a frame's PatchSet shows (committed at its stamp)

    def on_event(key: str, payload: bytes) -> None:
        ev = decode(payload, PatchEvent)
        if ev.kind is PatchEventKind.COMMIT:
            commits.append((ev.stamp, time.perf_counter()))

    def on_set(key: str, payload: bytes) -> None:
        ps = decode(payload, PatchSet)
        if ps.image_seq in done:
            expected[ps.image_seq] = sum(abs(p.committed_at - ps.stamp) < 1e-6 for p in ps.patches)
            done[ps.image_seq].set()

    bus.subscribe(keys.patch_events, on_event, capacity=10_000)
    bus.subscribe(keys.patch_set, on_set, capacity=10_000)
    await settle()
    samples: list[float] = []
    seq = 0
    for trial in range(trials):
        committed = 0
        for j in range(8):
            stamp = trial * TRIAL_PERIOD_S + j * FRAME_SPACING_S
            for key, msg in ((keys.pose, pose), (keys.lidar, lidar), (keys.depth, depth)):
                pubs[key].put(encode(_stamped(msg, stamp)))
            payload = encode(_stamped(dets, stamp, image_seq=seq))
            done[seq] = asyncio.Event()
            # the sensors are taken in first, as on a robot where they stream continuously:
            # the sample is the detection's own path, not the queue of sensor decoding ahead
            if isinstance(bus, InprocBus):
                await bus.drain()
                if gap_s:  # idle as long as the services over Zenoh are before each sample
                    await asyncio.sleep(gap_s)
            else:
                await asyncio.sleep(SENSOR_GAP_S)
            t0 = time.perf_counter()
            det_pub.put(payload)
            if isinstance(bus, InprocBus):
                await bus.drain()
            await asyncio.wait_for(done[seq].wait(), 10)
            # over Zenoh the events and the set travel on different keys: the set can come first
            await asyncio.wait_for(_arrived(commits, stamp, expected[seq]), 10)
            seq += 1
            hits = [t - t0 for s, t in commits if abs(s - stamp) < 1e-6]
            if frames is not None and hits:
                frames.append((stamp, t0, t0 + min(hits)))
            samples += hits
            committed += len(hits)
            if committed >= 4:
                break
    return [s * 1e3 for s in samples]


async def _arrived(commits: list[tuple[float, float]], stamp: float, n: int) -> None:
    """Until ``n`` COMMIT events stamped ``stamp`` have been received."""
    while sum(abs(s - stamp) < 1e-6 for s, _ in commits) < n:
        await asyncio.sleep(0.001)


async def _inproc(settings, frame, trials: int, gap_s: float = 0.0) -> list[float]:
    bus = InprocBus()
    keys = Keys(settings.robot_id)
    nodes = [build_node(n, bus, settings) for n in ("geometry", "patches")]
    for node in nodes:
        await node.start()
    try:
        return await _measure(bus, keys, frame, trials, bus.drain, gap_s)
    finally:
        await bus.close()


async def _zenoh(
    settings,
    frame,
    trials: int,
    out: Path,
    mode: str = "peer",
    traced: list[tuple[float, float, float]] | None = None,
) -> list[float]:
    """Samples over Zenoh; with ``traced`` (a list) the services record their steps
    (``shared.trace``) into ``out/trace_<mode>/`` and ``traced`` gets the committing frames."""
    from navpatch.launcher import Launcher
    from navpatch.shared.zenoh_bus import ZenohBus

    logs = out / f"logs_{mode}"
    env = {} if traced is None else {trace.ENV: str(fresh_trace_dir(out / f"trace_{mode}"))}
    services = ("geometry", "patches")
    with Launcher(services=services, log_dir=logs, zenoh_mode=mode, extra_env=env) as up:
        await asyncio.to_thread(up.wait_ready, 60.0)
        bus = ZenohBus(up.client_settings())
        try:
            settle = lambda: asyncio.sleep(0.5)  # noqa: E731
            keys = Keys(settings.robot_id)
            return await _measure(bus, keys, frame, trials, settle, frames=traced)
        finally:
            await bus.close()


def machine() -> dict[str, Any]:
    pkgs = ("numpy", "scipy", "eclipse-zenoh", "opencv-python-headless", "msgpack", "pydantic")
    return {
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "packages": {p: version(p) for p in pkgs},
    }


def run_latency_bench(out: Path, trials: int = 200) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    settings = load_settings()
    frame = bench_frame()
    hops = hop_bench(samples=max(30, 2 * trials))  # the bare limit beside the bus, same run
    samples = {  # raw, kept in the JSON too: plots.latency_png draws them
        "inproc": asyncio.run(_inproc(settings, frame, trials)),
        # the same, idle before each sample as long as the Zenoh runs are: cold compute alone
        "inproc_after_gap": asyncio.run(_inproc(settings, frame, trials, SENSOR_GAP_S)),
        "zenoh": asyncio.run(_zenoh(settings, frame, trials, out, "peer")),
        "zenoh_via_router": asyncio.run(_zenoh(settings, frame, trials, out, "client")),
    }
    # where the time goes: the peer run again, its services recording their steps
    traced: list[tuple[float, float, float]] = []
    traced_ms = asyncio.run(_zenoh(settings, frame, trials, out, "peer", traced))
    keys = Keys(settings.robot_id)
    step_keys = {"detections": keys.detections, "observations": keys.observations,
                 "patch_events": keys.patch_events}  # fmt: skip
    steps = steps_ms(traced, load_traces(out / "trace_peer"), step_keys)
    steps["samples"] = stats_ms(traced_ms)  # every commit of the traced run, as ``zenoh``'s
    result = {
        "hop_ms": hops,
        "detection_to_commit_ms": {k: stats_ms(v) for k, v in samples.items()},
        "detection_to_commit_steps_ms": steps,
        "stage_ms": stage_compute(settings, frame),
        "fusion_ms": {
            **fusion_tick_bench(),  # the whole tick, as the service runs it
            "compose_only_400": fusion_time(400),  # one frozen compose call, for comparison
            "compose_only_2000": fusion_time(2000),
        },
        "frame": {
            "lidar_points": len(frame[1].points),
            "depth": list(frame[2].depth_m.shape),
            "instances": len(frame[3].detections),
        },
        "machine": machine(),
        SAMPLES_KEY: {k: [round(s, 4) for s in v] for k, v in samples.items()},
    }
    result["targets"] = verdict(result)
    (out / "latency.json").write_text(json.dumps(result, indent=2))
    (out / "config.json").write_text(effective_config(settings))
    optional(latency_png, out / "latency.json")  # latency.png; a line, not a figure, without view
    return result
