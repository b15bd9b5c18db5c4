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

Stamps are sensor time, which a replay or a simulation starts at 0 (Foxglove then shows 1970).
The file's metadata (rosbag2 ``custom_data``, read back with ``mcap``'s ``iter_metadata``) always
says when the first message arrived (``navpatch.first_message_wall_time``, ISO 8601 UTC), its
sensor stamp and the offset applied; ``wall_clock_base=True`` shifts every stamp (log time and
header) by wall time at the first message minus its stamp, so the recording reads as wall time.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import Counter
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

from navpatch.services.bridge.convert import cost_to_occupancy
from navpatch.services.bridge.ros import markers
from navpatch.services.bridge.ros.bag import BagWriter
from navpatch.services.bridge.ros.grids import occupancy_grid
from navpatch.services.bridge.ros.rmw import MAP_QOS, Qos
from navpatch.services.bridge.ros.types import serialize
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

    def __init__(
        self,
        path: str | Path,
        keys: Keys | None = None,
        frame_id: str = "map",
        wall_clock_base: bool = False,
    ):
        self.path = Path(path)
        self.keys = keys or Keys()
        self.frame_id = frame_id
        self.wall_clock_base = wall_clock_base
        self.offset_s: float | None = None  # set at the first message (0 unless wall_clock_base)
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
        if self.offset_s is None:
            self._first(msg.stamp)
        if self.offset_s:
            msg = msg.model_copy(update={"stamp": msg.stamp + self.offset_s})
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

    def _first(self, stamp: float) -> None:
        now = time.time()
        self.offset_s = now - stamp if self.wall_clock_base else 0.0
        wall = datetime.fromtimestamp(now, UTC).isoformat(timespec="milliseconds")
        self.bag.set_custom_data("navpatch.first_message_wall_time", wall)
        self.bag.set_custom_data("navpatch.first_message_stamp_s", f"{stamp:.9f}")
        self.bag.set_custom_data("navpatch.stamp_offset_s", f"{self.offset_s:.9f}")

    def close(self) -> Path:
        return self.bag.close()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


async def open_bus(
    zenoh_settings,
    wait_s: float = 0.0,
    stop: asyncio.Event | None = None,
    clock: Callable[[], float] = time.monotonic,
):
    """A Zenoh bus, retrying for up to ``wait_s`` of ``clock`` while no router answers yet (so
    ``record`` can start before the ``replay`` or ``up`` it records); ``stop`` set ends the wait
    at once."""
    from navpatch.shared.zenoh_bus import ZenohBus

    deadline = clock() + wait_s
    while True:
        try:
            return ZenohBus(zenoh_settings)
        except Exception:  # zenoh.ZError: nothing listens at the endpoint (yet)
            if clock() >= deadline or (stop is not None and stop.is_set()):
                raise
            await asyncio.sleep(0.25)


async def record_over_zenoh(
    path: Path,
    settings,
    duration_s: float | None = None,
    stop: asyncio.Event | None = None,
    wait_s: float = 0.0,
    wall_clock_base: bool = False,
) -> Counter[str]:
    """Record the configured robot's outputs from the Zenoh network until ``stop`` is set or
    ``duration_s`` (wall clock) has passed; the MCAP file is complete when this returns.
    ``wait_s``: how long to wait for the router; ``wall_clock_base``: see the module doc."""
    stop = stop or asyncio.Event()
    bus = await open_bus(settings.zenoh, wait_s, stop)
    frame_id = settings.bridge.output_frame_id
    recorder = McapRecorder(path, Keys(settings.robot_id), frame_id, wall_clock_base)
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
