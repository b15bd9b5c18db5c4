"""``hop_ms``: one Zenoh hop between two processes, bare zenoh-python beside the project's bus.

What a hop of the pipeline costs beyond Zenoh itself is what this measures (issue 15): the same
run, the same payload sizes, two receivers, each a fresh interpreter (``python -m
navpatch.bench_hop --role ...``; never a fork of a process holding a session):

* ``bare``: a zenoh-python subscriber callback takes the payload's bytes; no codec, no loop.
* ``bus``: a ``Service`` shell as every stage node runs (uvloop, ``ZenohBus``, heartbeats), its
  input declared with ``Service.on``: the callback's hand-off into the event loop, the inbox,
  decoding and pydantic validation of a ``LidarScan``, the handler.

The sender (this process) puts bare bytes from a zenoh publisher and the message from a
``Service`` output (encode included), both with BLOCK congestion control, one payload in flight
at a time, the two receivers interleaved sample by sample so that the machine's load falls on
both alike. The sample is one-way: the send time travels in the payload (the first 8 bytes bare,
the message's ``stamp`` on the bus) and the receiver subtracts it from its own ``perf_counter``
(CLOCK_MONOTONIC, one clock for every process on Linux), then acks with the difference.
Every process of the run, the bare receiver included, applies the allocator policy of a service
process (``shared.memory.retain_freed_memory``, as ``runtime.main`` does), so that a 240 kB
payload's buffers are reused heap rather than fresh pages on either side.
Payloads: a ``LidarScan`` of 160 points (about 2 kB) and of 20,000 points (240 kB, the latency
benchmark's scan); the bare payload has exactly the encoded message's length. Samples are a few
milliseconds apart (``gap_s``, jittered), so each one finds its receiver idle, as a stage's input
does at sensor rates. ``navpatch bench latency`` writes the result as ``hop_ms``; alone,
``python -m navpatch.bench_hop --out DIR`` writes ``DIR/hop.json``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import random
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from navpatch.bench_fusion import stats_ms
from navpatch.launcher import free_port
from navpatch.lifecycle import bind_to_launcher, launcher_env
from navpatch.runtime import install_uvloop
from navpatch.shared.codec import encode
from navpatch.shared.keys import Keys
from navpatch.shared.memory import retain_freed_memory
from navpatch.shared.messages import LidarScan
from navpatch.shared.schemas import Transform
from navpatch.shared.service import Service
from navpatch.shared.zenoh_bus import ZenohBus, ZenohSettings

SIZES = {"2kB": 160, "240kB": 20_000}
"""Payload label -> LiDAR points of the message (12 bytes each, plus a 200-byte envelope)."""
ROLES = ("bare", "bus")
STAMP = struct.Struct("<d")
ACK = struct.Struct("<dd")
"""An ack: the sample's send time (which sample it answers) and its one-way latency, s."""


def _keys(prefix: str, role: str) -> tuple[str, str]:
    return f"{prefix}/{role}/data", f"{prefix}/{role}/ack"


def scan(points: int) -> LidarScan:
    """A ``LidarScan`` of ``points`` finite points (the payload of the bus samples)."""
    rng = np.random.default_rng(points)
    pts = rng.uniform(-20, 20, (points, 3)).astype(np.float32)
    return LidarScan(stamp=0.0, frame_id="lidar", extrinsic=Transform(), points=pts)


