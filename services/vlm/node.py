"""VLM service: samples the RGB stream every ``period_s`` of sensor time and asks the backend.

The backend call runs in a worker thread so a slow remote model never blocks the loop; frames
that arrive meanwhile are simply not sent (the trigger waits for the answer). The new proposal
set is published reliably: it replaces the previous one whole.
"""

from __future__ import annotations

import asyncio
import logging

from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.messages import RgbImage
from navpatch.shared.service import Service

from .backend import VlmBackend, VlmBackendError
from .config import VlmConfig
from .core import VlmCore

log = logging.getLogger(__name__)


class VlmNode(Service):
    name = "vlm"

    def __init__(self, bus: Bus, keys: Keys, config: VlmConfig, backend: VlmBackend, **kw):
        super().__init__(bus, keys, **kw)
        self.core = VlmCore(config)
        self.backend = backend
        self.out = self.output(keys.proposals, reliable=True)
        self.on(keys.rgb, RgbImage, self.on_image, latest_only=True)

    async def on_image(self, image: RgbImage) -> None:
        self.check_order("rgb", image.stamp)
        self.last_stamp = image.stamp
        if not self.core.should_request(image.stamp):
            return
        loop = asyncio.get_running_loop()
        try:
            answer = await loop.run_in_executor(None, self.backend.propose, image)
        except VlmBackendError as exc:
            self.core.request_failed()
            self.reject(f"backend_{exc.reason}", str(exc))
            return
        except Exception:
            self.core.request_failed()
            raise
        self.out.put(self.core.accept(answer, image.stamp, image.frame_id, self.backend.name))

    def extra_counters(self) -> dict[str, int]:
        return {f"dropped_proposals.{k}": v for k, v in self.core.dropped.items()}

    async def on_stop(self) -> None:
        self.backend.close()
