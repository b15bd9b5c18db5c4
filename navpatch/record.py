"""``navpatch record``: the pipeline's outputs as ROS 2 messages in one MCAP file.

``McapRecorder`` is a sink like the pipeline's ``Recorder``: ``attach(bus)`` subscribes it to the
output keys of one robot on any bus (Zenoh or in-process, so a simulator trial records the same
way), or ``write_message`` takes decoded messages directly. What it writes, at the messages'
sensor stamps:

* ``fusion/costmap`` -> ``/navpatch/costmap``, ``nav_msgs/OccupancyGrid`` (Nav2's values,
  offered transient-local);
* ``patches/active`` -> ``/navpatch/patches``, ``visualization_msgs/MarkerArray``;
* ``patches/events`` -> ``/navpatch/patch_events``, ``std_msgs/String`` (events.json's record);
* ``grounding/detections`` -> ``/navpatch/detections``, ``vision_msgs/Detection2DArray``.

A payload that does not decode is counted in ``rejected`` and skipped.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import Counter
from pathlib import Path

from navpatch.ros import markers
from navpatch.ros.bag import BagWriter
from navpatch.ros.grids import occupancy_grid
from navpatch.ros.rmw import MAP_QOS, Qos
from navpatch.ros.types import serialize
from navpatch.services.bridge.convert import cost_to_occupancy
from navpatch.shared.bus import Bus
from navpatch.shared.codec import MessageError, decode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Costmap, Detections, PatchEvent, PatchSet
from navpatch.shared.schemas import Message

log = logging.getLogger(__name__)
EVENT_QOS = Qos(reliable=True, transient_local=False, depth=100)

RECORD_TOPICS: dict[type[Message], tuple[str, str, Qos]] = {
    Costmap: ("/navpatch/costmap", "nav_msgs/msg/OccupancyGrid", MAP_QOS),
    PatchSet: ("/navpatch/patches", "visualization_msgs/msg/MarkerArray", MAP_QOS),
    PatchEvent: ("/navpatch/patch_events", "std_msgs/msg/String", EVENT_QOS),
    Detections: ("/navpatch/detections", "vision_msgs/msg/Detection2DArray", EVENT_QOS),
}


def _event_record(ev: PatchEvent) -> dict:
    from navpatch.replay import event_record

    return event_record(ev)


class McapRecorder:
    """Pipeline outputs -> ROS 2 messages in an MCAP file (see the module doc)."""

    def __init__(self, path: str | Path, keys: Keys | None = None, frame_id: str = "map"):
        self.path = Path(path)
        self.keys = keys or Keys()
        self.frame_id = frame_id
        self.bag = BagWriter(self.path)
        for topic, typename, qos in RECORD_TOPICS.values():
            self.bag.add_topic(topic, typename, qos)
        self.counts: Counter[str] = Counter()

    def key_schemas(self) -> dict[str, type[Message]]:
        k = self.keys
        return {
            k.costmap: Costmap,
            k.patch_set: PatchSet,
            k.patch_events: PatchEvent,
            k.detections: Detections,
        }

    def attach(self, bus: Bus) -> None:
        """Record every output of ``self.keys``'s robot that ``bus`` delivers."""
        for key, schema in self.key_schemas().items():
            bus.subscribe(key, self._handler(schema), capacity=100_000)

    def _handler(self, schema: type[Message]):
        def handle(key: str, payload: bytes) -> None:
            try:
                msg = decode(payload, schema)
            except MessageError as exc:
                self.counts["rejected"] += 1
                log.warning("record: skipped a payload on %s (%s)", key, exc)
                return
            self.write_message(msg)

        return handle

    def write_message(self, msg: Message) -> None:
        """Convert and write one pipeline message (Costmap, PatchSet, PatchEvent, Detections)."""
        topic, typename, _ = RECORD_TOPICS[type(msg)]
        if isinstance(msg, Costmap):
            ros = occupancy_grid(msg.grid, cost_to_occupancy(msg.data), msg.stamp, self.frame_id)
        elif isinstance(msg, PatchSet):
            ros = markers.patch_markers(msg)
        elif isinstance(msg, PatchEvent):
            ros = markers.patch_event(_event_record(msg))
        else:
            ros = markers.detections(msg)
        self.bag.write(topic, round(msg.stamp * 1e9), serialize(ros, typename))
        self.counts[topic] += 1

    def close(self) -> Path:
        return self.bag.close()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


async def record_over_zenoh(
    path: Path, settings, duration_s: float | None = None, stop: asyncio.Event | None = None
) -> Counter[str]:
    """Record the configured robot's outputs from the Zenoh network until ``stop`` is set or
    ``duration_s`` (wall clock) has passed; the MCAP file is complete when this returns."""
    from navpatch.shared.zenoh_bus import ZenohBus

    stop = stop or asyncio.Event()
    bus = ZenohBus(settings.zenoh)
    recorder = McapRecorder(path, Keys(settings.robot_id), settings.bridge.output_frame_id)
    try:
        recorder.attach(bus)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), duration_s)
        await _drain(bus)
    finally:
        await bus.close()
        recorder.close()
    return recorder.counts


async def _drain(bus: Bus, timeout_s: float = 2.0) -> None:
    """Let what already arrived reach the file before the subscriptions stop."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    await asyncio.sleep(0.05)
    while loop.time() < deadline and not all(s.idle for s in bus.subscriptions):
        await asyncio.sleep(0.02)
