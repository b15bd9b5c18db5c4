"""Small builders the tests share: a patch set of one-cell patches, a stderr line reader, waits
for a condition (a Zenoh bus's publishers matched) with a deadline instead of fixed sleeps."""

from __future__ import annotations

import asyncio
import queue
import threading
import time
from pathlib import Path

import numpy as np

from navpatch.shared.grid import Region
from navpatch.shared.messages import Patch, PatchSet, RegionMsg


def patch_set(stamp: float, *actions: str, expires_in: float = 20.0) -> PatchSet:
    """A PatchSet at ``stamp`` with one one-cell patch per action (instances 1, 2, ...)."""
    patches = [
        Patch(
            instance_id=i + 1,
            category="c",
            action=a,
            anchor_xy=(0.5, 0.5),
            region=RegionMsg.from_region(Region.from_cells(np.array([[10 + i, 10]]), 0.05)),
            committed_at=0,
            updated_at=stamp,
            expires_at=stamp + expires_in,
        )
        for i, a in enumerate(actions)
    ]
    return PatchSet(stamp=stamp, frame_id="map", seq=0, strategy="navpatch", patches=patches)


def reader(proc) -> queue.Queue:
    """Lines of the process's stderr, read by a thread so that a wait can time out."""
    lines: queue.Queue = queue.Queue()

    def pump():
        for line in proc.stderr:
            lines.put(line)

    threading.Thread(target=pump, daemon=True).start()
    return lines


def quiet_error_models(reference_px: int, **values):
    """The simulator's error models at a test's frame size (``reference_px`` pixels), every
    optional error off (false positives, confusion, bleed, border cut, miss persistence), the
    recall size at its reasoned 150 px and small objects admitted; ``values``: dotted
    overrides on top."""
    from navpatch.sim.error_models import load_error_models

    base = {
        "reference_image_px": reference_px,
        "grounding.recall.area50_px": 150,
        "vlm.min_visible_px": 20,
        "grounding.min_mask_px": 5,
        "grounding.bleed.probability": 0.0,
        "grounding.border_cut.probability": 0.0,
        "grounding.false_positives.scale": 0.0,
        "grounding.confusion.pair_probability": 0.0,
        "grounding.recall.correlation_time_s": 0.0,
    }
    return load_error_models().with_values(base | values)


def poll(condition, timeout_s: float, period_s: float = 0.01) -> bool:
    """Whether ``condition()`` holds within ``timeout_s`` (checked every ``period_s``): True as
    soon as it does, False at the deadline, for a test that must also see it never hold."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() >= deadline:
            return False
        time.sleep(period_s)
    return True


async def until(condition, timeout_s: float = 10.0, what: str = "the condition") -> None:
    """Return as soon as ``condition()`` holds, polling every 10 ms; fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what} not within {timeout_s} s"
        await asyncio.sleep(0.01)


async def matched(session, keys, timeout_s: float = 10.0) -> None:
    """Wait until a publisher of the Zenoh ``session`` on each of ``keys`` has a matching
    subscriber (zenoh's matching status: the services' subscriptions have reached it), instead
    of sleeping for discovery."""
    probes = {key: session.declare_publisher(key) for key in keys}
    try:
        await until(
            lambda: all(p.matching_status.matching for p in probes.values()),
            timeout_s,
            f"subscribers for {[k for k, p in probes.items() if not p.matching_status.matching]}",
        )
    finally:
        for p in probes.values():
            p.undeclare()


def gone(pid: int) -> bool:
    """The process has exited (a zombie not yet reaped by PID 1 counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")
