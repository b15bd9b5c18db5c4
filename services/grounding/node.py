"""Grounding service: runs the active proposals' phrases on every new RGB frame.

RGB is taken latest-only (a slow frame never builds a queue); the backend runs in a worker thread.
One ``Detections`` message goes out per processed frame, empty when nothing was found or no
proposal was active, so downstream stages can count frames exactly.
"""

from __future__ import annotations

import asyncio

from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.messages import ProposalSet, RgbImage
from navpatch.shared.service import Service

from .backend import GroundingBackend
from .config import GroundingConfig
from .core import GroundingCore


class GroundingNode(Service):
    name = "grounding"

    def __init__(
        self, bus: Bus, keys: Keys, config: GroundingConfig, backend: GroundingBackend, **kw
    ):
        super().__init__(bus, keys, **kw)
        self.core = GroundingCore(config)
        self.backend = backend
        self.out = self.output(keys.detections, reliable=True)
        self.on(keys.proposals, ProposalSet, self.core.add_proposals)
        self.on(keys.rgb, RgbImage, self.on_image, latest_only=True)

    async def on_image(self, image: RgbImage) -> None:
        self.check_order("rgb", image.stamp)
        self.last_stamp = image.stamp
        active = self.core.active(image.stamp)
        found = []
        if active is not None and active.proposals:
            loop = asyncio.get_running_loop()
            found = await loop.run_in_executor(None, self.backend.detect, image, active.proposals)
        self.out.put(self.core.build(image, active, found))

    def extra_counters(self) -> dict[str, int]:
        return {f"dropped_detections.{k}": v for k, v in self.core.dropped.items()}

    async def on_stop(self) -> None:
        self.backend.close()
