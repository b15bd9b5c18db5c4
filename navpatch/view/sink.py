"""The view's logger: pipeline payloads from any bus -> a Rerun recording stream of its own.

``RerunSink`` subscribes to one robot's topics on a bus (``attach``: Zenoh for ``navpatch view``,
the in-process bus of ``replay``/``sim demo --rerun``), decodes each payload and logs what
``view.log`` makes of it at the message's sensor time, on a ``rr.RecordingStream`` that belongs
to this run alone (never Rerun's global stream, so two runs or tests never mix). It keeps the
little state a view needs: the newest pose (to place a LiDAR scan), the path driven, the last
event reason per patch (its label), and the last costmap's bytes: an unchanged costmap is not
logged again (fusion republishes at 5 Hz; most ticks change nothing), counted in
``stats["costmap_unchanged"]``; the simulator's ground truth (``SimTruth``) is logged once, as
static, a second delivery of the same truth counted in ``stats["truth_repeated"]``. ``stats``
counts rows logged per entity path and payloads that did not decode, ``messages`` the messages
handled; ``handle_ms`` holds the time spent per message type (the view's overhead).

``recording_file(path, settings)`` is what ``--rerun FILE.rrd`` opens around a run.
"""

from __future__ import annotations

import contextlib
import logging
import time
import uuid
from collections import Counter, defaultdict
from collections.abc import Collection
from pathlib import Path

import numpy as np
import rerun as rr
import xxhash

from navpatch.shared.bus import Bus
from navpatch.shared.codec import MessageError, decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import (
    Costmap,
    Detections,
    Heartbeat,
    LidarScan,
    ObservationSet,
    PatchEvent,
    PatchSet,
    Pose,
    ProposalSet,
    RgbImage,
)
from navpatch.shared.schemas import Message
from navpatch.shared.sim_messages import SimTruth
from navpatch.shared.topics import topic

from . import layout as L
from . import log as V

logger = logging.getLogger(__name__)
APPLICATION_ID = "navpatch"
PATH_STEP_M = 0.05
"""A pose this far from the path's last point extends the path."""
PATH_PERIOD_S = 0.5
"""Sensor seconds between two logs of the path (each log holds the whole path)."""
SHOWN = (
    "pose", "lidar", "rgb", "proposals", "detections", "observations", "patch_events",
    "patch_set", "costmap", "sim_truth",
)  # fmt: skip
"""The topics of ``shared.topics`` the view subscribes (not depth, not the bridge's grid)."""
INBOX = {"rgb": 8, "lidar": 8}
"""Inbox sizes of the high-rate sensor streams; every other topic gets ``DEFAULT_INBOX``."""
DEFAULT_INBOX = 4096


def new_stream(name: str = "navpatch") -> rr.RecordingStream:
    """A recording stream of its own (not the global one), named for the viewer."""
    stream = rr.RecordingStream(APPLICATION_ID, recording_id=str(uuid.uuid4()))
    stream.send_recording_name(name)
    return stream


