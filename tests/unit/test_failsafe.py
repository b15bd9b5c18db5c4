"""Fail-safe pieces without processes: the peer rule (tokens + heartbeats on a wall clock),
fusion's schedule when the patch link goes down and up, the fusion node's watch on a live bus,
and the patch service's snapshot (save, reload, refuse)."""

import asyncio
import json

import numpy as np
import pytest
from testkit import patch_set

from navpatch.services.fusion.config import FusionConfig
from navpatch.services.fusion.core import FusionCore
from navpatch.services.fusion.node import FusionNode
from navpatch.services.fusion.schedule import FusionSchedule
from navpatch.services.fusion.static_map import StaticMap
from navpatch.services.patches.config import PatchConfig
from navpatch.services.patches.core import PatchCore
from navpatch.services.patches.node import PatchNode
from navpatch.services.patches.persist import load_snapshot, save_snapshot
from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import decode, encode
from navpatch.shared.grid import GridSpec
from navpatch.shared.keys import Keys
from navpatch.shared.liveness import PeerTracker
from navpatch.shared.messages import Costmap, PatchSet, Pose
from navpatch.shared.schemas import Transform

GRID = GridSpec("map", 0.05, 0.0, 0.0, 40, 40)
K = Keys("robot0")


def schedule(**cfg) -> FusionSchedule:
    core = FusionCore(FusionConfig(**cfg), StaticMap(GRID, np.zeros(GRID.shape, np.uint8)))
    return FusionSchedule(core, lambda t: np.eye(4))


# the peer rule ------------------------------------------------------------------------------


def test_peer_alive_needs_a_token_and_a_recent_sign():
    t = PeerTracker(timeout_s=2.0)
    t.beat("0", now=0.0)
    assert t.alive(0.0) == frozenset()  # a heartbeat without a token counts for nothing
    t.token("0", True, now=1.0)
    assert t.alive(2.9) == {"0"}  # the token's appearance is a sign of life
    t.beat("0", now=2.5)
    assert t.alive(4.5) == {"0"} and t.alive(4.6) == frozenset()  # stalled: beats stopped
    t.touch_all(now=5.0)  # a patch set names no worker: it refreshes every token holder
    assert t.alive(6.9) == {"0"}
    t.token("0", False, now=7.0)  # SIGKILL: the token goes at once
    assert t.alive(7.0) == frozenset()


# fusion's schedule --------------------------------------------------------------------------


def test_link_loss_drops_remove_at_once_and_keeps_add_until_it_expires():
    s = schedule(inflation_radius_m=0.0)
    s.add_patch_set(patch_set(1.0, "ADD", "REMOVE", expires_in=2.0))
    assert s.add_sensor_time(1.3) == []  # the patch clock leads while the link is up
    maps = s.set_patch_link(False)  # the node saw the token go
    # ticks follow the sensor clock at once (1.2), and they carry no REMOVE
    assert [round(m.stamp, 6) for m in maps] == [1.2]
    assert maps[-1].data[10, 10] == 254 and maps[-1].n_patches == 1  # the ADD; REMOVE gone
    later = s.add_sensor_time(3.1)  # the ADD expires at 3.0
    assert later[-1].stamp == pytest.approx(3.0) and s.core.n_patches == 0
    assert s.counters["patch_link_lost"] == 1


def test_link_back_restores_remove_once_the_patch_clock_leads_again():
    s = schedule(inflation_radius_m=0.0)
    s.add_patch_set(patch_set(1.0, "REMOVE"))
    s.add_sensor_time(1.5)
    s.set_patch_link(False)
    assert s.core.n_patches == 0
    assert s.set_patch_link(True) == []  # no tick is due on the patch clock yet
    maps = s.add_patch_set(patch_set(1.65, "REMOVE"))
    assert [round(m.stamp, 6) for m in maps] == [1.6]
    assert s.core.n_patches == 1 and maps[-1].n_patches == 1


# the fusion node on a live bus --------------------------------------------------------------


class LiveInprocBus(InprocBus):
    """The in-process bus, but with the wall-clock watchdogs of a live (Zenoh) bus armed."""

    realtime = True


def pose(stamp) -> Pose:
    return Pose(stamp=stamp, frame_id="map", pose=Transform())


def test_fusion_node_drops_remove_when_the_patch_token_goes():
    async def go():
        bus = LiveInprocBus()
        maps = []
        bus.subscribe(K.costmap, lambda k, p: maps.append(decode(p, Costmap)), capacity=1000)
        config = FusionConfig(inflation_radius_m=0.0)
        node = FusionNode(bus, K, config)
        node.schedule.core = FusionCore(config, StaticMap(GRID, np.zeros(GRID.shape, np.uint8)))
        await node.start()
        bus.declare_token(K.liveliness("patches", "0"))
        await bus.drain()
        put = bus.publisher(K.patch_set).put
        put(encode(patch_set(1.0, "REMOVE")))
        bus.publisher(K.pose).put(encode(pose(1.3)))
        await bus.drain()
        before = len(maps)
        bus.undeclare_token(K.liveliness("patches", "0"))  # SIGKILL of the patch service
        await bus.drain()
        after = maps[before:]
        await node.on_stop()
        await bus.close()
        return maps[:before], after, node

    before, after, node = asyncio.run(go())
    assert before and before[-1].n_patches == 1
    assert [round(m.stamp, 6) for m in after] == [1.2] and after[0].n_patches == 0
    assert node.schedule.counters["patch_link_lost"] == 1


