"""Zenoh key expressions of ROS 2 topics: rmw_zenoh's and zenoh-bridge-ros2dds's.

rmw_zenoh (``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp``, ``attachment_helpers.cpp``,
``qos.cpp``, ``rmw_publisher_data.cpp`` and ``docs/design.md`` of ros2/rmw_zenoh, its humble, jazzy,
kilted and rolling releases):

* data key: ``<domain>/<topic without its leading and trailing slash>/<dds type>/<type hash>``,
  e.g. ``0/map/nav_msgs::msg::dds_::OccupancyGrid_/RIHS01_8d34...``; the hash is the type's
  RIHS01 hash, except on Humble, whose rmw_zenoh writes the literal ``TypeHashNotSupported`` in
  keys and tokens alike (``type_hash="none"`` here);
* liveliness tokens, one per node and one per publisher or subscription, under ``@ros2_lv``::

    @ros2_lv/<domain>/<zid>/<nid>/<id>/<kind>/<enclave>/<namespace>/<node>
             [/<topic>/<dds type>/<type hash>/<qos>]

  with ``kind`` NN (node, ``id`` = ``nid``), MP (publisher) or MS (subscription); every ``/``
  inside enclave, namespace, node, topic, type and hash replaced by ``%`` (so the root
  namespace and the default enclave ``/`` are ``%``); ``zid`` the session's Zenoh id as
  lower-case hex; ``nid`` and ``id`` one decimal counter per session from 0;
* QoS chunk ``<rel>:<dur>:<hist>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<lease
  s>,<ns>``, each component empty when it equals rmw_zenoh's default (RELIABLE, VOLATILE,
  KEEP_LAST, depth 42, infinite durations, AUTOMATIC) and otherwise the rmw enum value
  (reliability RELIABLE 1, BEST_EFFORT 2; durability TRANSIENT_LOCAL 1, VOLATILE 2; history
  KEEP_LAST 1, KEEP_ALL 2): a reliable transient-local depth-1 map topic is ``:1:,1:,:,:,,``;
* GID: XXH3-128 of the entity's liveliness key, the low 64 bits then the high 64 bits, each
  little-endian;
* attachment of every sample (zenoh-ext serialization, 33 bytes): int64 sequence number (from 1,
  per publisher), int64 source timestamp (ns since the epoch), LEB128 length 16, the 16-byte GID.
  rmw_zenoh drops a sample without one.
* publisher QoS: congestion control DROP, BLOCK only for RELIABLE + KEEP_ALL; a transient-local
  publisher is an advanced publisher with a cache of its depth and publisher detection, and when
  also RELIABLE, sample miss detection with a sporadic heartbeat of 500 ms.

zenoh-bridge-ros2dds: the key is the ROS name without its leading slash, optionally under a
namespace prefix the bridge was started with; the payload is the same CDR and no attachment.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Literal

import xxhash

from .types import dds_type, type_hash

ADMIN_SPACE = "@ros2_lv"
GID_SIZE = 16
KeyFormat = Literal["rmw_zenoh", "ros2dds"]
KEY_FORMATS: tuple[str, ...] = ("rmw_zenoh", "ros2dds")
TypeHashMode = Literal["rihs01", "none"]
TYPE_HASH_MODES: tuple[str, ...] = ("rihs01", "none")
TYPE_HASH_NOT_SUPPORTED = "TypeHashNotSupported"
"""What Humble's rmw_zenoh writes instead of a type hash (its rmw_publisher_data.cpp)."""
SPORADIC_HEARTBEAT_S = 0.5
"""rmw_zenoh's SAMPLE_MISS_DETECTION_HEARTBEAT_PERIOD (500 ms), reliable transient-local only."""

_RELIABLE, _BEST_EFFORT = 1, 2
_TRANSIENT_LOCAL, _VOLATILE = 1, 2
_KEEP_LAST, _KEEP_ALL = 1, 2
_DEFAULT_DEPTH = 42


@dataclass(frozen=True)
class Qos:
    """The QoS NavPatch offers or asks for: reliability, durability and a keep-last depth."""

    reliable: bool = True
    transient_local: bool = False
    depth: int = 10
    keep_all: bool = False

    def keyexpr(self) -> str:
        """rmw_zenoh's QoS chunk (defaults left empty)."""
        rel = "" if self.reliable else str(_BEST_EFFORT)
        dur = str(_TRANSIENT_LOCAL) if self.transient_local else ""
        hist = str(_KEEP_ALL) if self.keep_all else ""
        depth = "" if self.depth == _DEFAULT_DEPTH else str(self.depth)
        return f"{rel}:{dur}:{hist},{depth}:,:,:,,"

    @property
    def blocks(self) -> bool:
        """rmw_zenoh's congestion control: BLOCK for RELIABLE + KEEP_ALL only, else DROP."""
        return self.reliable and self.keep_all

    @property
    def heartbeat_s(self) -> float | None:
        """The advanced publisher's sporadic heartbeat: reliable transient-local only."""
        return SPORADIC_HEARTBEAT_S if self.reliable and self.transient_local else None


MAP_QOS = Qos(reliable=True, transient_local=True, depth=1)
"""Nav2's map-like topics: reliable, transient-local, depth 1 (a late joiner gets the last)."""
SENSOR_QOS = Qos(reliable=False, transient_local=False, depth=5)
"""rclcpp's SensorDataQoS: best effort, volatile, depth 5."""
TF_QOS = Qos(reliable=True, transient_local=False, depth=100)
TF_STATIC_QOS = Qos(reliable=True, transient_local=True, depth=1)


