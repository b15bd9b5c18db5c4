"""Fuzzing the services as processes over Zenoh (the smaller run; the thousands of cases per
service run in-process in ``tests/property/test_fuzz_services.py``).

The synthetic scenario's first frames go through all six processes; then hostile payloads
(``fuzzing.hostile``, drawn from the messages of those frames) land on every input key of every
service; then the next frames run in lockstep. No process dies, no handler fails, every service
counts rejections, and every one of the following frames comes out the far end.
"""

import asyncio
import time

import msgpack
import pytest
from fuzzing import hostile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from testkit import matched

from navpatch.launcher import Launcher
from navpatch.lockstep import Driver
from navpatch.shared.codec import decode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Heartbeat
from navpatch.shared.zenoh_bus import ZenohBus

pytestmark = pytest.mark.integration
K = Keys("robot0")
WARM, AFTER, CASES = 20, 20, 400
INPUTS = {
    K.rgb: ("vlm", "grounding"),
    K.proposals: ("grounding",),
    K.lidar: ("geometry", "fusion"),
    K.depth: ("geometry",),
    K.pose: ("geometry", "patches", "fusion"),
    K.detections: ("geometry",),
    K.observations: ("patches",),
    K.patch_set: ("fusion",),
    K.costmap: ("bridge",),
}


def test_hostile_payloads_over_zenoh(synthetic, captured):
    _, cfg, config_path, frames = synthetic
    horizon = frames[WARM - 1].stamp
    base = {
        k: [p for p in captured[k] if msgpack.unpackb(p)["body"]["stamp"] <= horizon][-4:]
        for k in INPUTS
    }
    others = [ps[0] for ps in base.values()]
    strategies = {(k, i): hostile(p, others) for k, ps in base.items() for i, p in enumerate(ps)}
    env = {"NAVPATCH_SERVICE__HEARTBEAT_PERIOD_S": "0.2"}

    async def go(up: Launcher):
        bus = ZenohBus(up.client_settings())
        beats: dict[str, Heartbeat] = {}
        bus.subscribe(K.all_heartbeats, lambda k, p: on_beat(beats, p), capacity=10_000)
        try:
            driver = Driver(bus, K, cfg)
            await matched(bus.session, [K.pose, K.lidar, K.depth, K.rgb])
            await driver.run(frames[:WARM], timeout_s=30.0)
            pubs = {k: bus.session.declare_publisher(k) for k in INPUTS}

            @settings(max_examples=CASES, deadline=None, database=None, derandomize=True,
                      suppress_health_check=list(HealthCheck))  # fmt: skip
            @given(data=st.data())
            def send(data):
                key = data.draw(st.sampled_from(sorted(INPUTS)))
                i = data.draw(st.integers(0, len(base[key]) - 1))
                pubs[key].put(data.draw(strategies[(key, i)]))
                time.sleep(0.004)  # latest-only inputs would drop a burst (and count it)

            await asyncio.to_thread(send)
            await asyncio.sleep(1.0)
            rec = await driver.run(frames[WARM : WARM + AFTER], timeout_s=30.0)
            await asyncio.sleep(0.6)  # the heartbeats after the last frame
            for pub in pubs.values():
                pub.undeclare()
            return rec, dict(beats)
        finally:
            await bus.close()

    with Launcher(config_path=str(config_path), extra_env=env) as up:
        up.wait_ready(60)
        rec, final = asyncio.run(go(up))
        assert up.check() == []  # no process died
    for service in {s for ss in INPUTS.values() for s in ss}:
        c = final[service].counters
        assert c.get("errors", 0) == 0, (service, c)
        assert c["rejected"] > 0, (service, c)
    frame_sets = {ps.image_seq for ps in rec.patch_sets}
    assert {f.rgb.seq for f in frames[WARM : WARM + AFTER]} <= frame_sets


def on_beat(beats: dict, payload: bytes) -> None:
    hb = decode(payload, Heartbeat)
    beats[hb.service] = hb
