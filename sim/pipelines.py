"""Where a trial's services run, and how a control step settles: in process or over Zenoh.

``InprocPipeline`` builds every service node on one ``InprocBus`` and registers the trial's
``TruthStore`` by name; a step is settled when the bus has drained. ``ZenohPipeline`` starts
every service as its own process on a loopback router (``SimLauncher``), with the configuration
file the trial wrote, drives them from a client ``ZenohBus`` and publishes the ground truth on
the truth link (``navpatch.sim.truth_link``); a step is settled when everything it owes has
arrived: the frame's PatchSet, the VLM's ProposalSet when one was due, the clock-only PatchSet
of a step where a patch's lifetime ran out, and fusion's costmap of the tick those reach.

Both feed a ``Tap`` (what the driver hears) and report the patch service's counters for PUR:
in process from the node, over Zenoh from a patches heartbeat sent after the last frame.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from navpatch.launcher import Launcher
from navpatch.lifecycle import StartCancelled
from navpatch.nodes import SERVICES, build_node
from navpatch.shared.bus import Bus, InprocBus
from navpatch.shared.codec import decode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import (
    Costmap,
    Detections,
    Heartbeat,
    PatchEvent,
    PatchSet,
    ProposalSet,
)
from navpatch.shared.schemas import PatchEventKind
from navpatch.shared.zenoh_bus import ZenohBus

from .truth import TruthStore, register_truth, shared_state, unregister_truth
from .truth_link import ROLES, TruthPublisher, ready_key, truth_key

if TYPE_CHECKING:
    from .trial import ClosedLoop

log = logging.getLogger(__name__)
SIM_BACKEND_SERVICES = ("vlm", "grounding")


@dataclass
class Due:
    """What a control step owes the driver before its controller may read the costmap."""

    frame_seq: int | None = None  # the PatchSet of this frame (image_seq)
    clock_stamp: float | None = None  # a clock-only PatchSet at this stamp (a lifetime ran out)
    proposals: int = 0  # ProposalSets published so far, this step's VLM answer included
    tick: float | None = None  # the fusion tick the patch sets of this step reach


class Tap:
    """What the driver hears of the pipeline's outputs, kept as they arrive (in the loop)."""

    def __init__(self, bus: Bus, keys: Keys):
        self.events: list[PatchEvent] = []
        self.patch_sets: deque[PatchSet] = deque(maxlen=16)
        self.costmaps: deque[Costmap] = deque(maxlen=16)
        self.vlm_ms: list[float] = []
        self.answers: list[tuple[float, float]] = []  # (image stamp, valid_from) per ProposalSet
        self.detection_to_commit_ms: list[float] = []  # SPEC's runtime, per committing frame
        self._detected_at: dict[float, float] = {}  # detection stamp -> perf_counter on arrival
        self.detected: Detections | None = None  # the newest frame with detections
        self.beats: dict[str, Heartbeat] = {}
        self.changed = asyncio.Event()
        sinks = {
            keys.patch_events: (PatchEvent, self._event),
            keys.patch_set: (PatchSet, self.patch_sets.append),
            keys.costmap: (Costmap, self.costmaps.append),
            keys.proposals: (ProposalSet, self._proposals),
            keys.detections: (Detections, self._detections),
            keys.all_heartbeats: (Heartbeat, lambda b: self.beats.__setitem__(b.service, b)),
        }
        for key, (schema, sink) in sinks.items():
            bus.subscribe(key, self._sink(schema, sink), capacity=100_000)

    def _sink(self, schema, sink):
        def handler(key: str, payload: bytes) -> None:
            sink(decode(payload, schema))
            self.changed.set()

        return handler

    def _proposals(self, ps: ProposalSet) -> None:
        self.vlm_ms.append((ps.valid_from - ps.stamp) * 1e3)
        self.answers.append((ps.stamp, ps.valid_from))

    def _detections(self, dets: Detections) -> None:
        if dets.detections:
            self.detected = dets
            self._detected_at[dets.stamp] = time.perf_counter()
            while len(self._detected_at) > 64:  # frames that never committed
                del self._detected_at[next(iter(self._detected_at))]

    def _event(self, event: PatchEvent) -> None:
        """Keep the event; the first COMMIT or REPLACE of a frame ends its detection-to-commit
        time (both clocks are this process's: over Zenoh it includes the two hops)."""
        self.events.append(event)
        if event.kind in (PatchEventKind.COMMIT, PatchEventKind.REPLACE):
            t0 = self._detected_at.pop(event.stamp, None)
            if t0 is not None:
                self.detection_to_commit_ms.append((time.perf_counter() - t0) * 1e3)

    def patch_set(self, image_seq: int, stamp: float | None = None) -> PatchSet | None:
        """The newest PatchSet of frame ``image_seq`` (-1: clock-only, at ``stamp``)."""
        for ps in reversed(self.patch_sets):
            if ps.image_seq == image_seq and (stamp is None or abs(ps.stamp - stamp) < 1e-6):
                return ps
        return None

    def costmap_at(self, tick: float) -> Costmap | None:
        """The newest costmap stamped at or before ``tick``."""
        return next((c for c in reversed(self.costmaps) if c.stamp <= tick + 1e-6), None)

    def owes(self, due: Due) -> list[str]:
        """What of ``due`` has not arrived yet (empty: the step is settled)."""
        missing = []
        if due.frame_seq is not None and self.patch_set(due.frame_seq) is None:
            missing.append(f"PatchSet of frame {due.frame_seq}")
        if len(self.vlm_ms) < due.proposals:
            missing.append(f"ProposalSet {due.proposals}")
        if due.clock_stamp is not None and self.patch_set(-1, due.clock_stamp) is None:
            missing.append(f"clock PatchSet at {due.clock_stamp:.2f} s")
        if due.tick is not None and not any(c.stamp >= due.tick - 1e-6 for c in self.costmaps):
            missing.append(f"costmap of tick {due.tick:.2f} s")
        return missing


