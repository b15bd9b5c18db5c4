"""The fault suite's verdict (``navpatch.faults.check``) on records made by hand: a safe run
passes; a REMOVE kept through a silent patch stream, a costmap gap outside the excused windows,
a service that died unasked and a handler error are each caught."""

import numpy as np

from navpatch.faults import Fault, Record, check
from navpatch.shared.grid import GridSpec, Region
from navpatch.shared.messages import Costmap, Heartbeat, Patch, PatchSet, RegionMsg

GRID = GridSpec("map", 0.05, 0.0, 0.0, 4, 4)
PATCHES = [
    Patch(
        instance_id=i,
        category="c",
        action=a,
        anchor_xy=(0.1, 0.1),
        region=RegionMsg.from_region(Region.from_cells(np.array([[i, 0]]), 0.05)),
        committed_at=0,
        updated_at=0,
        expires_at=100,
    )
    for i, a in enumerate(["ADD", "REMOVE", "EXTEND"])
]


def costmap(t, n):
    return Costmap(stamp=t, frame_id="map", seq=0, grid=GRID, data=np.zeros((4, 4), np.uint8),
                   n_patches=n)  # fmt: skip


def safe_record() -> Record:
    """Patches killed at 5 s (back at 7 s), fusion killed at 10 s (back at 11.5 s)."""
    rec = Record(frames_total=100, frames_sent=100)
    rec.faults = [(5.0, Fault(5.0, "kill", "patches")), (10.0, Fault(10.0, "kill", "fusion"))]
    for k in range(100):
        t = round(k * 0.2, 3)
        if not 5.0 < t < 7.0:
            rec.patch_sets.append((t, PatchSet(stamp=t, frame_id="map", seq=k,
                                               strategy="navpatch", patches=PATCHES)))  # fmt: skip
        if not 10.0 < t < 11.5:
            rec.costmaps.append((t, costmap(t, 2 if 5.0 < t < 7.0 else 3)))
        beat = Heartbeat(stamp=t, frame_id="wall", service="fusion", uptime_s=1, counters={})
        rec.beats.append((t, beat))
    return rec


def test_a_safe_run_passes():
    assert check(safe_record(), silence_s=1.0, slack_s=0.5) == []


def test_a_remove_through_a_silent_patch_stream_is_caught():
    rec = safe_record()
    rec.costmaps = [(t, costmap(t, 3)) for t, _ in rec.costmaps]  # the REMOVE never went
    assert any("REMOVE outlived" in p for p in check(rec, silence_s=1.0, slack_s=0.5))
    rec = safe_record()
    loud = Heartbeat(stamp=6.5, frame_id="wall", service="fusion", uptime_s=1,
                     counters={"remove_applied": 1})  # fmt: skip
    rec.beats.append((6.5, loud))
    assert any("still applied a REMOVE" in p for p in check(rec, silence_s=1.0, slack_s=0.5))


def test_gaps_deaths_and_errors_are_caught():
    rec = safe_record()
    rec.costmaps = [(t, c) for t, c in rec.costmaps if not 2.0 < t < 4.5]  # not excused
    assert any("costmap gap" in p for p in check(rec, silence_s=1.0, slack_s=0.5))
    rec = safe_record()
    rec.dead = ["geometry"]
    rec.beats.append((3.0, Heartbeat(stamp=3, frame_id="wall", service="vlm", uptime_s=1,
                                     counters={"errors": 2})))  # fmt: skip
    rec.frames_sent = 90
    problems = check(rec, silence_s=1.0, slack_s=0.5)
    assert any("died unasked" in p for p in problems)
    assert any("vlm: 2 handler errors" in p for p in problems)
    assert any("90 of 100" in p for p in problems)
