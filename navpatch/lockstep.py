"""Drive the pipeline frame by frame, in one process or over Zenoh, and record what it says.

Both transports run exactly the same nodes; only the bus differs. The driver runs in lockstep
with the sensor clock: it publishes a frame's pose, LiDAR and depth, then its RGB image, and waits
until the patch service has published the ``PatchSet`` of that frame (and, when the VLM's period
says an answer is due, its ``ProposalSet``) before the next frame. So a run is reproducible from
its seed and runs as fast as the stages compute, not at the sensors' rate.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Protocol

from navpatch.nodes import SERVICES, build_node, vlm_config
from navpatch.services.vlm.trigger import make_trigger
from navpatch.settings import NavPatchSettings
from navpatch.shared.bus import Bus, InprocBus
from navpatch.shared.codec import decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import (
    Costmap,
    DepthImage,
    LidarScan,
    OccupancyGrid,
    PatchEvent,
    PatchSet,
    Pose,
    ProposalSet,
    RgbImage,
)
from navpatch.shared.service import Service
from navpatch.shared.view import camera_view


class Frame(Protocol):
    index: int
    stamp: float
    pose: Pose
    lidar: LidarScan | None
    depth: DepthImage | None
    rgb: RgbImage


@dataclass
class Recording:
    """What the pipeline published during a run, in arrival order."""

    events: list[PatchEvent] = field(default_factory=list)
    patch_sets: list[PatchSet] = field(default_factory=list)
    costmaps: list[Costmap] = field(default_factory=list)
    proposals: list[ProposalSet] = field(default_factory=list)
    occupancy: list[OccupancyGrid] = field(default_factory=list)
    counts: Counter[str] = field(default_factory=Counter)

    @property
    def final_costmap(self) -> Costmap | None:
        return max(self.costmaps, key=lambda c: c.stamp) if self.costmaps else None

    @property
    def final_patch_set(self) -> PatchSet | None:
        return self.patch_sets[-1] if self.patch_sets else None


class Recorder:
    """Subscribes to every stage output and notifies the driver of the frames that completed."""

    def __init__(self, bus: Bus, keys: Keys):
        self.rec = Recording()
        self._changed = asyncio.Event()
        topics = {
            keys.patch_events: (PatchEvent, self.rec.events),
            keys.patch_set: (PatchSet, self.rec.patch_sets),
            keys.costmap: (Costmap, self.rec.costmaps),
            keys.proposals: (ProposalSet, self.rec.proposals),
            keys.occupancy_grid: (OccupancyGrid, self.rec.occupancy),
        }
        for key, (schema, sink) in topics.items():
            bus.subscribe(key, self._sink(schema, sink), capacity=100_000)
        for key in (keys.detections, keys.observations):
            bus.subscribe(key, self._count, capacity=100_000)

    def _sink(self, schema, sink: list):
        def handler(key: str, payload: bytes) -> None:
            self.rec.counts[key] += 1
            sink.append(decode(payload, schema))
            self._changed.set()

        return handler

    def _count(self, key: str, payload: bytes) -> None:
        self.rec.counts[key] += 1
        self._changed.set()

    async def wait_for(self, image_seq: int, proposals: int, timeout_s: float) -> None:
        """Until the PatchSet of ``image_seq`` and ``proposals`` proposal sets have arrived."""

        def done() -> bool:
            got_set = any(ps.image_seq == image_seq for ps in self.rec.patch_sets[-4:])
            return got_set and len(self.rec.proposals) >= proposals

        async with asyncio.timeout(timeout_s):
            while not done():
                self._changed.clear()
                await self._changed.wait()


class Driver:
    """Publishes frames in lockstep; ``run`` returns the recording."""

    def __init__(self, bus: Bus, keys: Keys, settings: NavPatchSettings):
        self.bus = bus
        self.pub = {
            "pose": bus.publisher(keys.pose, block_on_congestion=True),
            "lidar": bus.publisher(keys.lidar, block_on_congestion=True),
            "depth": bus.publisher(keys.depth, block_on_congestion=True),
            "rgb": bus.publisher(keys.rgb, block_on_congestion=True),
        }
        self.recorder = Recorder(bus, keys)
        # the VLM's own trigger (navpatch-plus: the view trigger), fed the view the VLM node sees
        # (the pose sent with the frame), tells which frames owe a ProposalSet
        self.trigger = make_trigger(vlm_config(settings))
        self.expected_proposals = 0

    def publish_frame(self, frame: Frame) -> None:
        self.pub["pose"].put(encode(frame.pose))
        if frame.lidar is not None:
            self.pub["lidar"].put(encode(frame.lidar))
        if frame.depth is not None:
            self.pub["depth"].put(encode(frame.depth))
        view = camera_view(frame.pose.pose, frame.rgb.extrinsic)
        if self.trigger.due(frame.rgb.stamp, view):
            self.trigger.fire(frame.rgb.stamp, view)
            self.expected_proposals += 1
        self.pub["rgb"].put(encode(frame.rgb))

    async def run(self, frames: Iterable[Frame], timeout_s: float = 20.0) -> Recording:
        for frame in frames:
            self.publish_frame(frame)
            if isinstance(self.bus, InprocBus):
                await self.bus.drain()
            else:
                await self.recorder.wait_for(frame.rgb.seq, self.expected_proposals, timeout_s)
        # let the last costmap and occupancy grid through
        if isinstance(self.bus, InprocBus):
            await self.bus.drain()
        else:
            await self._settle()
        return self.recorder.rec

    async def _settle(self, quiet_s: float = 0.3, timeout_s: float = 5.0) -> None:
        rec = self.recorder.rec
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        last = -1
        while loop.time() < deadline:
            n = sum(rec.counts.values())
            if n == last:
                return
            last = n
            await asyncio.sleep(quiet_s)


async def run_inproc(
    settings: NavPatchSettings, frames: Iterable[Frame], attach: Callable[[Bus], None] | None = None
) -> Recording:
    """All services as nodes on one in-process bus; ``attach(bus)`` adds a listener first (the
    Rerun view of ``--rerun``)."""
    bus = InprocBus()
    keys = Keys(settings.robot_id)
    nodes: list[Service] = [build_node(name, bus, settings) for name in SERVICES]
    try:
        if attach is not None:
            attach(bus)
        for node in nodes:
            await node.start()
        return await Driver(bus, keys, settings).run(frames)
    finally:
        for node in nodes:
            await node.on_stop()
        await bus.close()


async def run_over_zenoh(
    settings: NavPatchSettings,
    frames: Iterable[Frame],
    config_path: str,
    log_dir=None,
    port=0,
    attach: Callable[[Bus], None] | None = None,
) -> Recording:
    """All services as separate processes over Zenoh on loopback (see ``launcher``), the router
    on ``port`` of 127.0.0.1 (0: a free one); ``attach(bus)`` adds a listener on the driver's
    bus (the Rerun view of ``--rerun``)."""
    from navpatch.launcher import Launcher
    from navpatch.shared.zenoh_bus import ZenohBus

    robot = settings.robot_id
    with Launcher(config_path=config_path, robot_id=robot, log_dir=log_dir, port=port) as up:
        await asyncio.to_thread(up.wait_ready, 60.0)
        bus = ZenohBus(up.client_settings())
        try:
            if attach is not None:
                attach(bus)
            driver = Driver(bus, Keys(settings.robot_id), settings)
            await asyncio.sleep(0.2)  # let the subscriptions propagate through the router
            rec = await driver.run(frames)
        finally:
            with contextlib.suppress(Exception):
                await bus.close()
        dead = up.check()
        if dead:
            raise RuntimeError(f"services died during the run: {dead}")
        return rec
