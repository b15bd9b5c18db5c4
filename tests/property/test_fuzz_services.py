"""Fuzzing every service: hostile and broken payloads of every schema on every input key.

Each service runs as its node on the in-process bus (the same shell, decode gate and core as its
process). It first gets the good messages of the synthetic scenario's first frames; then
hypothesis sends a few thousand payloads drawn from those messages (``fuzzing.hostile``: random
bytes, truncation, flipped bytes, any field replaced, deleted or added, another schema's body,
wrong schema names and versions). After every case: no handler error, nothing stalled (the bus
drains), and every payload was either processed or rejected and counted. After all of them the
good messages of the following frames are all processed, none rejected.

``NAVPATCH_FUZZ_EXAMPLES=N`` overrides the number of cases per service; set
``NAVPATCH_FUZZ_REPORT=DIR`` to write each service's counters to ``DIR/<service>.json``
(the README's table comes from there).
"""

import asyncio
import json
import os
from pathlib import Path

import msgpack
import pytest
from fuzzing import hostile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from navpatch.lockstep import Driver
from navpatch.nodes import SERVICES, build_node
from navpatch.shared.bus import InprocBus
from navpatch.shared.keys import Keys

K = Keys("robot0")
WARM_FRAMES, FRAMES = 30, 45
EXAMPLES = {  # sized to keep each service under about a minute on two busy cores
    "vlm": 1500,
    "grounding": 1500,
    "geometry": 1200,
    "patches": 1500,
    "fusion": 1500,
    "bridge": 1500,
}


@pytest.fixture(scope="module")
def stream(synthetic):
    """Every payload the in-process pipeline published on the first frames, in arrival order,
    with the stamp of the frame it belongs to."""
    _, cfg, _, frames = synthetic

    async def go():
        bus = InprocBus()
        out: list[tuple[float, str, bytes]] = []
        clock = [0.0]
        bus.subscribe("navpatch/**", lambda k, p: out.append((clock[0], k, p)), capacity=10**6)
        nodes = [build_node(n, bus, cfg) for n in SERVICES]
        for node in nodes:
            await node.start()
        driver = Driver(bus, K, cfg)
        for frame in frames[:FRAMES]:
            clock[0] = frame.stamp
            await driver.run([frame])
        for node in nodes:
            await node.on_stop()
        await bus.close()
        return out, frames[WARM_FRAMES].stamp

    return asyncio.run(go())


class Harness:
    """One node on its own in-process bus, driven from a private event loop."""

    def __init__(self, name, cfg):
        self.loop = asyncio.new_event_loop()
        self.bus = InprocBus()
        self.node = build_node(name, self.bus, cfg)
        self.inputs = {key: schema for key, schema, *_ in self.node._inputs}
        self.run(self.node.start())

    def run(self, coro):
        return self.loop.run_until_complete(coro)

    def put(self, key: str, payload: bytes) -> None:
        async def go():
            self.bus.publisher(key).put(payload)
            await self.bus.drain(timeout_s=10.0)  # a stall fails here

        self.run(go())

    def close(self) -> None:
        self.run(self.node.on_stop())
        self.run(self.bus.close())
        self.loop.close()

    @property
    def counters(self):
        return self.node.counters


@pytest.mark.parametrize("name", SERVICES)
def test_fuzz(name, stream, synthetic):
    _, cfg, _, _ = synthetic
    messages, split = stream
    h = Harness(name, cfg)
    try:
        good = [(t, k, p) for t, k, p in messages if k in h.inputs]
        warm = [(k, p) for t, k, p in good if t < split]
        after = [(k, p) for t, k, p in good if t >= split]
        for key, payload in warm:
            h.put(key, payload)
        assert h.counters["rejected"] == 0 and h.counters["errors"] == 0
        base = {k: [p for kk, p in warm if kk == k][-6:] for k in h.inputs}
        first_of = {}
        for _, _key, p in messages:
            first_of.setdefault(msgpack.unpackb(p, raw=False)["schema"], p)
        strategies = {
            (k, i): hostile(p, [o for o in first_of.values() if o is not p])
            for k, ps in base.items()
            for i, p in enumerate(ps)
        }
        keys = sorted(k for k in h.inputs if base[k])
        sent = [0]

        @settings(
            max_examples=int(os.environ.get("NAVPATCH_FUZZ_EXAMPLES", EXAMPLES[name])),
            deadline=None,
            database=None,
            suppress_health_check=list(HealthCheck),
        )
        @given(data=st.data())
        def fuzz(data):
            for _ in range(data.draw(st.integers(1, 3))):
                key = data.draw(st.sampled_from(keys))
                i = data.draw(st.integers(0, len(base[key]) - 1))
                h.put(key, data.draw(strategies[(key, i)]))
                sent[0] += 1
            c = h.counters
            assert c["errors"] == 0, dict(c)
            assert c["received"] == c["processed"] + c["rejected"], dict(c)

        fuzz()
        before = dict(h.counters)
        for key, payload in after:
            h.put(key, payload)
        c = h.counters
        refused = {k: v - before.get(k, 0) for k, v in c.items() if v != before.get(k, 0)}
        assert c["rejected"] == before.get("rejected", 0), sorted(refused.items())  # none refused
        assert c["processed"] - before["processed"] == len(after)
        assert c["errors"] == 0
        report(name, sent[0], before, dict(c))
    finally:
        h.close()


def report(name: str, sent: int, fuzzed: dict, final: dict) -> None:
    out = os.environ.get("NAVPATCH_FUZZ_REPORT")
    if not out:
        return
    path = Path(out) / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"service": name, "hostile_sent": sent, "after_fuzz": fuzzed,
                                "final": final}, indent=1, sort_keys=True))  # fmt: skip
