"""Grounding workers share the frames: the round robin over live workers, and the cheap look at
a frame's sequence number that decides, before the latest-only inbox, whose frame it is."""

import timeit

import msgpack
from badinput import repack

from navpatch.services.grounding.core import WorkerRing
from navpatch.services.grounding.node import peek_seq
from navpatch.shared.keys import Keys

K = Keys("robot0")


def test_round_robin_over_the_live_workers_in_order():
    rings = {w: WorkerRing(w) for w in ("0", "1", "2")}
    for r in rings.values():
        r.set_live({"2", "0", "1"})
    owners = [next(w for w, r in rings.items() if r.mine(seq)) for seq in range(9)]
    assert owners == ["0", "1", "2"] * 3  # every frame exactly one owner
    for r in rings.values():  # worker 1 dies: its peers skip it from now on
        r.set_live({"0", "2"})
    assert [rings["0"].owner(s) for s in range(4)] == ["0", "2", "0", "2"]
    lone = WorkerRing("7")
    lone.set_live(set())  # alone (or on the in-process bus): every frame is its own
    assert all(lone.mine(s) for s in range(5))
    ring = WorkerRing("10")
    ring.set_live({"2", "10", "b", "a"})
    assert ring.live == ("2", "10", "a", "b")  # numeric ids in numeric order


def test_peek_seq_reads_the_sequence_number_without_the_image(captured):
    payload = captured[K.rgb][5]
    assert peek_seq(payload) == msgpack.unpackb(payload)["body"]["seq"]
    env = raw_env(payload)
    env["body"]["seq"] = "7"
    assert peek_seq(repack(env)) is None  # not an int: left to the decode gate
    assert peek_seq(b"\x00garbage") is None and peek_seq(b"") is None
    per_call = timeit.timeit(lambda: peek_seq(payload), number=200) / 200
    assert per_call < 2e-3  # far cheaper than decoding the frame


def raw_env(payload: bytes) -> dict:
    return msgpack.unpackb(payload, raw=False)
