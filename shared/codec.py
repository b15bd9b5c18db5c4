"""The one wire codec: msgpack with numpy arrays carried as raw buffers.

An array is packed as ``{"__nd__": dtype, "shape": [...], "data": <bin>}``: the packer reads the
array's memory directly (a ``memoryview``, no Python list), and the decoder wraps the received
bytes with ``np.frombuffer`` (no copy; the array is read-only, which stage cores respect).
Only plain numeric dtypes are accepted, so a payload can never smuggle in an object array.

``decode`` is the validation gate of every service: anything wrong with a payload -- not msgpack,
not a map, another schema, another version, a field that fails its schema -- raises
``MessageError`` with a one-line reason that the service logs and counts.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Any, TypeVar

import msgpack
import numpy as np
from pydantic import ValidationError

from .schemas import ALLOWED_DTYPES, Message

M = TypeVar("M", bound=Message)

MAX_PAYLOAD_BYTES = 64 * 1024 * 1024
"""Largest payload accepted (a 4000x4000 costmap is 16 MB)."""


class MessageError(ValueError):
    """A payload that is not a valid message of the expected schema; ``reason`` is a short tag."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


def _default(obj: Any) -> Any:
    """msgpack's hook for what it cannot pack itself: arrays, numpy scalars, plain enums."""
    if isinstance(obj, np.ndarray):  # by far the most common: checked first
        arr = np.ascontiguousarray(obj)
        if arr.dtype.str not in ALLOWED_DTYPES:
            raise TypeError(f"dtype {arr.dtype} cannot be sent")
        data = memoryview(arr).cast("B") if arr.size else b""  # no view of a 0 in a shape
        return {"__nd__": arr.dtype.str, "shape": list(arr.shape), "data": data}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Enum):
        return obj.value
    raise TypeError(f"cannot encode {type(obj).__name__}")


_DTYPES = {d: np.dtype(d) for d in ALLOWED_DTYPES}
"""The allowed dtypes, built once: ``np.dtype(str)`` per array was a measurable part of decode."""


def _object_hook(obj: dict) -> Any:
    """Turn an array map back into a read-only array; any other map passes unchanged.

    msgpack calls this for every map of a payload, so the common case (not an array) returns at
    the first lookup, and an array's checks use plain Python (``math.prod`` over the shape is
    exact, where numpy's reduction cost several microseconds per array and could overflow)."""
    dtype = obj.get("__nd__")
    if dtype is None:
        return obj
    dt = _DTYPES.get(dtype)
    if dt is None:
        raise MessageError("bad_array", f"dtype {dtype!r} not allowed")
    shape = obj.get("shape")
    data = obj.get("data")
    if not isinstance(shape, list) or not all(isinstance(s, int) and s >= 0 for s in shape):
        raise MessageError("bad_array", "shape must be a list of non-negative ints")
    if not isinstance(data, bytes | bytearray):
        raise MessageError("bad_array", "array data must be binary")
    if math.prod(shape) * dt.itemsize != len(data):
        raise MessageError("bad_array", "array data length does not match its shape")
    return np.frombuffer(data, dtype=dt).reshape(shape)


def encode(msg: Message) -> bytes:
    """Serialize a message with its schema name and version."""
    # pydantic's own serializer walks the model (5x faster than a Python recursion); arrays pass
    # through it untouched in python mode and reach ``_default`` as raw buffers
    body = msg.model_dump()
    return msgpack.packb(
        {"schema": msg.SCHEMA, "v": msg.VERSION, "body": body}, default=_default, use_bin_type=True
    )


def decode(payload: bytes | bytearray | memoryview, expected: type[M]) -> M:
    """Parse and validate ``payload`` as ``expected``; raise ``MessageError`` on any fault."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError("too_large", f"{len(payload)} bytes")
    try:
        raw = msgpack.unpackb(payload, object_hook=_object_hook, raw=False, strict_map_key=True)
    except MessageError:
        raise
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise MessageError("not_msgpack", type(exc).__name__) from None
    if not isinstance(raw, dict) or not {"schema", "v", "body"} <= raw.keys():
        raise MessageError("no_envelope", "payload is not a navpatch message envelope")
    if raw["schema"] != expected.SCHEMA:
        raise MessageError("wrong_schema", f"got {raw['schema']!r}, expected {expected.SCHEMA!r}")
    if raw["v"] != expected.VERSION:
        raise MessageError("wrong_version", f"got v{raw['v']!r}, expected v{expected.VERSION}")
    if not isinstance(raw["body"], dict):
        raise MessageError("bad_body", "message body is not a map")
    try:
        return expected.model_validate(raw["body"])
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ()))
        raise MessageError("invalid", f"{where}: {first.get('msg', '')}"[:200]) from None
    except Exception as exc:  # a validator that raised something else: still a bad payload
        raise MessageError("invalid", f"{type(exc).__name__}: {exc}"[:200]) from None