def _peer(endpoint: str) -> ZenohSettings:
    return ZenohSettings(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"])


# receivers ---------------------------------------------------------------------------------


def _until_stdin_closes() -> None:
    """Block until the sender closes our stdin (the end of the run, or the sender is gone)."""
    with contextlib.suppress(OSError):
        sys.stdin.buffer.read()


def _bare_receiver(endpoint: str, prefix: str) -> None:
    data, ack = _keys(prefix, "bare")
    with zenoh.open(_peer(endpoint).to_zenoh()) as session:
        pub = session.declare_publisher(ack, congestion_control=zenoh.CongestionControl.BLOCK)

        def on_sample(sample: zenoh.Sample) -> None:
            payload = sample.payload.to_bytes()
            now = time.perf_counter()
            sent = STAMP.unpack_from(payload)[0]
            pub.put(ACK.pack(sent, now - sent))

        session.declare_subscriber(data, on_sample)
        _until_stdin_closes()


class HopSink(Service):
    """A stage node whose one input is the hop's ``LidarScan``: it acks each sample's latency."""

    name = "hop_sink"

    def __init__(self, bus, keys: Keys, prefix: str):
        super().__init__(bus, keys)
        data, ack = _keys(prefix, "bus")
        self._ack = bus.publisher(ack, block_on_congestion=True)
        self.on(data, LidarScan, self.on_scan)

    def on_scan(self, msg: LidarScan) -> None:
        self._ack.put(ACK.pack(msg.stamp, time.perf_counter() - msg.stamp))


async def _bus_receiver(endpoint: str, prefix: str) -> None:
    bus = ZenohBus(_peer(endpoint))
    try:
        node = HopSink(bus, Keys("hop"), prefix)
        loop = asyncio.get_running_loop()

        def watch() -> None:
            _until_stdin_closes()
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(node.stop)

        threading.Thread(target=watch, name="stdin-watch", daemon=True).start()
        await node.run()
    finally:
        await bus.close()


# sender ------------------------------------------------------------------------------------


class _Acks:
    """Each receiver's ack of the sample in flight, handed from Zenoh's thread to a future in the
    loop; an ack of an earlier sample (one that timed out) is ignored."""

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop
        self.waiting: dict[str, tuple[float, asyncio.Future]] = {}

    def callback(self, role: str):
        def on_sample(sample: zenoh.Sample) -> None:
            sent, latency = ACK.unpack(sample.payload.to_bytes())
            with contextlib.suppress(RuntimeError):
                self.loop.call_soon_threadsafe(self._resolve, role, sent, latency)

        return on_sample

    def _resolve(self, role: str, sent: float, latency: float) -> None:
        expected, fut = self.waiting.get(role, (None, None))
        if fut is not None and sent == expected and not fut.done():
            del self.waiting[role]
            fut.set_result(latency)

    def expect(self, role: str, sent: float) -> asyncio.Future:
        """The future of the ack of the sample sent at ``sent`` (registered before the loop can
        run the ack's callback: this runs in the loop, right after the put)."""
        fut = self.loop.create_future()
        self.waiting[role] = (sent, fut)
        return fut


class _Source(Service):
    """The sending stage node: the bus samples go out through a ``Service`` output."""

    name = "hop_source"


def _spawn(role: str, endpoint: str, prefix: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "navpatch.bench_hop", "--role", role]
    cmd += ["--endpoint", endpoint, "--prefix", prefix]
    env = {**os.environ, **launcher_env()}
    return subprocess.Popen(cmd, stdin=subprocess.PIPE, env=env)


async def _hop(samples: int, warmup: int, gap_s: float) -> dict[str, Any]:
    allocator_policy = retain_freed_memory()  # the sender's side, as in a service process
    load_before = os.getloadavg()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"navpatch/bench/hop/{os.getpid()}"
    bus = ZenohBus(ZenohSettings(mode="peer", connect=[], listen=[endpoint]))
    children = [_spawn(role, endpoint, prefix) for role in ROLES]
    try:
        acks = _Acks(asyncio.get_running_loop())
        source = _Source(bus, Keys("hop"))
        block = zenoh.CongestionControl.BLOCK
        bare = bus.session.declare_publisher(_keys(prefix, "bare")[0], congestion_control=block)
        out = source.output(_keys(prefix, "bus")[0], block_on_congestion=True)
        ack_keys = {r: _keys(prefix, r)[1] for r in ROLES}
        subs = [bus.session.declare_subscriber(k, acks.callback(r)) for r, k in ack_keys.items()]
        msgs = {label: scan(n) for label, n in SIZES.items()}
        sizes = {label: len(encode(m)) for label, m in msgs.items()}

        def send(role: str, label: str) -> float:
            sent = time.perf_counter()
            if role == "bare":
                buf = bytearray(sizes[label])
                STAMP.pack_into(buf, 0, sent)
                bare.put(buf)
            else:
                msg = msgs[label]
                msg.stamp = sent  # the send time; encoding is part of the hop
                out.put(msg)
            return sent

        async def sample(role: str, label: str, timeout_s: float) -> float | None:
            fut = acks.expect(role, send(role, label))
            try:
                return await asyncio.wait_for(fut, timeout_s)
            except TimeoutError:
                return None

        for role in ROLES:  # until both receivers are up and subscribed
            deadline = time.monotonic() + 60.0
            while await sample(role, "2kB", 0.2) is None:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"hop benchmark: the {role} receiver never answered")
        ms: dict[str, dict[str, list[float]]] = {r: {s: [] for s in SIZES} for r in ROLES}
        lost = {r: {s: 0 for s in SIZES} for r in ROLES}
        rng = random.Random(0)
        for i in range(warmup + samples):
            for label in SIZES:
                for role in ROLES if i % 2 else ROLES[::-1]:
                    value = await sample(role, label, 5.0)
                    if i >= warmup:
                        if value is None:
                            lost[role][label] += 1
                        else:
                            ms[role][label].append(value * 1e3)
                    await asyncio.sleep(gap_s * rng.uniform(0.5, 1.5))
        for sub in subs:
            sub.undeclare()
    finally:
        for child in children:
            with contextlib.suppress(OSError):
                child.stdin.close()
        for child in children:
            try:
                child.wait(10)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
        await bus.close()
    result: dict[str, Any] = {r: {s: stats_ms(ms[r][s]) for s in SIZES} for r in ROLES}
    result["bus_over_bare"] = {
        s: result["bus"][s]["median"] / result["bare"][s]["median"] for s in SIZES
    }
    result["bytes"] = sizes
    result["lost"] = lost
    result["loadavg_1min"] = {"before": load_before[0], "after": os.getloadavg()[0]}
    result["allocator_policy"] = allocator_policy
    return result