class InprocPipeline:
    """Every service node on one in-process bus; a step is settled when the bus has drained."""

    endpoint = None  # no router: nothing joins an in-process trial

    def __init__(self, loop: ClosedLoop):
        self.loop = loop
        self.truth = TruthStore()
        self.bus: InprocBus | None = None
        self.nodes: list = []

    async def start(self) -> None:
        register_truth(self.loop.truth_name, self.truth)
        self.bus = InprocBus()
        self.tap = Tap(self.bus, self.loop.keys)
        self.nodes = [build_node(n, self.bus, self.loop.settings) for n in SERVICES]
        for node in self.nodes:
            await node.start()

    async def settle(self, due: Due) -> None:
        await self.bus.drain()

    async def counters(self, clock: float) -> dict[str, int]:
        return dict(next(n for n in self.nodes if n.name == "patches").core.counters)

    def service_ms(self) -> dict[str, float]:
        return {n.name: float(np.median(n.timings_ms)) for n in self.nodes if n.timings_ms}

    def model_ms(self) -> dict[str, list[float]]:
        """The simulated models' drawn latencies: grounding's, from the backends' shared state
        (the VLM's is in every ProposalSet, ``Tap.vlm_ms``)."""
        drawn = shared_state(self.truth).grounding_latency_s
        return {"grounding": [v * 1e3 for _, v in sorted(drawn.items())]}

    async def stop(self) -> None:
        try:
            for node in self.nodes:
                await node.on_stop()
            if self.bus is not None:
                await self.bus.close()
        finally:
            unregister_truth(self.loop.truth_name)


class SimLauncher(Launcher):
    """The launcher, with the vlm and grounding processes importing the sim backends first: a
    service builds its backend by registered name, and only ``navpatch.sim.backends`` registers
    "sim", which the stock ``python -m navpatch.services.<name>`` never imports."""

    def spawn(self, name: str, worker: str = "0") -> None:
        if name not in SIM_BACKEND_SERVICES:
            return super().spawn(name, worker)
        env = {**os.environ, **self.extra_env, "NAVPATCH_ROBOT_ID": self.robot_id}
        env |= {"NAVPATCH_ZENOH__MODE": "client"}
        env["NAVPATCH_ZENOH__CONNECT"] = json.dumps([self.endpoint])
        entry = "import navpatch.sim.backends; import navpatch.runtime as r; "
        entry += f"r.main_from_argv({name!r})"
        cmd = [sys.executable, "-c", entry, "--worker", worker, "--config", str(self.config_path)]
        self.popen(name, worker, cmd, env)  # bound to this launcher like the stock services