def mangle(name: str) -> str:
    """A ROS name as one key chunk: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def strip_slashes(topic: str) -> str:
    """rmw_zenoh's ``strip_slashes``: one leading and one trailing ``/`` removed."""
    if topic.startswith("/"):
        topic = topic[1:]
    if topic.endswith("/"):
        topic = topic[:-1]
    return topic


def topic_key(domain_id: int, topic: str, typename: str, hash_: str | None = None) -> str:
    """rmw_zenoh's data key of a topic (``hash_`` defaults to the type's RIHS01 hash)."""
    if not topic.startswith("/"):
        raise ValueError(f"topic {topic!r} must be an absolute ROS name")
    return f"{domain_id}/{strip_slashes(topic)}/{dds_type(typename)}/{hash_ or type_hash(typename)}"


def topic_key_any_hash(domain_id: int, topic: str, typename: str) -> str:
    """The data key of a topic with any type hash (a Humble robot sends TypeHashNotSupported)."""
    return topic_key(domain_id, topic, typename, "*")


def hash_chunk(typename: str, mode: TypeHashMode = "rihs01") -> str:
    """The type-hash chunk of keys and tokens: RIHS01, or Humble's ``TypeHashNotSupported``."""
    if mode not in TYPE_HASH_MODES:
        raise ValueError(f"type hash mode {mode!r}; known: {', '.join(TYPE_HASH_MODES)}")
    return type_hash(typename) if mode == "rihs01" else TYPE_HASH_NOT_SUPPORTED


def bridge_key(topic: str, namespace: str = "") -> str:
    """zenoh-bridge-ros2dds's key of a topic, under the bridge's optional namespace prefix."""
    if not topic.startswith("/"):
        raise ValueError(f"topic {topic!r} must be an absolute ROS name")
    prefix = namespace.strip("/")
    return f"{prefix}/{topic[1:]}" if prefix else topic[1:]


@dataclass(frozen=True)
class NodeIdentity:
    """The ROS node a session stands for in the rmw_zenoh graph."""

    domain_id: int
    zid: str
    name: str = "navpatch_bridge"
    namespace: str = "/"
    enclave: str = "/"
    nid: int = 0
    type_hash: TypeHashMode = "rihs01"

    def _prefix(self, entity_id: int, kind: str) -> str:
        return "/".join(
            (
                ADMIN_SPACE,
                str(self.domain_id),
                self.zid,
                str(self.nid),
                str(entity_id),
                kind,
                mangle(self.enclave),
                mangle(self.namespace),
                mangle(self.name),
            )
        )

    def node_token(self) -> str:
        """The node's liveliness key (kind NN, its id repeated)."""
        return self._prefix(self.nid, "NN")

    def entity_token(self, entity_id: int, kind: str, topic: str, typename: str, qos: Qos) -> str:
        """A publisher's (``MP``) or subscription's (``MS``) liveliness key."""
        if kind not in ("MP", "MS"):
            raise ValueError(f"entity kind must be MP or MS, got {kind!r}")
        return "/".join(
            (
                self._prefix(entity_id, kind),
                mangle(topic),
                mangle(dds_type(typename)),
                mangle(hash_chunk(typename, self.type_hash)),
                qos.keyexpr(),
            )
        )


def gid(liveliness_key: str) -> bytes:
    """The 16-byte GID rmw_zenoh derives from an entity's liveliness key."""
    value = xxhash.xxh3_128_intdigest(liveliness_key.encode())
    return struct.pack("<QQ", value & 0xFFFF_FFFF_FFFF_FFFF, value >> 64)


def attachment(sequence_number: int, source_timestamp_ns: int, source_gid: bytes) -> bytes:
    """rmw_zenoh's sample attachment (33 bytes)."""
    if len(source_gid) != GID_SIZE:
        raise ValueError(f"a GID has {GID_SIZE} bytes, got {len(source_gid)}")
    return struct.pack("<qqB", sequence_number, source_timestamp_ns, GID_SIZE) + source_gid


def parse_attachment(raw: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, GID) of an attachment; ``ValueError`` if bad."""
    if len(raw) != 17 + GID_SIZE or raw[16] != GID_SIZE:
        raise ValueError(f"not an rmw_zenoh attachment ({len(raw)} bytes)")
    seq, ts = struct.unpack_from("<qq", raw)
    return seq, ts, bytes(raw[17:])


@dataclass(frozen=True)
class TopicNames:
    """Data keys of ROS topics in one key format (``rmw_zenoh`` or ``ros2dds``)."""

    key_format: KeyFormat = "rmw_zenoh"
    domain_id: int = 0
    namespace: str = ""
    type_hash: TypeHashMode = "rihs01"

    def __post_init__(self) -> None:
        if self.key_format not in KEY_FORMATS:
            raise ValueError(f"key format {self.key_format!r}; known: {', '.join(KEY_FORMATS)}")
        hash_chunk("std_msgs/msg/String", self.type_hash)  # refuses an unknown mode

    def publish_key(self, topic: str, typename: str) -> str:
        if self.key_format == "rmw_zenoh":
            return topic_key(self.domain_id, topic, typename, hash_chunk(typename, self.type_hash))
        return bridge_key(topic, self.namespace)

    def subscribe_key(self, topic: str, typename: str) -> str:
        """rihs01: any hash chunk (a robot of another distribution still gets through); none:
        exactly Humble's ``TypeHashNotSupported``."""
        if self.key_format != "rmw_zenoh":
            return bridge_key(topic, self.namespace)
        if self.type_hash == "none":
            return topic_key(self.domain_id, topic, typename, TYPE_HASH_NOT_SUPPORTED)
        return topic_key_any_hash(self.domain_id, topic, typename)
