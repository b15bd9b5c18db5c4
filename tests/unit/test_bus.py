"""The bus semantics shared by both transports: drop-oldest inboxes, latest-only, key matching."""

import asyncio

import pytest

from navpatch.shared.bus import Inbox, InprocBus, key_matches


def test_inbox_drops_oldest_and_counts():
    async def go():
        box = Inbox(3)
        for i in range(5):
            box.push(i)
        assert (box.dropped, box.received, len(box)) == (2, 5, 3)
        return [await box.get() for _ in range(3)]

    assert asyncio.run(go()) == [2, 3, 4]


@pytest.mark.parametrize(
    ("pattern", "key", "hit"),
    [
        ("a/b/c", "a/b/c", True),
        ("a/*/c", "a/x/c", True),
        ("a/*/c", "a/x/y/c", False),
        ("a/**", "a/x/y/c", True),
        ("a/**/c", "a/c", True),
        ("a/b", "a/b/c", False),
    ],
)
def test_key_matching(pattern, key, hit):
    assert key_matches(pattern, key) is hit


def test_inproc_delivery_order_and_latest_only():
    async def go():
        bus = InprocBus()
        got_all, got_latest = [], []

        async def slow(key, payload):
            await asyncio.sleep(0.001)
            got_latest.append(payload)

        bus.subscribe("t/**", lambda k, p: got_all.append(p), capacity=1000)
        bus.subscribe("t/x", slow, latest_only=True)
        pub = bus.publisher("t/x")
        for i in range(100):
            pub.put(bytes([i]))
        await bus.drain()
        await bus.close()
        return got_all, got_latest, bus

    got_all, got_latest, _bus = asyncio.run(go())
    assert got_all == [bytes([i]) for i in range(100)]
    # the slow latest-only consumer saw the first item, then only the newest one
    assert got_latest[-1] == bytes([99]) and len(got_latest) < 10
