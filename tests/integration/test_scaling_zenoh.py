"""Three grounding workers over Zenoh share the frames round robin, each frame exactly once; one
is killed (SIGKILL) and the two left take over its share at once: the synthetic scenario goes on
in lockstep, every frame still comes out of the pipeline."""

import asyncio

import pytest

from navpatch.launcher import Launcher
from navpatch.lockstep import Driver
from navpatch.shared.codec import decode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Heartbeat
from navpatch.shared.zenoh_bus import ZenohBus

pytestmark = pytest.mark.integration
K = Keys("robot0")
N = 30  # frames before and after the kill


def test_three_workers_split_the_frames_and_survive_a_kill(synthetic):
    _, cfg, config_path, frames = synthetic
    env = {"NAVPATCH_SERVICE__HEARTBEAT_PERIOD_S": "0.2"}

    async def go(up: Launcher):
        bus = ZenohBus(up.client_settings())
        beats: dict[str, Heartbeat] = {}

        def on_beat(key, payload):
            hb = decode(payload, Heartbeat)
            if hb.service == "grounding":
                beats[hb.worker] = hb

        bus.subscribe(K.heartbeat("grounding", "*"), on_beat, capacity=10_000)
        try:
            driver = Driver(bus, K, cfg)
            await asyncio.sleep(0.5)  # every worker sees its two peers
            await driver.run(frames[:N], timeout_s=30.0)
            await asyncio.sleep(0.5)
            first = {w: frames_done(hb, driver) for w, hb in beats.items()}
            await asyncio.to_thread(up.kill, "grounding.1")
            await asyncio.sleep(0.5)  # the survivors see the token go
            rec = await driver.run(frames[N : 2 * N], timeout_s=30.0)
            await asyncio.sleep(0.5)
            second = {w: frames_done(beats[w], driver) - first[w] for w in ("0", "2")}
            return rec, first, second
        finally:
            await bus.close()

    with Launcher(config_path=str(config_path), extra_env=env, workers={"grounding": 3}) as up:
        up.wait_ready(90)
        rec, first, second = asyncio.run(go(up))
        assert up.check() == []  # the intended kill is not a death to report
    assert first == {"0": N // 3, "1": N // 3, "2": N // 3}  # round robin, each frame once
    assert second == {"0": N // 2, "2": N // 2}  # the two left split the rest
    assert rec.counts[K.detections] == 2 * N  # one Detections per frame, none lost or doubled
    assert {f.rgb.seq for f in frames[: 2 * N]} <= {ps.image_seq for ps in rec.patch_sets}


def frames_done(hb: Heartbeat, driver: Driver) -> int:
    """RGB frames a worker processed: all it processed less the proposal sets (every worker
    takes every one)."""
    return hb.counters["processed"] - len(driver.recorder.rec.proposals)
