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
import threading
from enum import Enum
from typing import Any, TypeVar

import msgpack
import numpy as np
from pydantic import BaseModel, ValidationError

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


# Packing a model's own ``__dict__`` gives the bytes of ``model_dump`` (python mode passes every
# value through as it is, in field order) for a model whose serialization pydantic does not
# alter: no serializer, computed field, exclusion, alias, extra or root anywhere in its schema;
# the dict holding its fields exactly, in order (a model_construct may lack one); and, nested, not
# of a subclass of a model declared as a field type (pydantic dumps such a value as the declared
# model). Any other model in a message sends the whole message through ``model_dump``.

_SLOW = ()
"""The fields of a message ``encode`` must dump with pydantic (none: every model has one)."""
_TOP: dict[type, tuple[str, ...]] = {}
"""Message class -> its field names, or ``_SLOW``; learned at its first ``encode``."""
_NESTED: dict[type, tuple[str, ...]] = {}
"""Model class -> field names, for the models that may be packed as ``__dict__`` when nested."""
_DECLARED: set[type] = set()
"""Every model class that a learned message declares as (part of) a field's type."""
_LEARNING = threading.Lock()
_local = threading.local()
"""Each thread's own msgpack packer for ``_direct``, kept: a new one allocates 256 kB."""
_PASSED = {"model", "model-fields", "model-field", "definitions", "definition-ref", "any", "none",
           "bool", "int", "float", "str", "bytes", "literal", "enum", "is-instance", "nullable",
           "default", "list", "tuple", "dict", "union", "tagged-union", "chain", "lax-or-strict",
           "json-or-python", "function-before", "function-after", "function-wrap",
           "function-plain", "no-info", "with-info"}  # fmt: skip
"""Core schema types (and validator function kinds) whose values python-mode ``model_dump`` passes
on as they are (a dataclass, for one, it turns into a dict)."""
_ALTERS = {"serialization", "serialization_exclude", "serialization_exclude_if",
           "serialization_alias", "computed_fields", "root_model"}  # fmt: skip


def _schema_models(schema: Any, found: set[type]) -> bool:
    """Collect the model classes in a core schema; False if anything in it alters a dump."""
    if isinstance(schema, dict):
        kind = schema.get("type")
        if kind == "model":
            found.add(schema["cls"])
        if kind is not None and kind not in _PASSED:
            return False
        if schema.get("extra_behavior") == "allow" or any(
            schema.get(k) for k in _ALTERS.intersection(schema)
        ):
            return False
        return all(_schema_models(v, found) for v in schema.values())
    if isinstance(schema, list | tuple):
        return all(_schema_models(v, found) for v in schema)
    return True


def _plain(cls: type, models: set[type]) -> bool:
    try:
        return _schema_models(cls.__pydantic_core_schema__, models) and bool(cls.model_fields)
    except Exception:  # a model pydantic has not finished building: dump it
        return False


def _learn(cls: type) -> tuple[str, ...]:
    """Decide, once per message class, whether ``encode`` may pack it as its fields."""
    global _NESTED
    with _LEARNING:
        models: set[type] = set()
        fields = tuple(cls.model_fields) if _plain(cls, models) else _SLOW
        _DECLARED.update(models - {cls})
        _NESTED = {  # replaced whole: another thread may be reading the one before
            m: tuple(m.model_fields)
            for m in _DECLARED
            if _plain(m, set()) and not any(b in _DECLARED for b in m.__mro__[1:])
        }
        _TOP[cls] = fields
        return fields


class _NotDirect(Exception):
    """A model inside a message that ``_direct`` cannot pack as its field dict."""


def _direct(obj: Any) -> Any:
    """``_default``, and a nested model as its own ``__dict__`` where that gives the bytes of
    ``model_dump``; otherwise ``_NotDirect``."""
    fields = _NESTED.get(type(obj))
    if fields is not None and tuple(obj.__dict__) == fields:
        return obj.__dict__
    if isinstance(obj, BaseModel):
        raise _NotDirect
    return _default(obj)


_DTYPES = {d: np.dtype(d) for d in ALLOWED_DTYPES}
"""The allowed dtypes, built once: ``np.dtype(str)`` per array was a measurable part of decode."""


def _object_hook(obj: dict) -> Any:
    """Turn an array map back into a read-only array; any other map passes unchanged.

    msgpack calls this for every map of a payload, so the common case (not an array) returns at
    the first lookup, and an array's checks use plain Python (``math.prod`` over the shape is
    exact, where numpy's reduction cost several microseconds per array and could overflow)."""
    if "__nd__" not in obj:  # ``in``: cheaper than a method call
        return obj
    dtype = obj["__nd__"]
    if dtype is None:
        return obj
    dt = _DTYPES.get(dtype)
    if dt is None:
        raise MessageError("bad_array", f"dtype {dtype!r} not allowed")
    shape = obj.get("shape")
    data = obj.get("data")
    if not isinstance(shape, list):
        raise MessageError("bad_array", "shape must be a list of non-negative ints")
    for s in shape:  # a loop, not all() over a generator: this runs for every array received
        if not isinstance(s, int) or s < 0:
            raise MessageError("bad_array", "shape must be a list of non-negative ints")
    if not isinstance(data, bytes | bytearray):
        raise MessageError("bad_array", "array data must be binary")
    if math.prod(shape) * dt.itemsize != len(data):
        raise MessageError("bad_array", "array data length does not match its shape")
    return np.frombuffer(data, dtype=dt).reshape(shape)


def encode(msg: Message) -> bytes:
    """Serialize a message with its schema name and version."""
    fields = _TOP.get(type(msg))
    if fields is None:
        fields = _learn(type(msg))
    if fields and tuple(msg.__dict__) == fields:
        envelope = {"schema": msg.SCHEMA, "v": msg.VERSION, "body": msg.__dict__}
        try:
            packer = _local.packer
        except AttributeError:  # this thread's first message
            packer = _local.packer = msgpack.Packer(default=_direct, use_bin_type=True)
        try:
            return packer.pack(envelope)  # resets itself, also when it raises
        except _NotDirect:
            pass
    # pydantic's own serializer walks the model; arrays pass through it untouched in python mode
    # and reach ``_default`` as raw buffers
    envelope = {"schema": msg.SCHEMA, "v": msg.VERSION, "body": msg.model_dump()}
    return msgpack.packb(envelope, default=_default, use_bin_type=True)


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
    if not (isinstance(raw, dict) and "schema" in raw and "v" in raw and "body" in raw):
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