class ZenohPipeline:
    """Every service its own process (``SimLauncher``) on a loopback router, the driver a client
    ``ZenohBus``; a step is settled when everything it owes has arrived (``Tap.owes``)."""

    def __init__(self, loop: ClosedLoop, timeout_s: float = 30.0):
        self.loop, self.timeout_s = loop, timeout_s
        self.up: SimLauncher | None = None
        self.bus: ZenohBus | None = None

    async def start(self) -> None:
        lp = self.loop
        self.up = SimLauncher(str(lp.config_path), robot_id=lp.keys.robot, log_dir=lp.out / "logs")
        await asyncio.to_thread(self.up.start)
        await asyncio.to_thread(self.up.wait_ready, 60.0, cancel=lp.stop)
        self.bus = ZenohBus(self.up.client_settings())
        self.tap = Tap(self.bus, lp.keys)
        roles: set[str] = set()

        def on_token(key: str, alive: bool) -> None:
            (roles.add if alive else roles.discard)(key.rsplit("/", 1)[-1])
            self.tap.changed.set()

        self.bus.watch_liveliness(ready_key(lp.keys.robot), on_token)
        await self._until(lambda: [r for r in ROLES if r not in roles], "truth links", lp.stop)
        await asyncio.sleep(0.2)  # the driver's own subscriptions reach the router
        self.truth = TruthPublisher(
            self.bus.publisher(truth_key(lp.keys.robot), block_on_congestion=True)
        )

    @property
    def endpoint(self) -> str | None:
        """The trial's router, which ``navpatch view --connect`` joins (None before start)."""
        return self.up.endpoint if self.up is not None else None

    async def _until(self, missing: Callable[[], list[str]], what: str, cancel=None) -> None:
        """Wait until ``missing()`` is empty; fail at once when a service died (and with
        ``StartCancelled`` once the ``cancel`` event is set: Ctrl-C during start)."""
        deadline = time.monotonic() + self.timeout_s
        while left := missing():
            if cancel is not None and cancel.is_set():
                raise StartCancelled(f"{what}: start cancelled")
            dead = self.up.check() if self.up else []
            if dead or time.monotonic() > deadline:
                logs = self.loop.out / "logs"
                raise RuntimeError(f"{what}: still missing {left}; dead: {dead}; logs in {logs}")
            self.tap.changed.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.tap.changed.wait(), 0.5)

    async def settle(self, due: Due) -> None:
        await self._until(lambda: self.tap.owes(due), "pipeline step")

    async def counters(self, clock: float) -> dict[str, int]:
        """The patch service's counters from a heartbeat sent after its last observation set
        (none when no patch set came back at all: a trial interrupted at its start)."""
        if not math.isfinite(clock):
            beat = self.tap.beats.get("patches")
            return dict(beat.counters) if beat is not None else {}

        def missing() -> list[str]:
            beat = self.tap.beats.get("patches")
            stamp = None if beat is None else beat.last_stamp
            fresh = stamp is not None and stamp >= clock - 1e-6
            return [] if fresh else ["a patches heartbeat after the last frame"]

        await self._until(missing, "final counters")
        return dict(self.tap.beats["patches"].counters)

    def service_ms(self) -> dict[str, float]:
        return {s: b.processing_ms_median for s, b in sorted(self.tap.beats.items())}

    def model_ms(self) -> dict[str, list[float]]:
        """None here: the simulated grounding draws its latencies in its own process."""
        return {}

    async def stop(self) -> None:
        try:
            if self.bus is not None:
                await self.bus.close()
        finally:
            if self.up is not None:
                codes = await asyncio.to_thread(self.up.stop)
                log.info("services stopped: %s", codes)


PIPELINES = {"inproc": InprocPipeline, "zenoh": ZenohPipeline}