class RerunSink:
    """One robot's pipeline -> ``stream`` (see the module doc)."""

    def __init__(self, stream: rr.RecordingStream, keys: Keys | None = None,
                 max_cells: int = V.MAX_CELLS):  # fmt: skip
        self.stream = stream
        self.keys = keys or Keys()
        self.max_cells = max_cells
        self.stats: Counter[str] = Counter()
        self.messages = 0  # decoded messages handled
        self.handle_ms: dict[str, list[float]] = defaultdict(list)
        self.pose: Pose | None = None
        self.path_xy: list[tuple[float, float]] = []
        self._path_logged_at = -np.inf
        self.reasons: dict[int, str] = {}
        self._costmap_hash: int | None = None
        self._truth_hash: int | None = None
        self.blueprint_sent = False
        stream.log(L.CAMERA, L.mask_annotations(), static=True)

    # static content ---------------------------------------------------------------------------

    def send_blueprint(self, grid=None) -> None:
        """The panels, the map view centred on ``grid`` (a ``GridSpec``) when one is known."""
        if grid is None:
            self.stream.send_blueprint(L.blueprint())
        else:
            w, h = grid.width * grid.resolution_m, grid.height * grid.resolution_m
            centre = (grid.origin_x_m + w / 2, grid.origin_y_m + h / 2)
            self.stream.send_blueprint(L.blueprint(centre, max(w, h)))
        self.blueprint_sent = True

    def log_static_map(self, static) -> None:
        """The static map (a ``StaticMap``) beneath the costmap, once; the blueprint on it."""
        self._log(V.static_map(static.grid, static.costs, self.max_cells), static=True)
        self.send_blueprint(static.grid)

    def log_truth(self, truth: SimTruth) -> None:
        """The simulator's ground truth (see ``view.log.truth``), as static; the same truth again
        (heard live and from the cache a late joiner queries) is counted, not logged twice."""
        digest = xxhash.xxh3_64_intdigest(encode(truth))
        if digest == self._truth_hash:
            self.stats["truth_repeated"] += 1
            return
        self._truth_hash = digest
        self._log(V.truth(truth), static=True)

    # the bus -------------------------------------------------------------------------------------

    def topics(self) -> dict[str, tuple[type[Message], int]]:
        """Key -> (schema, inbox size) of everything the view shows; the heartbeats last, so
        that a subscriber on them matching means every other subscription is declared."""
        shown = [topic(name) for name in SHOWN]
        table = {t.key(self.keys): (t.schema, INBOX.get(t.name, DEFAULT_INBOX)) for t in shown}
        return table | {self.keys.all_heartbeats: (Heartbeat, DEFAULT_INBOX)}

    def attach(self, bus: Bus, skip: Collection[str] = ()) -> None:
        """Subscribe to the robot's topics on ``bus``, but the keys in ``skip`` (which the caller
        subscribes its own way: ``zenoh_view``'s late join of the ground truth)."""
        for key, (schema, capacity) in self.topics().items():
            if key not in skip:
                bus.subscribe(key, self.handler(schema), capacity=capacity)

    def handler(self, schema: type[Message]):
        """A bus handler for payloads of ``schema``: decoded and logged; a payload that does not
        decode is counted (``stats["rejected"]``) and logged as a warning, never raised."""

        def handle(key: str, payload: bytes) -> None:
            try:
                msg = decode(payload, schema)
            except MessageError as exc:
                self.stats["rejected"] += 1
                logger.warning("view: skipped a payload on %s (%s)", key, exc)
                return
            self.handle(msg)

        return handle

    # messages --------------------------------------------------------------------------------

    def handle(self, msg: Message) -> None:
        """Log one decoded message at its sensor time."""
        t0 = time.perf_counter()
        self.messages += 1
        self.stream.reset_time()
        if isinstance(msg, Heartbeat):
            self.stream.set_time(L.WALL_TIME, timestamp=msg.stamp)
            if msg.last_stamp is not None:
                self.stream.set_time(L.SENSOR_TIME, duration=msg.last_stamp)
        else:
            self.stream.set_time(L.SENSOR_TIME, duration=msg.stamp)
        self._log(self._entries(msg))
        self.handle_ms[type(msg).__name__].append((time.perf_counter() - t0) * 1e3)

    def _entries(self, msg: Message) -> list[V.Entry]:
        match msg:
            case Pose():
                self.pose = msg
                return V.robot(msg) + self._path(msg)
            case LidarScan():
                return [] if self.pose is None else V.lidar(msg, self.pose.pose)
            case RgbImage():
                return V.camera_image(msg)
            case Detections():
                return V.detections(msg)
            case ProposalSet():
                return V.proposals(msg)
            case ObservationSet():
                return V.rejected(msg)
            case PatchEvent():
                self.reasons[msg.patch.instance_id] = msg.reason
                return V.event(msg)
            case PatchSet():
                return V.patch_set(msg, self.reasons)
            case Costmap():
                return self._costmap(msg)
            case Heartbeat():
                return V.heartbeat(msg)
            case SimTruth():
                self.log_truth(msg)
        return []

    def _costmap(self, cm: Costmap) -> list[V.Entry]:
        digest = xxhash.xxh3_64_intdigest(np.ascontiguousarray(cm.data).data)
        digest ^= hash((cm.grid.width, cm.grid.height, cm.grid.origin_x_m, cm.grid.origin_y_m))
        if digest == self._costmap_hash:
            self.stats["costmap_unchanged"] += 1
            return []
        self._costmap_hash = digest
        if not self.blueprint_sent:
            self.send_blueprint(cm.grid)
        return V.costmap(cm, self.max_cells)

    def _path(self, pose: Pose) -> list[V.Entry]:
        x, y, _ = pose.pose.translation
        last = self.path_xy[-1] if self.path_xy else None
        if last is None or np.hypot(x - last[0], y - last[1]) >= PATH_STEP_M:
            self.path_xy.append((x, y))
        if pose.stamp - self._path_logged_at < PATH_PERIOD_S:
            return []
        self._path_logged_at = pose.stamp
        return V.path(np.array(self.path_xy, float).reshape(-1, 2))

    def _log(self, entries: list[V.Entry], static: bool = False) -> None:
        for path, archetype in entries:
            self.stream.log(path, archetype, static=static)
            self.stats[path] += 1

    def close(self) -> None:
        """Everything logged reaches the sink (file, viewer); the stream is done."""
        self.stream.flush()
        self.stream.disconnect()


@contextlib.contextmanager
def recording_file(path: str | Path, settings, name: str = "navpatch run"):
    """A sink writing ``path`` (an .rrd) for one run of ``settings``'s robot: the static map
    logged first; the file complete when the block ends."""
    from navpatch.services.fusion.static_map import static_map_from_config

    stream = new_stream(name)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    stream.save(path)
    sink = RerunSink(stream, Keys(settings.robot_id))
    try:
        sink.log_static_map(static_map_from_config(settings.fusion))
        yield sink
    finally:
        sink.close()
