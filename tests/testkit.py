"""Small builders the tests share: a patch set of one-cell patches, a stderr line reader."""

from __future__ import annotations

import queue
import threading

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
