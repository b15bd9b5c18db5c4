"""``record --wait-s``: with no router yet, the recorder retries until the deadline, and Ctrl-C
(the stop event) ends the wait at once instead of after ``wait_s``."""

from __future__ import annotations

import asyncio
import time

import pytest

from navpatch.launcher import free_port
from navpatch.record import open_bus
from navpatch.shared.zenoh_bus import ZenohSettings


def nobody() -> ZenohSettings:
    return ZenohSettings(mode="client", connect=[f"tcp/127.0.0.1:{free_port()}"])


def test_wait_gives_up_at_the_deadline():
    # the clock reads: the start (deadline 0.6), then once after each failed attempt: one retry
    # at 0.59, none once it reads the deadline; a read beyond these would end the iterator
    ticks = iter([0.0, 0.59, 0.6])
    with pytest.raises(Exception, match="connect"):
        asyncio.run(open_bus(nobody(), wait_s=0.6, clock=lambda: next(ticks)))
    assert next(ticks, None) is None


def test_stop_ends_the_wait():
    async def go():
        stop = asyncio.Event()
        asyncio.get_running_loop().call_later(0.3, stop.set)
        await open_bus(nobody(), wait_s=30, stop=stop)

    t0 = time.monotonic()
    with pytest.raises(Exception, match="connect"):
        asyncio.run(go())
    assert time.monotonic() - t0 < 5
