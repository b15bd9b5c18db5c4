"""Patch service: turns observation sets into COMMIT / REPLACE / REVOKE events.

Observations drive the update strategy; poses advance the sensor clock alone, so a patch whose
object is no longer observed is still revoked when its lifetime ends. Each processed observation
set publishes the events it caused, then the full active ``PatchSet`` (both reliable: fusion must
not miss a REMOVE being revoked).
"""

from __future__ import annotations

from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.messages import ObservationSet, PatchEvent, Pose
from navpatch.shared.service import Rejected, Service

from .config import PatchConfig
from .core import PatchCore, StampOutOfOrder


class PatchNode(Service):
    name = "patches"

    def __init__(self, bus: Bus, keys: Keys, config: PatchConfig, **kw):
        super().__init__(bus, keys, **kw)
        self.core = PatchCore(config)
        self.events = self.output(keys.patch_events, reliable=True)
        self.active = self.output(keys.patch_set, reliable=True)
        self.on(keys.observations, ObservationSet, self.on_observations, capacity=256)
        self.on(keys.pose, Pose, self.on_pose, latest_only=True)

    def on_observations(self, obs: ObservationSet) -> None:
        try:
            events, patch_set = self.core.update(obs)
        except StampOutOfOrder as exc:
            raise Rejected("stamp_out_of_order", str(exc)) from None
        self.last_stamp = obs.stamp
        self._publish(events)
        patch_set.image_seq = obs.image_seq
        self.active.put(patch_set)

    def on_pose(self, pose: Pose) -> None:
        if self.last_stamp is not None and pose.stamp <= self.last_stamp:
            return  # the sensor clock has not moved past what was processed
        events = self.core.tick(pose.stamp)
        if events:
            self.last_stamp = pose.stamp
            self._publish(events)
            self.active.put(self.core.patch_set(pose.stamp))

    def _publish(self, events: list[PatchEvent]) -> None:
        for ev in events:
            self.events.put(ev)

    def extra_counters(self) -> dict[str, int]:
        return dict(self.core.counters)
