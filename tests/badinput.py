"""Garbage and broken messages for the bad-input tests, built from valid ones.

``corrupt(msg, path, value)`` encodes a valid message, then edits one field of the raw msgpack
envelope, so the payload is exactly what a buggy or hostile publisher could send, including
values the pydantic models would never let us construct (NaN points, a wrong version).
"""

from __future__ import annotations

import msgpack
import numpy as np

from navpatch.shared.codec import encode
from navpatch.shared.schemas import Message


def raw(msg: Message) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def repack(envelope: dict) -> bytes:
    return msgpack.packb(envelope, use_bin_type=True)


def corrupt(msg: Message, path: str, value) -> bytes:
    """``msg`` with the body field at dotted ``path`` replaced by ``value``."""
    env = raw(msg)
    node = env["body"]
    *parents, last = path.split(".")
    for p in parents:
        node = node[int(p)] if isinstance(node, list) else node[p]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return repack(env)


def with_version(msg: Message, version: int) -> bytes:
    env = raw(msg)
    env["v"] = version
    return repack(env)


def nd(arr: np.ndarray) -> dict:
    """A raw array field as the codec lays it out."""
    return {"__nd__": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}


def garbage(seed: int = 0, n: int = 30) -> list[bytes]:
    """Random bytes, truncated msgpack, and well-formed msgpack that is no message."""
    rng = np.random.default_rng(seed)
    out = [b"", b"\x00", b"not msgpack at all", msgpack.packb([1, 2, 3]), msgpack.packb(None)]
    out += [msgpack.packb({"schema": 1, "v": "x", "body": []})]
    out += [rng.bytes(int(rng.integers(1, 400))) for _ in range(n)]
    return out


def wrong_schema(msg: Message, other: Message) -> bytes:
    """``other``'s body under ``msg``'s schema name: the shape of one message, the name of
    another."""
    env = raw(other)
    env["schema"] = msg.SCHEMA
    return repack(env)
