"""VLM service: samples the RGB stream every ``period_s`` of sensor time and asks the backend.

The backend call runs in a worker thread so a slow remote model never blocks the loop; frames
that arrive meanwhile are simply not sent (the trigger waits for the answer). A backend with a
``deadline_s`` (a remote model) is given up ``deadline_grace_s`` after it: the request counts as
failed (``rejected.backend_deadline``) so the next period may ask again, and the abandoned call's
answer, if it ever comes, reaches the core with its old request id and is discarded as stale. A
failed answer publishes nothing: the previous proposal set stays until it ages out. The new
proposal set is published reliably: it replaces the previous one whole.

The node also keeps a few seconds of robot poses (base_link in the map) so that it knows the
camera view of each image at its stamp (``shared.view``: the pose interpolated at the stamp, then
the image's extrinsic); the trigger reads it (navpatch-plus asks again early when the view has
moved on) and the published set carries the view of the image the VLM saw, or None when no pose
within ``pose_tolerance_s`` is known. The pose stream is published before the images of the same
stamp, so the view of an image is that of the pose sent with it.
"""

from __future__ import annotations

import asyncio
import logging
import time
from functools import partial

from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.messages import CameraView, RgbImage
from navpatch.shared.service import Service
from navpatch.shared.timeline import PoseHistory
from navpatch.shared.topics import T
from navpatch.shared.view import camera_view

from .backend import VlmAnswer, VlmBackend, VlmBackendError
from .config import VlmConfig
from .core import VlmCore

log = logging.getLogger(__name__)


class VlmNode(Service):
    name = "vlm"

    def __init__(self, bus: Bus, keys: Keys, config: VlmConfig, backend: VlmBackend, **kw):
        super().__init__(bus, keys, **kw)
        self.config = config
        self.core = VlmCore(config)
        self.backend = backend
        self.poses = PoseHistory(tolerance_s=config.pose_tolerance_s)
        self.out = self.output_topic(T.proposals)
        self.on_topic(T.pose, self.poses.add)
        self.on_topic(T.rgb, self.on_image)

    async def view_at(self, image: RgbImage) -> CameraView | None:
        """The camera view of ``image`` at its stamp, or None when the pose there is unknown.

        Once a pose stream is seen, waits up to ``pose_wait_s`` for a pose at or after the
        stamp, which settles the view (a stream without poses never waits)."""
        deadline = time.monotonic() + self.config.pose_wait_s
        while self.poses.newest_stamp is not None and self.poses.newest_stamp < image.stamp - 1e-9:
            if time.monotonic() >= deadline:
                break
            await asyncio.sleep(0.002)
        pose = self.poses.at(image.stamp)
        return None if pose is None else camera_view(pose, image.extrinsic)

    async def on_image(self, image: RgbImage) -> None:
        self.check_order("rgb", image.stamp)
        self.last_stamp = image.stamp
        view = await self.view_at(image)
        request = self.core.begin_request(image.stamp, view)
        if request is None:
            return
        call = asyncio.get_running_loop().run_in_executor(None, self.backend.propose, image)
        try:
            answer = await self._answer(call, request, image)
        except VlmBackendError as exc:
            self.core.request_failed(request)
            self.reject(f"backend_{exc.reason}", str(exc))
            return
        except Exception:
            self.core.request_failed(request)
            raise
        source = self.backend.answer_source
        published = self.core.accept(
            answer, image.stamp, image.frame_id, source, request_id=request, view=view
        )
        if published is not None:
            self.out.put(published)

    async def _answer(self, call: asyncio.Future, request: int, image: RgbImage) -> VlmAnswer:
        """The call's answer, or ``VlmBackendError("deadline")`` once the backend overran."""
        if self.backend.deadline_s is None:
            return await call
        limit_s = self.backend.deadline_s + self.config.deadline_grace_s
        try:
            return await asyncio.wait_for(asyncio.shield(call), limit_s)
        except TimeoutError:
            call.add_done_callback(partial(self._late_answer, request, image))
            raise VlmBackendError("deadline", f"no answer within {limit_s:.1f} s") from None

    def _late_answer(self, request: int, image: RgbImage, call: asyncio.Future) -> None:
        """An abandoned call finished: hand its answer to the core, which discards it as stale."""
        if call.cancelled() or call.exception() is not None:
            self.core.dropped["late_failure"] += 1
            return
        self.core.accept(
            call.result(), image.stamp, image.frame_id, self.backend.answer_source, request
        )

    def extra_counters(self) -> dict[str, int]:
        counters = {f"dropped_proposals.{k}": v for k, v in self.core.dropped.items()}
        counters.update(self.core.request_counters())
        counters.update({f"backend.{k}": v for k, v in self.backend.stats().items()})
        return counters

    async def on_stop(self) -> None:
        self.backend.close()