def hop_bench(samples: int = 300, warmup: int = 30, gap_s: float = 0.004) -> dict[str, Any]:
    """``hop_ms``: ``{bare,bus}.{2kB,240kB}.{median,p99,n}`` in ms, ``bus_over_bare`` (ratio of
    medians), the payloads' ``bytes``, the samples ``lost`` (no ack within 5 s), the machine's
    1-minute load average before and after (the figures are only as quiet as the machine) and
    whether the allocator policy took (``allocator_policy``)."""
    return asyncio.run(_hop(samples, warmup, gap_s))


def main(argv: list[str] | None = None) -> None:
    """A receiver (``--role``), or the whole benchmark alone (``--out DIR`` gets hop.json)."""
    parser = argparse.ArgumentParser(prog="python -m navpatch.bench_hop")
    parser.add_argument("--role", choices=ROLES)
    parser.add_argument("--endpoint")
    parser.add_argument("--prefix")
    parser.add_argument("--samples", type=int, default=300, help="samples per role and size")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    if args.role is not None:
        retain_freed_memory()
    if args.role == "bare":
        bind_to_launcher()
        _bare_receiver(args.endpoint, args.prefix)
    elif args.role == "bus":
        bind_to_launcher()
        install_uvloop()
        asyncio.run(_bus_receiver(args.endpoint, args.prefix))
    else:
        result = {"hop_ms": hop_bench(args.samples)}
        text = json.dumps(result, indent=2)
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "hop.json").write_text(text)
        print(text)


if __name__ == "__main__":
    main()
