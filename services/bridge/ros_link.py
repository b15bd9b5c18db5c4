"""The bridge's ROS 2 I/O: CDR on rmw_zenoh or zenoh-bridge-ros2dds keys (the thin shell).

``ros_link(bus, config)`` picks the link for the node's bus:

* ``ZenohRosLink`` on a ``ZenohBus`` session. rmw_zenoh format: a node liveliness token (NN), one
  token per publisher (MP) and subscription (MS) so that ``ros2 topic list`` / ``ros2 topic
  info`` show NavPatch, and rmw_zenoh's attachment (sequence number, timestamp, GID) on every
  sample. Publishers take rmw_zenoh's QoS (``rmw_publisher_data.cpp``): congestion control DROP
  for KEEP_LAST (every topic here; BLOCK only for RELIABLE + KEEP_ALL), and transient-local
  topics (maps, the keepout mask, its filter info) are zenoh-ext advanced publishers with a cache
  of their depth, publisher detection and, when reliable, a 0.5 s sporadic heartbeat, so an
  advanced subscriber with history that joins late gets the last grid and one that missed the
  last sample recovers it; a transient-local input (``/tf_static``) is an advanced subscriber
  with history. ``type_hash: none`` writes Humble's ``TypeHashNotSupported`` in keys and tokens.
  ros2dds format: the same publishers on the bridge's keys, without tokens or attachments.
* ``InprocRosLink`` on an in-process bus: the same keys and payloads on that bus (no tokens,
  no cache), so the node runs unchanged in one process for tests and replays.

Received payloads enter the event loop through a bounded drop-oldest ``Inbox`` per topic, like
every other subscription of the bus (they are registered with it, so ``bus.close()`` stops them
and the heartbeat's ``dropped`` counts them).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

from navpatch.services.bridge.ros.rmw import NodeIdentity, Qos, TopicNames, attachment, gid
from navpatch.shared.bus import Bus, Inbox, Subscription

from .config import RosConfig

log = logging.getLogger(__name__)

RawHandler = Callable[[str, bytes], None]


@dataclass(frozen=True)
class RosTopic:
    name: str
    typename: str
    qos: Qos


class RosPublisher(ABC):
    topic: RosTopic
    key: str

    @abstractmethod
    def put(self, cdr: bytes) -> None: ...


class RosLink(ABC):
    """Publishers and subscriptions of ROS topics on one bus."""

    def __init__(self, bus: Bus, config: RosConfig):
        self.bus = bus
        self.config = config
        self.names = TopicNames(
            config.key_format, config.domain_id, config.namespace, config.type_hash
        )

    @abstractmethod
    def publisher(self, topic: RosTopic) -> RosPublisher: ...

    @abstractmethod
    def subscribe(self, topic: RosTopic, handler: RawHandler, capacity: int = 4) -> None: ...

    def close(self) -> None:  # noqa: B027 - nothing to undeclare in-process
        """Undeclare what the link declared itself (the bus closes its subscriptions)."""


# in-process ------------------------------------------------------------------------------------


class _InprocPublisher(RosPublisher):
    def __init__(self, bus: Bus, topic: RosTopic, key: str):
        self.topic, self.key = topic, key
        self._pub = bus.publisher(key, block_on_congestion=topic.qos.reliable)

    def put(self, cdr: bytes) -> None:
        self._pub.put(cdr)


class InprocRosLink(RosLink):
    def publisher(self, topic: RosTopic) -> RosPublisher:
        return _InprocPublisher(self.bus, topic, self.names.publish_key(topic.name, topic.typename))

    def subscribe(self, topic: RosTopic, handler: RawHandler, capacity: int = 4) -> None:
        key = self.names.subscribe_key(topic.name, topic.typename)
        self.bus.subscribe(key, handler, capacity=capacity)


# zenoh -----------------------------------------------------------------------------------------


class _ZenohPublisher(RosPublisher):
    def __init__(self, link: ZenohRosLink, topic: RosTopic, key: str, token_key: str | None):
        import zenoh
        import zenoh.ext

        self.topic, self.key = topic, key
        self._gid = gid(token_key) if token_key else None
        self._seq = itertools.count(1)
        qos = topic.qos
        cc = zenoh.CongestionControl.BLOCK if qos.blocks else zenoh.CongestionControl.DROP
        rel = zenoh.Reliability.RELIABLE if qos.reliable else zenoh.Reliability.BEST_EFFORT
        if qos.transient_local:
            # rmw_zenoh: miss detection with a sporadic heartbeat for reliable ones only. A
            # best-effort cache still gets miss detection (no heartbeat): it makes zenoh-ext
            # sequence samples by number; by timestamp, a session without timestamping
            # refuses to declare the publisher
            miss = zenoh.ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=qos.heartbeat_s)
            self._pub = zenoh.ext.declare_advanced_publisher(
                link.session,
                key,
                congestion_control=cc,
                reliability=rel,
                cache=zenoh.ext.CacheConfig(qos.depth),
                publisher_detection=True,
                sample_miss_detection=miss,
            )
        else:
            self._pub = link.session.declare_publisher(key, congestion_control=cc, reliability=rel)
        link.entities.append(self._pub)

    def put(self, cdr: bytes) -> None:
        if self._gid is None:
            self._pub.put(cdr)
        else:
            att = attachment(next(self._seq), time.time_ns(), self._gid)
            self._pub.put(cdr, attachment=att)


class ZenohRosLink(RosLink):
    def __init__(self, bus: Bus, config: RosConfig, session):
        super().__init__(bus, config)
        self.session = session
        self.loop = asyncio.get_running_loop()
        self.entities: list = []
        self._ids = itertools.count(1)
        self.node: NodeIdentity | None = None
        if config.key_format == "rmw_zenoh":
            self.node = NodeIdentity(
                config.domain_id,
                str(session.info.zid()),
                config.node_name,
                config.node_namespace,
                type_hash=config.type_hash,
            )
            self._token(self.node.node_token())

    def _token(self, key: str) -> None:
        self.entities.append(self.session.liveliness().declare_token(key))

    def _entity_token(self, kind: str, topic: RosTopic) -> str | None:
        if self.node is None:
            return None
        key = self.node.entity_token(next(self._ids), kind, topic.name, topic.typename, topic.qos)
        self._token(key)
        return key

    def publisher(self, topic: RosTopic) -> RosPublisher:
        key = self.names.publish_key(topic.name, topic.typename)
        pub = _ZenohPublisher(self, topic, key, self._entity_token("MP", topic))
        log.info("ROS publisher %s (%s) on %s", topic.name, topic.typename, key)
        return pub

    def subscribe(self, topic: RosTopic, handler: RawHandler, capacity: int = 4) -> None:
        import zenoh.ext

        key = self.names.subscribe_key(topic.name, topic.typename)
        sub = Subscription(key, Inbox(capacity), handler)
        sub.task = self.loop.create_task(sub.pump(), name=f"ros:{topic.name}")
        self.bus.subscriptions.append(sub)
        loop, push = self.loop, sub.inbox.push

        def on_sample(sample) -> None:
            with contextlib.suppress(RuntimeError):  # loop closed during shutdown
                loop.call_soon_threadsafe(push, (str(sample.key_expr), sample.payload.to_bytes()))

        if topic.qos.transient_local:
            history = zenoh.ext.HistoryConfig(detect_late_publishers=True)
            ent = zenoh.ext.declare_advanced_subscriber(
                self.session, key, on_sample, history=history
            )
        else:
            ent = self.session.declare_subscriber(key, on_sample)
        self.entities.append(ent)
        self._entity_token("MS", topic)
        log.info("ROS subscription %s (%s) on %s", topic.name, topic.typename, key)

    def close(self) -> None:
        for ent in reversed(self.entities):
            with contextlib.suppress(Exception):  # already undeclared by a closing session
                ent.undeclare()
        self.entities.clear()


def ros_link(bus: Bus, config: RosConfig) -> RosLink:
    """The link for ``bus``: over its Zenoh session, or in-process."""
    session = getattr(bus, "session", None)
    if session is not None:
        return ZenohRosLink(bus, config, session)
    return InprocRosLink(bus, config)
