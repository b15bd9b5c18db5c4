"""Every service fed garbage and broken messages: each is rejected with its reason and counted,
the service keeps running, and the good messages that follow are still processed.

The nodes run on the in-process bus here (exact, fast); ``tests/integration`` repeats the
essentials against the real processes over Zenoh.
"""

import asyncio
import math

import numpy as np
from badinput import corrupt, garbage, nd, with_version, wrong_schema

from navpatch.nodes import build_node
from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Costmap, Detections, ObservationSet, PatchSet, ProposalSet

K = Keys("robot0")


class Harness:
    """One service node on an in-process bus, with every output captured."""

    def __init__(self, name, settings):
        self.bus = InprocBus()
        self.node = build_node(name, self.bus, settings)
        self.out: dict[str, list[bytes]] = {}
        self.sent_bad = 0

    async def __aenter__(self):
        self.bus.subscribe("navpatch/**", self._tap, capacity=1_000_000)
        await self.node.start()
        return self

    async def __aexit__(self, *exc):
        await self.node.on_stop()
        await self.bus.close()

    def _tap(self, key, payload):
        self.out.setdefault(key, []).append(payload)

    async def bad(self, key, *payloads):
        """Payloads that must each be rejected."""
        self.sent_bad += len(payloads)
        await self.put(key, *payloads)

    async def put(self, key, *payloads):
        pub = self.bus.publisher(key)
        for p in payloads:  # one at a time: latest-only inputs would drop a burst
            pub.put(p if isinstance(p, bytes) else encode(p))
            await self.bus.drain()

    @property
    def rejected(self) -> dict[str, int]:
        c = self.node.counters
        return {k.split(".", 1)[1]: v for k, v in c.items() if k.startswith("rejected.")}


def generic_bad(good) -> list[bytes]:
    return [
        *garbage(),
        with_version(good, 99),
        corrupt(good, "stamp", math.inf),
        corrupt(good, "stamp", -1.0),
        corrupt(good, "frame_id", ""),
    ]


def assert_generic(h, n_garbage=36):
    """Every bad payload rejected once, by the reason its kind of damage calls for."""
    r = h.rejected
    assert r["wrong_version"] == 1
    # random bytes are mostly not msgpack; a few decode to a bare value or a foreign map
    assert r["not_msgpack"] + r.get("no_envelope", 0) + r.get("wrong_schema", 0) >= n_garbage
    assert r["invalid"] >= 3  # inf stamp, negative stamp, empty frame id
    assert h.node.counters["errors"] == 0
    assert h.node.counters["rejected"] == h.sent_bad


def test_vlm(synthetic):
    _, settings, _, frames = synthetic

    async def go():
        async with Harness("vlm", settings) as h:
            rgb = frames[6].rgb
            await h.bad(K.rgb, *generic_bad(rgb), wrong_schema(rgb, frames[6].pose))
            await h.bad(K.rgb, corrupt(rgb, "intrinsics.width", 100))  # image size mismatch
            await h.put(K.rgb, rgb)
            await h.bad(K.rgb, frames[0].rgb)  # back in time
            await h.put(K.rgb, frames[36].rgb)  # 5 s after the first request: asks again
            assert_generic(h)
            assert h.rejected["invalid"] == 5 and h.rejected["stamp_out_of_order"] == 1
            sets = [decode(p, ProposalSet) for p in h.out[K.proposals]]
            assert [s.stamp for s in sets] == [rgb.stamp, frames[36].stamp]
            assert h.node.counters["processed"] == 2

    asyncio.run(go())


def test_grounding(synthetic, captured):
    _, settings, _, frames = synthetic
    good_set = decode(captured[K.proposals][0], ProposalSet)

    async def go():
        async with Harness("grounding", settings) as h:
            await h.bad(K.proposals, *generic_bad(good_set))
            await h.bad(
                K.proposals,
                corrupt(good_set, "proposals.0.confidence", 1.5),
                corrupt(good_set, "proposals.0.action", "DELETE"),
                corrupt(good_set, "proposals.0.mode", None),
            )  # the cone is EXTEND
            await h.put(K.proposals, good_set)
            await h.bad(K.proposals, good_set)  # a duplicate set
            await h.bad(K.rgb, garbage(1, 3)[0])
            await h.put(K.rgb, frames[20].rgb)
            await h.bad(K.rgb, frames[19].rgb)
            assert_generic(h)
            assert h.rejected["duplicate_proposal_set"] == 1
            assert h.rejected["stamp_out_of_order"] == 1
            (det,) = [decode(p, Detections) for p in h.out[K.detections]]
            assert det.image_seq == 20 and len(det.detections) >= 3

    asyncio.run(go())


