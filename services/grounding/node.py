"""Grounding service: runs the active proposals' phrases on every new RGB frame.

RGB is taken latest-only (a slow frame never builds a queue); the backend runs in a worker thread.
One ``Detections`` message goes out per processed frame, empty when nothing was found or no
proposal was active, so downstream stages can count frames exactly.

Scaling: each worker (``--worker ID``) declares its liveliness token and heartbeat, watches its
peers' (``PeerWatch``) and keeps only its share of the frames (``WorkerRing``), filtered before
the latest-only inbox so that another worker's frame never pushes its own out. Proposals go to
every worker. On the in-process bus there is one worker and it takes every frame.
Zenoh delivers every frame to every worker (5.53 MB/s each at 640x480, 6 Hz): measured, and
kept over one-worker-per-frame routing, in docs/design.md (Scaling grounding).
"""

from __future__ import annotations

import asyncio

import msgpack

from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.liveness import PeerWatch
from navpatch.shared.messages import RgbImage
from navpatch.shared.service import Rejected, Service
from navpatch.shared.topics import T

from .backend import GroundingBackend
from .config import GroundingConfig
from .core import GroundingCore, WorkerRing


class GroundingNode(Service):
    name = "grounding"

    def __init__(
        self, bus: Bus, keys: Keys, config: GroundingConfig, backend: GroundingBackend, **kw
    ):
        super().__init__(bus, keys, **kw)
        self.core = GroundingCore(config)
        self.backend = backend
        self.out = self.output_topic(T.detections)
        self.ring = WorkerRing(self.worker)
        self.peers: PeerWatch | None = None
        if bus.realtime:
            self.peers = PeerWatch(bus, keys, self.name, config.worker_timeout_s, self.on_peers)
        self.on_topic(T.proposals, self.core.add_proposals)
        self.on_topic(T.rgb, self.on_image, accept=self._mine)

    async def on_start(self) -> None:
        if self.peers is not None:
            self.peers.start()

    def on_peers(self, alive: frozenset[str]) -> None:
        self.ring.set_live(alive)
        self.counters["ring_changes"] += 1

    def _mine(self, key: str, payload: bytes) -> bool:
        """This worker's frames only; a payload whose seq cannot be read goes to the decode
        gate (which rejects and counts it) in every worker."""
        seq = peek_seq(payload)
        if seq is None or len(self.ring.live) == 1:
            return True
        if self.ring.mine(seq):
            return True
        self.counters["frames_for_peers"] += 1
        return False

    async def on_image(self, image: RgbImage) -> None:
        self.check_order("rgb", image.stamp)
        self.last_stamp = image.stamp
        active = self.core.active(image.stamp)
        found = []
        if active is not None and active.proposals:
            loop = asyncio.get_running_loop()
            try:
                found = await loop.run_in_executor(
                    None, self.backend.detect, image, active.proposals
                )
            except ValueError as exc:  # the backend refuses this frame: count it, go on
                raise Rejected("backend_refused", str(exc)) from None
        self.out.put(self.core.build(image, active, found))

    def extra_counters(self) -> dict[str, int]:
        refused = {f"refused_proposals.{k}": v for k, v in self.core.refused.items()}
        return {f"dropped_detections.{k}": v for k, v in self.core.dropped.items()} | refused

    async def on_stop(self) -> None:
        if self.peers is not None:
            await self.peers.stop()
        self.backend.close()


def peek_seq(payload: bytes) -> int | None:
    """``body.seq`` of an RGB payload without unpacking the image (None when unreadable)."""
    try:
        u = msgpack.Unpacker(raw=False)
        u.feed(payload)
        for _ in range(u.read_map_header()):
            if u.unpack() != "body":
                u.skip()
                continue
            for _ in range(u.read_map_header()):
                if u.unpack() == "seq":
                    seq = u.unpack()
                    return seq if isinstance(seq, int) and not isinstance(seq, bool) else None
                u.skip()
    except Exception:
        return None
    return None
