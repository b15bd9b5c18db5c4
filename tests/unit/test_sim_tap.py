"""The trial's tap times detection-to-commit (SPEC's runtime) per committing frame."""

import asyncio

import numpy as np
from testkit import patch_set

from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Detection, Detections, Mask, PatchEvent
from navpatch.shared.schemas import Action, Intrinsics, PatchEventKind, Transform
from navpatch.sim.pipelines import Tap

K = Keys("robot0")


def detections(stamp: float, n: int = 1) -> Detections:
    mask = Mask.from_array(np.ones((4, 6), bool))
    det = Detection(
        box=(0, 0, 6, 4), mask=mask, phrase="cable", category="cable", action=Action.ADD, score=0.9
    )
    return Detections(
        stamp=stamp,
        frame_id="cam",
        image_seq=int(stamp * 10),
        image_width=6,
        image_height=4,
        intrinsics=Intrinsics(fx=5.0, fy=5.0, cx=3.0, cy=2.0, width=6, height=4),
        camera_extrinsic=Transform(),
        proposal_seq=0,
        detections=[det] * n,
    )


def event(stamp: float, kind: PatchEventKind) -> PatchEvent:
    patch = patch_set(stamp, "ADD").patches[0]
    return PatchEvent(stamp=stamp, frame_id="map", kind=kind, patch=patch)


def test_first_commit_of_a_detected_frame_is_timed_once():
    async def go():
        bus = InprocBus()
        tap = Tap(bus, K)
        dets, events = bus.publisher(K.detections), bus.publisher(K.patch_events)
        dets.put(encode(detections(1.0)))
        dets.put(encode(detections(2.0, n=0)))  # nothing detected: not a start
        await bus.drain()
        events.put(encode(event(1.0, PatchEventKind.REVOKE)))  # not a commit
        events.put(encode(event(2.0, PatchEventKind.COMMIT)))  # no detections at 2.0
        events.put(encode(event(1.0, PatchEventKind.COMMIT)))
        events.put(encode(event(1.0, PatchEventKind.REPLACE)))  # the frame's second: not again
        await bus.drain()
        await bus.close()
        return tap

    tap = asyncio.run(go())
    assert len(tap.events) == 4
    assert len(tap.detection_to_commit_ms) == 1 and 0.0 <= tap.detection_to_commit_ms[0] < 5e3
