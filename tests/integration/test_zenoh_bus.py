"""The Zenoh bus on loopback: exact counts, BLOCK delivery, liveliness, sessions closed."""

import asyncio

import pytest
from testkit import matched, until

from navpatch.launcher import free_port
from navpatch.shared.zenoh_bus import ZenohBus, ZenohSettings

pytestmark = pytest.mark.integration


def test_thousand_messages_arrive_in_order_between_two_sessions():
    port = free_port()

    async def go():
        router = ZenohBus(
            ZenohSettings(mode="router", connect=[], listen=[f"tcp/127.0.0.1:{port}"])
        )
        client = ZenohBus(ZenohSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))
        got = []
        done = asyncio.Event()
        changes = []

        def on(key, payload):
            got.append(payload)
            if len(got) == 1000:
                done.set()

        router.subscribe("navpatch/test/**", on, capacity=2000)
        router.watch_liveliness("navpatch/test/alive/**", lambda k, a: changes.append((k, a)))
        client.declare_token("navpatch/test/alive/svc/0")
        pub = client.publisher("navpatch/test/data", block_on_congestion=True)
        await matched(client.session, ["navpatch/test/data"])  # the router's subscriber
        for i in range(1000):
            pub.put(i.to_bytes(4, "little") * 64)  # 256 B each
        await asyncio.wait_for(done.wait(), 10)
        await client.close()
        await until(lambda: ("navpatch/test/alive/svc/0", False) in changes, 5, "the token gone")
        await router.close()
        return got, changes

    got, changes = asyncio.run(go())
    assert [int.from_bytes(p[:4], "little") for p in got] == list(range(1000))
    assert ("navpatch/test/alive/svc/0", True) in changes
    assert ("navpatch/test/alive/svc/0", False) in changes  # the token died with the session
