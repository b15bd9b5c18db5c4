"""``shared.trace``: what a ``Service`` records of a message it handles and one it puts, on the
in-process bus (no arrival times there) and with arrivals marked by hand as a transport does."""

import asyncio
import json
import math

import pytest

from navpatch.shared import trace
from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Pose
from navpatch.shared.schemas import Transform
from navpatch.shared.service import Service


@pytest.fixture
def tracing(monkeypatch):
    monkeypatch.setattr(trace, "ENABLED", True)
    trace._records.clear()
    trace._pending.clear()
    yield
    trace._records.clear()
    trace._pending.clear()


class Relay(Service):
    name = "relay"

    def __init__(self, bus):
        super().__init__(bus, Keys("t"))
        self.out = self.output("t/out")
        self.on("t/in", Pose, self.out.put)


def pose(stamp: float) -> Pose:
    return Pose(stamp=stamp, frame_id="map", pose=Transform())


async def relay(payloads: list[bytes]) -> None:
    bus = InprocBus()
    node = Relay(bus)
    await node.start()
    for p in payloads:
        bus.deliver("t/in", p)
    await bus.drain()
    await bus.close()


def test_a_handled_and_a_put_message_are_recorded(tracing):
    asyncio.run(relay([encode(pose(2.5))]))
    (put,), (handle,) = ([r for r in trace.records() if r[0] == k] for k in ("put", "handle"))
    assert put[:3] == ["put", "t/out", 2.5] and put[3] <= put[4] and put[5] is None
    assert handle[:3] == ["handle", "t/in", 2.5]
    assert math.isnan(handle[3])  # the in-process bus marks no arrival
    # decoded, then the put inside the handler
    assert handle[4] <= handle[5] <= put[3] <= put[4] <= handle[6]


def test_an_arrival_is_paired_with_its_own_payload(tracing):
    first, second = encode(pose(1.0)), encode(pose(1.5))
    trace.arrived(second)
    trace.arrived(first)
    marks = {id(first): trace._pending[id(first)], id(second): trace._pending[id(second)]}
    asyncio.run(relay([first, second]))
    handles = {r[2]: r for r in trace.records() if r[0] == "handle"}
    assert handles[1.0][3] == marks[id(first)] and handles[1.5][3] == marks[id(second)]
    assert trace._pending == {}


def test_pending_arrivals_are_bounded(tracing):
    kept = [bytes([i % 256]) * (i + 1) for i in range(trace.MAX_PENDING + 5)]
    for p in kept:
        trace.arrived(p)
    assert len(trace._pending) <= trace.MAX_PENDING


def test_nothing_is_recorded_when_off(monkeypatch):
    monkeypatch.setattr(trace, "ENABLED", False)
    trace._records.clear()
    asyncio.run(relay([encode(pose(3.0))]))
    assert trace.records() == []


def test_dump_writes_the_records_and_argv(tracing, tmp_path):
    trace.put("k", 1.0, 0.5, "COMMIT")
    data = json.loads(trace.dump(tmp_path).read_text())
    assert data["records"] == [["put", "k", 1.0, 0.5, data["records"][0][4], "COMMIT"]]
    assert isinstance(data["argv"], list)
