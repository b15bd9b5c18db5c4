"""The ROS 2 type system NavPatch speaks: a rosbags typestore, CDR in and out, names and hashes.

The typestore is rosbags' ROS 2 Jazzy store plus the message types it lacks and Nav2 or the
recordings need: ``map_msgs/msg/OccupancyGridUpdate``, ``nav2_msgs/msg/CostmapFilterInfo`` and
``vision_msgs`` 4.x's ``Detection2DArray`` family. Their definitions below are field for field
those of the upstream ``.msg`` files, so ``hash_rihs01`` gives the hashes rosidl generates (the
unit tests pin them to the values in the generated C code).

``deserialize`` is the validation gate for every CDR payload that comes in: a payload that is
empty, too large, has an unknown representation header or does not parse as the expected type
raises ``CdrError`` with a short reason, never anything else.
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg
from rosbags.typesys.store import Typestore

MAX_CDR_BYTES = 64 * 1024 * 1024
"""Largest CDR payload accepted (a 4000x4000 grid is 16 MB)."""

CDR_HEADERS = {b"\x00\x00": "CDR_BE", b"\x00\x01": "CDR_LE"}
"""The representation identifiers of plain (XCDR1) CDR; rmw_zenoh and DDS send CDR_LE."""

EXTRA_TYPES: dict[str, str] = {
    "map_msgs/msg/OccupancyGridUpdate": (
        "std_msgs/Header header\nint32 x\nint32 y\nuint32 width\nuint32 height\nint8[] data"
    ),
    "nav2_msgs/msg/CostmapFilterInfo": (
        "std_msgs/Header header\nuint8 type\nstring filter_mask_topic\n"
        "float32 base\nfloat32 multiplier"
    ),
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score",
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose"
    ),
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox2D bbox\nstring id"
    ),
    "vision_msgs/msg/Detection2DArray": (
        "std_msgs/Header header\nvision_msgs/Detection2D[] detections"
    ),
}


class CdrError(ValueError):
    """A CDR payload that is not a valid message of the expected type; ``reason`` is a tag."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@cache
def typestore() -> Typestore:
    """The shared typestore (built once)."""
    from rosbags.typesys import get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    extra: dict = {}
    for name, text in EXTRA_TYPES.items():
        extra.update(get_types_from_msg(text, name))
    store.register(extra)
    return store


def dds_type(typename: str) -> str:
    """DDS type name of a ROS type: ``nav_msgs/msg/X`` -> ``nav_msgs::msg::dds_::X_``."""
    package, kind, name = typename.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def type_hash(typename: str) -> str:
    """RIHS01 hash of a type, as rosidl computes it (``RIHS01_<64 hex>``)."""
    return typestore().hash_rihs01(typename)


def serialize(msg: Any, typename: str) -> bytes:
    """CDR (little-endian, with its 4-byte header) of ``msg``."""
    return bytes(typestore().serialize_cdr(msg, typename))


def deserialize(raw: bytes | bytearray | memoryview, typename: str) -> Any:
    """Parse CDR as ``typename``; ``CdrError`` on anything wrong with the payload."""
    if len(raw) > MAX_CDR_BYTES:
        raise CdrError("too_large", f"{len(raw)} bytes")
    if len(raw) < 4:
        raise CdrError("bad_cdr", f"{len(raw)} bytes, shorter than the CDR header")
    header = bytes(raw[:2])
    if header not in CDR_HEADERS:
        raise CdrError("bad_cdr", f"unknown CDR representation {header.hex()}")
    try:
        return typestore().deserialize_cdr(bytes(raw), typename)
    except Exception as exc:  # rosbags raises struct, index, value and unicode errors on garbage
        raise CdrError("bad_cdr", f"{typename}: {type(exc).__name__}") from None


def _default(node: tuple) -> Any:
    """Default value of one field definition of the typestore."""
    kind = node[0].name
    if kind == "NAME":
        return build(node[1])
    if kind == "BASE":
        base = node[1][0]
        if base == "string":
            return ""
        return False if base == "bool" else (0.0 if base.startswith("float") else 0)
    inner, length = node[1]
    if inner[0].name == "BASE" and inner[1][0] not in ("string", "bool"):
        return np.zeros(length if kind == "ARRAY" else 0, dtype=np.dtype(_NUMPY[inner[1][0]]))
    if kind == "ARRAY":
        return [_default(inner) for _ in range(length)]
    return []


_NUMPY = {
    "int8": "i1",
    "uint8": "u1",
    "byte": "u1",
    "char": "u1",
    "int16": "i2",
    "uint16": "u2",
    "int32": "i4",
    "uint32": "u4",
    "int64": "i8",
    "uint64": "u8",
    "float32": "f4",
    "float64": "f8",
}


def build(typename: str, **fields: Any) -> Any:
    """A message of ``typename`` with ``fields`` set and every other field at its default."""
    store = typestore()
    _, defs = store.fielddefs[typename]
    names = {name for name, _ in defs}
    unknown = set(fields) - names
    if unknown:
        raise TypeError(f"{typename} has no fields {sorted(unknown)}")
    values = {name: fields[name] if name in fields else _default(node) for name, node in defs}
    return store.types[typename](**values)


ROS_TIME_LIMIT_S = 2**31
"""s; ``builtin_interfaces/Time.sec`` is an int32: stamps from here on cannot be sent to ROS."""


def to_time(stamp_s: float) -> Any:
    """``builtin_interfaces/Time`` of a stamp in seconds (nanoseconds rounded); below
    ``ROS_TIME_LIMIT_S`` (the bridge refuses later stamps before building a message)."""
    ns = round(stamp_s * 1e9)
    return build("builtin_interfaces/msg/Time", sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def from_time(t: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time`` (nanoseconds / 1e9, correctly rounded)."""
    return to_ns(t) / 1e9


def to_ns(t: Any) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


def header(stamp_s: float, frame_id: str) -> Any:
    if not math.isfinite(stamp_s):
        raise ValueError("stamp must be finite")
    return build("std_msgs/msg/Header", stamp=to_time(stamp_s), frame_id=frame_id)
