"""``navpatch bench grounding-fanout``: the RGB bytes each grounding worker receives over Zenoh.

Every grounding worker subscribes the whole RGB stream and drops the frames that are not its
turn (``GroundingNode._mine``, after Zenoh has delivered them). This benchmark counts what that
costs: for 1, 2, 3 workers, each a separate process running the real ``GroundingNode`` on a
``ZenohBus`` that counts every sample its subscribers are handed (the payload's length, before
any filter), while this process plays the camera: ``frames`` RGB frames of ``width`` x
``height`` at ``rate_hz`` on the RGB key, paced on the wall clock. The processes meet at a
router in this process (``MODES``): as peers (linked directly, shared memory on one host), as
clients (every sample through the router), as clients without shared memory (loopback TCP), or
split as deployed: the camera at a robot router, the workers at an edge router, the routers
linked through a relay that counts the bytes crossing (the robot's Wi-Fi in a deployment).

A worker's bytes per second are its received bytes over the stream's duration
(``frames / rate_hz``), so they do not depend on how long start and stop take; beside them the
physical stream (``width * height * 3 * rate_hz``), the encoded frame's size, the frames each
worker kept and processed (one ``Detections`` each, counted here), its CPU seconds per second,
this process's (the camera's and the routers') CPU seconds per second, and for ``edge-tcp``
the link's bytes per second each way. Writes ``DIR/fanout.json`` and the effective
configuration as ``DIR/config.json``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from navpatch.bench_relay import CountingRelay
from navpatch.launcher import LOOPBACK_ANY_PORT, free_port
from navpatch.settings import effective_config, load_settings
from navpatch.shared.codec import decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Detections, RgbImage
from navpatch.shared.schemas import Intrinsics, Transform
from navpatch.shared.zenoh_bus import ZenohBus, ZenohSettings

READY_TIMEOUT_S = 60.0  # a worker's start: interpreter, imports, session, seeing its peers
DRAIN_TIMEOUT_S = 5.0  # after the last frame, at most, until every frame's Detections came back


class CountingBus(ZenohBus):
    """A ``ZenohBus`` that counts, per key expression subscribed, the samples and payload bytes
    Zenoh hands its subscribers, before any ``accept`` filter or inbox."""

    def __init__(self, session: zenoh.Session):
        super().__init__(session=session)  # the caller closes the session
        self.samples: Counter[str] = Counter()
        self.bytes: Counter[str] = Counter()

    def _attach(self, sub) -> None:
        offer, key = sub.offer, sub.key

        def counted(item: tuple[str, bytes]) -> None:
            self.samples[key] += 1
            self.bytes[key] += len(item[1])
            offer(item)

        sub.offer = counted  # the base class hands samples to ``sub.offer``
        super()._attach(sub)


def bench_image(seq: int, width: int, height: int, rate_hz: float, rng) -> RgbImage:
    """Frame ``seq`` of the benchmark stream: random pixels (nothing compresses them)."""
    intr = Intrinsics(fx=500.0, fy=500.0, cx=width / 2, cy=height / 2, width=width, height=height)
    pixels = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    return RgbImage(
        stamp=seq / rate_hz,
        frame_id="camera",
        seq=seq,
        intrinsics=intr,
        extrinsic=Transform(),
        image=pixels,
    )


MODES = ("peer", "client", "client-tcp", "edge-tcp")
"""peer: linked directly after meeting at the router; client: every sample through the router;
client-tcp: the same with shared memory off, so that the bytes travel over loopback TCP (as
between the edge router's container and the workers' on a docker network); edge-tcp: the camera
a client of one router (the robot's), the workers of another (the edge machine's), the two
linked through a ``CountingRelay`` that counts the bytes on that link (the Wi-Fi)."""


def zenoh_config(mode: str, endpoint: str) -> zenoh.Config:
    """A process's session configuration in ``mode`` (``MODES``, or the router's: ``router``,
    ``router-tcp``)."""
    if mode.startswith("router"):
        settings = ZenohSettings(mode="router", connect=[], listen=[endpoint])
    elif mode == "peer":
        settings = ZenohSettings(mode="peer", connect=[endpoint], listen=[LOOPBACK_ANY_PORT])
    else:
        settings = ZenohSettings(mode="client", connect=[endpoint])
    cfg = settings.to_zenoh()
    if mode.endswith("-tcp"):
        cfg.insert_json5("transport/shared_memory/enabled", "false")
    return cfg


@contextlib.contextmanager
def _routers(mode: str):
    """The run's routers: one, where camera and workers meet, yielding (its endpoint twice,
    None); for ``edge-tcp`` the camera's and the workers' routers, linked through a relay,
    yielding (the camera's endpoint, the workers', the relay)."""
    tcp = "-tcp" if mode.endswith("-tcp") else ""
    robot = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(zenoh_config(f"router{tcp}", robot)):
        if mode != "edge-tcp":
            yield robot, robot, None
            return
        relay = CountingRelay(int(robot.rsplit(":", 1)[1]))
        edge = f"tcp/127.0.0.1:{free_port()}"
        cfg = zenoh_config("router-tcp", edge)
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{relay.port}"]))
        try:
            with zenoh.open(cfg):
                yield robot, edge, relay
        finally:
            relay.close()


async def _worker(worker: str, peers: int, mode: str, endpoint: str, result: Path) -> None:
    """The real grounding node on a counting bus: ready once it sees ``peers`` live workers,
    stopped by SIGTERM, then its counts written to ``result``."""
    from navpatch.nodes import build_node

    settings = load_settings()
    rgb_key = Keys(settings.robot_id).rgb
    stop = asyncio.Event()
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set)
    session = zenoh.open(zenoh_config(mode, endpoint))
    bus = CountingBus(session)
    try:
        node = build_node("grounding", bus, settings, worker=worker)
        task = asyncio.create_task(node.run())
        while len(node.ring.live) < peers:  # every worker's ring holds all of them
            await asyncio.sleep(0.02)
        cpu0, wall0 = time.process_time(), time.monotonic()
        print(json.dumps({"ready": worker}), flush=True)
        await stop.wait()
        cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
        node.stop()
        await task
        counts = {
            "worker": worker,
            "rgb_samples": bus.samples[rgb_key],
            "rgb_bytes": bus.bytes[rgb_key],
            "frames_kept": node.counters["processed"],  # no proposals: only RGB is processed
            "frames_for_peers": node.counters["frames_for_peers"],
            "cpu_s": cpu,
            "wall_s": wall,
        }
        result.write_text(json.dumps(counts))
    finally:
        await bus.close()
        session.close()


async def _wait_ready(procs: list[subprocess.Popen]) -> None:
    """Until every worker printed its ready line (each sees all its peers)."""

    def read(proc: subprocess.Popen) -> None:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"a worker exited before it was ready (status {proc.wait()})")

    await asyncio.wait_for(
        asyncio.gather(*(asyncio.to_thread(read, p) for p in procs)), READY_TIMEOUT_S
    )


async def _camera(
    session: zenoh.Session, keys: Keys, frames: int, rate_hz: float, size: tuple[int, int]
) -> dict[str, Any]:
    """Put ``frames`` frames on the RGB key at ``rate_hz``; wait for every frame's Detections
    (``detected``: fewer where Zenoh dropped a frame on the way to the worker that owns it)."""
    bus = ZenohBus(session=session)
    detected: set[int] = set()
    done = asyncio.Event()

    def on_detections(key: str, payload: bytes) -> None:
        detected.add(decode(payload, Detections).image_seq)
        if len(detected) >= frames:
            done.set()

    try:
        bus.subscribe(keys.detections, on_detections, capacity=10_000)
        pub = bus.publisher(keys.rgb)  # DROP, as a camera publishes
        rng = np.random.default_rng(0)
        await asyncio.sleep(0.5)  # the workers' subscriptions reach this session
        sizes, t0, cpu0 = set(), time.monotonic(), time.process_time()
        for seq in range(frames):
            payload = encode(bench_image(seq, *size, rate_hz, rng))
            sizes.add(len(payload))
            pub.put(payload)
            await asyncio.sleep(max(0.0, t0 + (seq + 1) / rate_hz - time.monotonic()))
        put_s, cpu_s = time.monotonic() - t0, time.process_time() - cpu0
        with contextlib.suppress(TimeoutError):  # a frame dropped on the way never comes back
            await asyncio.wait_for(done.wait(), DRAIN_TIMEOUT_S)
        await asyncio.sleep(0.3)  # the last frames for peers reach every worker
        return {
            "frame_bytes": max(sizes),
            "put_s": put_s,
            "detected": len(detected),
            # this process: the camera's encoding and puts, and the router's forwarding
            "camera_router_cpu_s_per_s": cpu_s / put_s,
        }
    finally:
        await bus.close()


def run_fanout(
    n_workers: int, mode: str, frames: int, rate_hz: float, size: tuple[int, int], tmp: Path
) -> dict[str, Any]:
    """One run: the routers here, ``n_workers`` worker processes, this process as the camera."""
    if mode not in MODES:
        raise ValueError(f"mode {mode!r}: choose from {', '.join(MODES)}")
    keys = Keys(load_settings().robot_id)
    procs: list[subprocess.Popen] = []
    results = [tmp / f"{mode}_{n_workers}_{w}.json" for w in range(n_workers)]
    with _routers(mode) as (camera_at, workers_at, relay):
        try:
            for w, result in enumerate(results):
                cmd = [sys.executable, "-m", "navpatch.bench_fanout", str(w), str(n_workers)]
                cmd += [mode, workers_at, str(result)]
                procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True))
            asyncio.run(_wait_ready(procs))
            link0 = relay.counts() if relay else (0, 0)
            with zenoh.open(zenoh_config(mode, camera_at)) as session:
                camera = asyncio.run(_camera(session, keys, frames, rate_hz, size))
            if relay:  # the relay's target is the robot's router: from it is towards the edge
                to_robot, to_edge = (b - a for a, b in zip(link0, relay.counts(), strict=True))
                camera["link_to_edge_bytes_per_s"] = to_edge * rate_hz / frames
                camera["link_to_robot_bytes_per_s"] = to_robot * rate_hz / frames
            for proc in procs:
                proc.send_signal(signal.SIGTERM)
            for proc in procs:
                proc.wait(timeout=30)
        finally:
            for proc in procs:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
    stream_s = frames / rate_hz
    workers = [json.loads(r.read_text()) for r in results]
    for w in workers:
        w["bytes_per_s"] = w["rgb_bytes"] / stream_s
        w["kept_bytes_per_s"] = w["frames_kept"] * camera["frame_bytes"] / stream_s
        w["cpu_s_per_s"] = w.pop("cpu_s") / w["wall_s"]
    return {"workers": n_workers, "mode": mode, "frames": frames, **camera, "per_worker": workers}


def run_fanout_bench(
    out: Path,
    *,
    workers: tuple[int, ...] = (1, 2, 3),
    modes: tuple[str, ...] = MODES,
    frames: int = 60,
    rate_hz: float = 6.0,
    width: int = 640,
    height: int = 480,
) -> dict[str, Any]:
    """Every (mode, worker count) run; writes ``fanout.json`` and ``config.json`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:  # the workers' own files, folded into the runs
        runs = [
            run_fanout(n, mode, frames, rate_hz, (width, height), Path(tmp))
            for mode in modes
            for n in workers
        ]
    result = {
        "stream": {"width": width, "height": height, "rate_hz": rate_hz, "frames": frames},
        "physical_bytes_per_s": width * height * 3 * rate_hz,
        "runs": runs,
    }
    (out / "fanout.json").write_text(json.dumps(result, indent=2))
    (out / "config.json").write_text(effective_config(load_settings()))
    return result


def summary(result: dict[str, Any]) -> list[str]:
    """One line per run: MB/s each worker received and kept, beside the physical stream."""
    lines = [f"physical stream: {result['physical_bytes_per_s'] / 1e6:.2f} MB/s"]
    for run in result["runs"]:
        per = ", ".join(
            f"{w['bytes_per_s'] / 1e6:.2f} ({w['kept_bytes_per_s'] / 1e6:.2f} kept)"
            for w in run["per_worker"]
        )
        lines.append(f"{run['mode']}, {run['workers']} worker(s): MB/s per worker {per}")
    return lines


if __name__ == "__main__":  # one worker: python -m navpatch.bench_fanout W PEERS MODE AT RESULT
    w, peers, mode, at, result = sys.argv[1:]
    asyncio.run(_worker(w, int(peers), mode, at, Path(result)))
