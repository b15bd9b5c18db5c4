"""Hostile and broken payloads for the fuzz tests, as hypothesis strategies.

``hostile(valid)`` draws one payload from a valid one (raw bytes as they travel):

* random bytes, or the valid payload truncated, with bytes flipped, or with junk appended;
* its msgpack envelope edited: one field anywhere in the body (arrays included: dtype, shape,
  data) replaced by a random value, deleted, or joined by an unknown field; a list emptied or an
  item doubled; the schema name or version changed; the body of another schema under its name.

Ordering fields are the one thing kept honest: a stamp or sequence number is replaced only by an
invalid value (NaN, infinity, negative, a string...) or by one no later than its own, never by
a valid future one. A well-formed message from the future is not hostile input but a valid
message (keeping hostile publishers out is the access control's work); it would move a stream's
clock forward, or claim the sequence number of a message yet to come, and make the good
messages that follow legitimately late or duplicate.
"""

from __future__ import annotations

import math

import msgpack
from hypothesis import strategies as st

ORDER_FIELDS = {"stamp", "valid_from", "seq", "image_seq"}

values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=24),
    st.binary(max_size=64),
    st.lists(st.integers(-5, 5), max_size=4),
    st.dictionaries(st.text(max_size=6), st.integers(-5, 5), max_size=3),
    st.sampled_from(["|u1", "<f4", "<f8", "|O", "<c16", "ADD", "REMOVE", "EXTEND", "", "map"]),
)


def bad_order(current):
    """Invalid stamps or sequence numbers, and valid ones no later than ``current``."""
    past = []
    if isinstance(current, int | float) and math.isfinite(current) and current >= 0:
        past = [st.floats(min_value=0.0, max_value=float(current)),
                st.integers(min_value=0, max_value=int(current))]  # fmt: skip
    return st.one_of(
        st.sampled_from([math.nan, math.inf, -math.inf, -1, -1e-9, "x", None, [], {}]), *past
    )


def paths(node, prefix=()):
    """Every path into a decoded msgpack body (dict keys and list indices)."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((*prefix, k))
            out += paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:4]):  # a few items are enough, long lists add nothing
            out.append((*prefix, i))
            out += paths(v, (*prefix, i))
    return out


def _parent(body, path):
    node = body
    for p in path[:-1]:
        node = node[p]
    return node


@st.composite
def envelope_edit(draw, env: dict, others: list[dict]):
    env = msgpack.unpackb(msgpack.packb(env, use_bin_type=True), raw=False)  # a deep copy
    op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "extra", "list",
                               "schema", "version", "body"]))  # fmt: skip
    body = env["body"]
    ps = paths(body)
    if op in ("replace", "delete", "extra", "list") and ps:
        path = draw(st.sampled_from(ps))
        parent, last = _parent(body, path), path[-1]
        if op == "replace":
            order = last in ORDER_FIELDS
            parent[last] = draw(bad_order(parent[last]) if order else values)
        elif op == "delete":
            parent.pop(last)
        elif op == "extra" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = draw(values)
        elif op == "list":
            target = parent[last]
            if isinstance(target, list) and target:
                target.append(target[0]) if draw(st.booleans()) else target.clear()
            else:
                parent[last] = []
    elif op == "schema":
        env["schema"] = draw(st.one_of(st.text(max_size=30), values))
    elif op == "version":
        env["v"] = draw(values)
    elif op == "body" and others:
        env["body"] = draw(st.sampled_from(others))["body"]
    return msgpack.packb(env, use_bin_type=True)


@st.composite
def byte_edit(draw, payload: bytes):
    op = draw(st.sampled_from(["random", "truncate", "flip", "append"]))
    if op == "random":
        return draw(st.binary(max_size=512))
    if op == "truncate":
        return payload[: draw(st.integers(0, max(0, len(payload) - 1)))]
    if op == "append":
        return payload + draw(st.binary(min_size=1, max_size=64))
    data = bytearray(payload)
    for _ in range(draw(st.integers(1, 8))):
        i = draw(st.integers(0, len(data) - 1))
        data[i] = draw(st.integers(0, 255))
    return bytes(data)


def _order(payload: bytes) -> dict:
    """The ordering fields at the top of a payload's body, where it parses that far."""
    try:
        body = msgpack.unpackb(payload, raw=False)["body"]
        return {k: v for k, v in body.items() if k in ORDER_FIELDS}
    except Exception:
        return {}


def _as_number(v) -> float | None:
    """What pydantic's lax mode would read as a number: ints, floats, bools, numeric strings."""
    if isinstance(v, bool | int | float):
        return float(v)
    if isinstance(v, str | bytes):
        try:
            return float(v)
        except ValueError:
            return None
    return None


def _not_later(original: dict):
    def ok(payload: bytes) -> bool:
        for k, v in _order(payload).items():
            new, was = _as_number(v), _as_number(original.get(k))
            if new is not None and was is not None and math.isfinite(new) and new > was:
                return False
        return True

    return ok


def hostile(valid: bytes, others: list[bytes]):
    """A strategy of payloads derived from ``valid`` (see the module docstring); ``others`` are
    valid payloads of other schemas, whose bodies may turn up under ``valid``'s name. A flipped
    byte or another body that happens to give a later stamp or sequence number is filtered out
    (the honest-ordering rule above)."""
    env = msgpack.unpackb(valid, raw=False)
    other_envs = [msgpack.unpackb(o, raw=False) for o in others]
    edits = st.one_of(byte_edit(valid), envelope_edit(env, other_envs))
    return edits.filter(_not_later(_order(valid)))
