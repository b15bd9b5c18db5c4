"""The services as separate processes over Zenoh: garbage on every input key is rejected and
counted (as their heartbeats report), nobody crashes, and good frames still flow end to end."""

import asyncio

import pytest
from badinput import garbage
from testkit import matched

from navpatch.launcher import Launcher
from navpatch.lockstep import Driver
from navpatch.shared.codec import decode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Heartbeat
from navpatch.shared.zenoh_bus import ZenohBus

pytestmark = pytest.mark.integration
K = Keys("robot0")
INPUTS = {
    "vlm": [K.rgb, K.pose],
    "grounding": [K.rgb, K.proposals],
    "geometry": [K.lidar, K.depth, K.pose, K.detections],
    "patches": [K.observations, K.pose],
    "fusion": [K.patch_set, K.lidar, K.pose],
    "bridge": [K.costmap],
}


def test_garbage_then_good_frames_over_zenoh(synthetic):
    _, settings, config_path, frames = synthetic
    env = {"NAVPATCH_SERVICE__HEARTBEAT_PERIOD_S": "0.2"}

    async def go(up: Launcher):
        bus = ZenohBus(up.client_settings())
        beats: dict[str, Heartbeat] = {}
        bus.subscribe(
            K.all_heartbeats,
            lambda k, p: beats.__setitem__(decode(p, Heartbeat).service, decode(p, Heartbeat)),
            capacity=10_000,
        )
        keys = sorted({k for ks in INPUTS.values() for k in ks})
        pubs = {key: bus.publisher(key, block_on_congestion=True) for key in keys}
        await matched(bus.session, keys)  # every service's subscriptions reached us
        for pub in pubs.values():
            for payload in garbage(seed=3, n=5):
                pub.put(payload)
                await asyncio.sleep(0.01)  # latest-only inputs would drop a burst
        rec = await Driver(bus, K, settings).run(frames[:40])
        await asyncio.sleep(0.6)  # three more heartbeats
        await bus.close()
        return rec, beats

    with Launcher(config_path=str(config_path), extra_env=env) as up:
        up.wait_ready(60)
        rec, beats = asyncio.run(go(up))
        assert up.check() == []  # no service died
    n_garbage = len(garbage(seed=3, n=5))
    for service, inputs in INPUTS.items():
        c = beats[service].counters
        # a loaded machine may also make a good scan arrive after fusion's fail-safe ticked past
        # it (patches silent for 2 s of sensor time): a legitimate rejection, but not garbage
        garbage_rejected = c["rejected"] - c.get("rejected.stamp_out_of_order", 0)
        assert garbage_rejected == n_garbage * len(inputs), (service, c)
        assert c.get("errors", 0) == 0, (service, c)
        assert c["processed"] > 0, (service, c)
    assert len([ps for ps in rec.patch_sets if ps.image_seq >= 0]) == 40
    assert rec.costmaps and rec.occupancy
