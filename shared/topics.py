"""The NavPatch graph's edges, each declared once: key, schema, who publishes, who subscribes, QoS.

A ``Topic`` names its key below ``navpatch/<robot>/`` (``Keys.key``), the message schema carried,
the services that publish it and whether their publisher blocks under congestion
(``block_on_congestion=True``: a stage output that must not be dropped) or drops (a sensor stream,
where the newest sample matters), and each subscribing service's inbox (``capacity``, or
``latest_only``: keep only the newest message). Nodes declare their inputs and outputs from this
table (``Service.on_topic``, ``Service.output_topic``); the tests, the routers' access-control rules
(``deploy/zenoh/*.json5``, checked by ``tests/unit/test_topics.py``) and the documentation's topic
table are held to it. "sensors" is the robot's sensor drivers (or the bridge's ROS ingest).
``SIM_TOPICS`` are the simulator's edges: they exist only on a trial's own loopback router, so no
deployment's router lets anyone put them (the same test holds that).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .keys import Keys
from .messages import (
    Costmap,
    DepthImage,
    Detections,
    LidarScan,
    ObservationSet,
    OccupancyGrid,
    PatchEvent,
    PatchSet,
    Pose,
    ProposalSet,
    RgbImage,
)
from .schemas import Message
from .sim_messages import SimTruth


@dataclass(frozen=True)
class Inbox:
    """A subscriber's queue: up to ``capacity`` messages, or only the newest (``latest_only``).
    ``optional``: the subscription exists only in some configurations (the bridge's keepout)."""

    capacity: int = 64
    latest_only: bool = False
    optional: bool = False


@dataclass(frozen=True)
class Topic:
    """One edge of the graph."""

    name: str  # the ``Keys`` attribute that spells the key
    path: str  # below navpatch/<robot>/
    schema: type[Message]
    publishers: tuple[str, ...]
    block_on_congestion: bool
    subscribers: dict[str, Inbox] = field(default_factory=dict)

    def key(self, keys: Keys) -> str:
        return keys.key(*self.path.split("/"))


def _t(name, path, schema, publishers, block_on_congestion, **subscribers) -> Topic:
    return Topic(name, path, schema, tuple(publishers), block_on_congestion, subscribers)


SENSORS = ("sensors", "bridge")
TOPICS: tuple[Topic, ...] = (
    _t("rgb", "sensors/rgb", RgbImage, SENSORS, False,
       vlm=Inbox(latest_only=True), grounding=Inbox(latest_only=True)),
    _t("depth", "sensors/depth", DepthImage, SENSORS, False, geometry=Inbox(8)),
    _t("lidar", "sensors/lidar", LidarScan, SENSORS, False,
       geometry=Inbox(8), fusion=Inbox(16)),
    _t("pose", "sensors/pose", Pose, SENSORS, True, vlm=Inbox(256), geometry=Inbox(256),
       patches=Inbox(latest_only=True), fusion=Inbox(256)),
    _t("proposals", "vlm/proposals", ProposalSet, ("vlm",), True, grounding=Inbox()),
    _t("detections", "grounding/detections", Detections, ("grounding",), True,
       geometry=Inbox(32)),
    _t("observations", "geometry/observations", ObservationSet, ("geometry",), True,
       patches=Inbox(256)),
    _t("patch_events", "patches/events", PatchEvent, ("patches",), True),
    _t("patch_set", "patches/active", PatchSet, ("patches",), True, fusion=Inbox(256),
       bridge=Inbox(latest_only=True, optional=True)),
    _t("costmap", "fusion/costmap", Costmap, ("fusion",), True,
       bridge=Inbox(latest_only=True)),
    _t("occupancy_grid", "bridge/costmap", OccupancyGrid, ("bridge",), True),
)  # fmt: skip
"""Every data edge; heartbeats (``health/<service>/<worker>``) and liveliness tokens
(``alive/<service>/<worker>``) are every service's own and built by ``Keys``."""

SIM_TOPICS: tuple[Topic, ...] = (
    _t("sim_truth", "sim/ground_truth", SimTruth, ("sim",), True),
)  # fmt: skip
"""The simulator's edges: its world's ground truth, published once a trial through a cache that a
late joiner queries (``navpatch.sim.ground_truth``); the view subscribes it."""

BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS + SIM_TOPICS}


def topic(name: str) -> Topic:
    """The topic ``name`` (a ``Keys`` attribute: "rgb", "patch_set")."""
    return BY_NAME[name]


def inputs_of(service: str) -> dict[str, Inbox]:
    """The topics ``service`` subscribes, by name, with its inbox for each."""
    return {t.name: t.subscribers[service] for t in TOPICS if service in t.subscribers}


def outputs_of(service: str) -> list[str]:
    """The topics ``service`` publishes, by name."""
    return [t.name for t in TOPICS if service in t.publishers]


class _Table:
    """The topics as attributes (``T.rgb``), for the nodes' declarations."""

    def __getattr__(self, name: str) -> Topic:
        try:
            return BY_NAME[name]
        except KeyError:
            raise AttributeError(name) from None


T = _Table()