def test_fusion_node_on_the_lockstep_bus_has_no_wall_clock_watch():
    bus = InprocBus()
    assert FusionNode(bus, K, FusionConfig()).patch_watch is None
    assert FusionNode(LiveInprocBus(), K, FusionConfig()).patch_watch is not None
    off = FusionConfig(patch_heartbeat_timeout_s=None)
    assert FusionNode(LiveInprocBus(), K, off).patch_watch is None


# the patch snapshot -------------------------------------------------------------------------


def busy_core(captured, config) -> PatchCore:
    from navpatch.shared.messages import ObservationSet

    core = PatchCore(config)
    for payload in captured[K.observations][:60]:
        core.update(decode(payload, ObservationSet))
    assert core.active_patches(), "the first 60 frames commit patches"
    return core


def test_snapshot_round_trip_restores_everything(captured, tmp_path):
    path = tmp_path / "state" / "patches.json"
    config = PatchConfig(snapshot_path=str(path))
    core = busy_core(captured, config)
    save_snapshot(core, path)
    back = load_snapshot(path, config)
    assert back is not None
    assert back.snapshot() == core.snapshot()
    assert encode(back.patch_set(9.0)) == encode(core.patch_set(9.0))
    # the snapshot path itself may move: it is not part of how the state is read
    assert load_snapshot(path, PatchConfig(snapshot_path="/elsewhere.json")) is not None


def test_unusable_snapshots_are_set_aside(captured, tmp_path):
    path = tmp_path / "patches.json"
    save_snapshot(busy_core(captured, PatchConfig()), path)
    assert load_snapshot(path, PatchConfig(lifetime_s=5.0)) is None  # another configuration
    assert not path.exists() and (tmp_path / "patches.json.rejected").exists()
    path.write_text("{not json")
    assert load_snapshot(path, PatchConfig()) is None
    assert load_snapshot(tmp_path / "missing.json", PatchConfig()) is None


def test_patch_node_restarts_from_its_snapshot_and_republishes(captured, tmp_path):
    path = tmp_path / "patches.json"
    config = PatchConfig(snapshot_path=str(path))

    async def run(payloads):
        bus = InprocBus()
        sets = []
        bus.subscribe(K.patch_set, lambda k, p: sets.append(decode(p, PatchSet)), capacity=1000)
        node = PatchNode(bus, K, config)
        await node.start()
        for p in payloads:
            bus.publisher(K.observations).put(p)
            await bus.drain()
        await bus.drain()
        await bus.close()
        return node, sets

    _, sets = asyncio.run(run(captured[K.observations][:60]))
    saved = json.loads(path.read_text())
    assert saved["tracks"] and saved["newest_update"] == sets[-1].stamp
    second, republished = asyncio.run(run([]))
    assert second.restored and second.last_stamp == sets[-1].stamp
    again = republished[0]
    assert again.seq == sets[-1].seq + 1 and again.stamp == sets[-1].stamp
    assert encode(again.model_copy(update={"seq": 0, "image_seq": 0})) == encode(
        sets[-1].model_copy(update={"seq": 0, "image_seq": 0})
    )


# VLM or grounding gone ----------------------------------------------------------------------


def run_muted(settings, frames, muted: str, from_stamp: float):
    """The in-process pipeline, with service ``muted`` deaf from ``from_stamp`` on (as if dead:
    its subscriptions take nothing more)."""
    from navpatch.lockstep import Driver
    from navpatch.nodes import SERVICES, build_node

    async def go():
        bus = InprocBus()
        subs = {}
        nodes = []
        for name in SERVICES:
            n0 = len(bus.subscriptions)
            nodes.append(build_node(name, bus, settings))
            await nodes[-1].start()
            subs[name] = bus.subscriptions[n0:]
        driver = Driver(bus, K, settings)
        early = [f for f in frames if f.stamp < from_stamp]
        await driver.run(early)
        for sub in subs[muted]:
            sub.accept = lambda key, payload: False
        if muted == "vlm":
            driver.expected_proposals = -(10**6)  # a deaf VLM answers no more: wait for none
        rec = await driver.run([f for f in frames if f.stamp >= from_stamp])
        for node in nodes:
            await node.on_stop()
        await bus.close()
        return rec

    return asyncio.run(go())


def test_without_grounding_nothing_new_commits_and_patches_age_out(synthetic):
    _, settings, _, frames = synthetic
    gone = 8.0
    rec = run_muted(settings, frames, "grounding", gone)
    late = [e for e in rec.events if e.stamp >= gone]
    assert late and all(e.kind.value == "REVOKE" for e in late)  # no COMMIT, no REPLACE
    for e in late:  # each at the end of its lifetime (SPEC: 20 s after its last valid update)
        assert e.reason == "lifetime_expired"
        assert e.patch.updated_at < gone + 0.5
        assert e.stamp - e.patch.updated_at == pytest.approx(20.0, abs=0.2)
    assert rec.final_patch_set.patches == []


def test_without_the_vlm_the_last_proposals_age_out_then_nothing_commits(synthetic):
    _, settings, _, frames = synthetic
    short = settings.model_copy(
        update={"grounding": settings.grounding.model_copy(update={"proposal_max_age_s": 6.0})}
    )
    gone = 4.0  # the VLM's first answer (asked at 0 s, valid from 1.8 s) is its last
    rec = run_muted(short, frames, "vlm", gone)
    assert [p.stamp for p in rec.proposals] == [0.0]
    aged_out = rec.proposals[-1].valid_from + 6.0  # grounding stops using it here
    assert [e for e in rec.events if e.kind.value == "COMMIT"]  # it did commit while in force
    late = [e for e in rec.events if e.stamp > aged_out + 0.2]
    assert late and all(e.kind.value == "REVOKE" for e in late)