def test_geometry(synthetic, captured):
    _, settings, _, frames = synthetic
    dets = [decode(p, Detections) for p in captured[K.detections]]
    det = next(d for d in dets if len(d.detections) >= 3 and d.image_seq >= 30)
    f = frames[det.image_seq]
    nan_pts = f.lidar.points.copy()
    nan_pts[0, 0] = np.nan
    inf_pts = f.lidar.points.copy()
    inf_pts[5, 2] = np.inf
    empty = det.model_copy(deep=True)
    empty.detections[0].mask.bits = np.zeros_like(empty.detections[0].mask.bits)

    async def go():
        async with Harness("geometry", settings) as h:
            await h.bad(
                K.lidar,
                *generic_bad(f.lidar),
                corrupt(f.lidar, "points", nd(nan_pts)),
                corrupt(f.lidar, "points", nd(inf_pts)),
            )
            await h.bad(K.depth, corrupt(f.depth, "depth_m", nd(np.zeros((10, 10), np.float32))))
            await h.bad(K.pose, corrupt(f.pose, "pose.rotation", [0.0, 0.0, 0.0, 3.0]))
            bad_mask = corrupt(det, "detections.0.mask.width", 10)
            await h.bad(K.detections, bad_mask)
            await h.put(K.pose, f.pose)
            await h.put(K.lidar, f.lidar)
            await h.put(K.depth, f.depth)
            await h.bad(K.lidar, frames[0].lidar)  # far older than the buffer: stale
            await h.put(K.detections, empty)  # the empty detection is discarded, the frame goes on
            assert_generic(h)
            assert h.rejected["invalid"] == 3 + 2 + 1 + 1 + 1  # generic, NaN/inf, depth, pose, mask
            c = h.node.counters
            assert c["discarded.empty_mask"] == 1 and c["discarded"] == 1
            assert c["received"] == c["processed"] + c["rejected"]
            assert h.rejected["stale_stamp_lidar"] == 1
            (obs,) = [decode(p, ObservationSet) for p in h.out[K.observations]]
            assert obs.image_seq == det.image_seq
            assert not obs.observations[0].admitted  # the emptied mask
            assert any(o.admitted for o in obs.observations[1:])
            # what the core discards comes back with its result and the node counts it: a later
            # frame with no pose after it expires when a scan 1 s later arrives (no_pose)
            later = next(d for d in dets if d.stamp > det.stamp + 0.5)
            await h.put(K.detections, later)
            await h.put(K.lidar, next(g for g in frames if g.stamp > later.stamp + 1.0).lidar)
            c = h.node.counters
            assert c["discarded.no_pose"] == 1 and c["discarded"] == 2
            assert len(h.out[K.observations]) == 1

    asyncio.run(go())


def test_patches(captured):
    observations = [decode(p, ObservationSet) for p in captured[K.observations]]
    good = observations[30]
    settings = __import__("navpatch.settings", fromlist=["load_settings"]).load_settings()

    async def go():
        async with Harness("patches", settings) as h:
            await h.bad(
                K.observations, *generic_bad(good), corrupt(good, "robot_xy", [0, math.nan])
            )
            await h.put(K.observations, good)
            await h.bad(K.observations, observations[10])  # back in time
            assert_generic(h)
            assert h.rejected["invalid"] == 4
            assert h.rejected["stamp_out_of_order"] == 1
            sets = [decode(p, PatchSet) for p in h.out[K.patch_set]]
            assert [s.image_seq for s in sets] == [good.image_seq]

    asyncio.run(go())


def test_fusion_and_bridge(synthetic, captured):
    _, settings, _, frames = synthetic
    sets = [decode(p, PatchSet) for p in captured[K.patch_set]]
    good = sets[40]

    async def go():
        async with Harness("fusion", settings) as h:
            await h.bad(K.patch_set, *generic_bad(good))
            await h.put(K.pose, frames[40].pose)
            await h.put(K.lidar, frames[40].lidar)
            nan_scan = corrupt(frames[40].lidar, "points", nd(np.full((4, 3), np.nan, np.float32)))
            await h.bad(K.lidar, nan_scan)
            await h.put(K.patch_set, good)
            await h.bad(K.patch_set, sets[20])  # older
            assert_generic(h)
            assert h.rejected["stamp_out_of_order"] == 1
            maps = [decode(p, Costmap) for p in h.out[K.costmap]]
            assert maps and maps[-1].stamp <= good.stamp
        async with Harness("bridge", settings) as h:
            cm = maps[-1]
            await h.bad(K.costmap, *generic_bad(cm), corrupt(cm, "grid.width", 7))
            await h.put(K.costmap, cm)
            await h.bad(K.costmap, cm.model_copy(update={"stamp": cm.stamp - 1}))
            assert_generic(h)
            assert h.rejected["stamp_out_of_order"] == 1
            assert len(h.out[K.occupancy_grid]) == 1

    asyncio.run(go())
