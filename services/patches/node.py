"""Patch service: turns observation sets into COMMIT / REPLACE / REVOKE events.

Observations drive the update strategy; poses advance the sensor clock alone, so a patch whose
object is no longer observed is still revoked when its lifetime ends. Each processed observation
set publishes the events it caused, then the full active ``PatchSet`` (both reliable: fusion must
not miss a REMOVE being revoked).

With ``snapshot_path`` set, the state is reloaded at start and saved after every change (see
``persist``), and the node republishes its active set once it is up, so a restart loses neither
instances nor patches, and fusion gets its patches back without waiting for an observation.
"""

from __future__ import annotations

import logging

from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.messages import ObservationSet, PatchEvent, Pose
from navpatch.shared.service import Rejected, Service
from navpatch.shared.topics import T

from .config import PatchConfig
from .core import PatchCore, StampOutOfOrder
from .passage import StaticBlocked
from .persist import load_snapshot, save_snapshot

log = logging.getLogger(__name__)


class PatchNode(Service):
    name = "patches"

    def __init__(
        self, bus: Bus, keys: Keys, config: PatchConfig, static: StaticBlocked | None = None, **kw
    ):
        super().__init__(bus, keys, **kw)
        self.snapshot_path = config.snapshot_path
        path = self.snapshot_path
        restored = load_snapshot(path, config, static) if path else None
        self.core = restored or PatchCore(config, static)
        self.restored = restored is not None
        if restored is not None:
            self.last_stamp = restored.newest_stamp
            n = len(restored.active_patches())
            log.info(
                "patches restored from %s: %d instances, %d patches, newest stamp %s",
                self.snapshot_path,
                len(restored.tracks),
                n,
                self.last_stamp,
            )
        self.events = self.output_topic(T.patch_events)
        self.active = self.output_topic(T.patch_set)
        self.on_topic(T.observations, self.on_observations)
        self.on_topic(T.pose, self.on_pose)

    def on_observations(self, obs: ObservationSet) -> None:
        try:
            events, patch_set = self.core.update(obs)
        except StampOutOfOrder as exc:
            raise Rejected("stamp_out_of_order", str(exc)) from None
        self.last_stamp = obs.stamp
        self._save()
        self._publish(events)
        patch_set.image_seq = obs.image_seq
        self.active.put(patch_set)

    def on_pose(self, pose: Pose) -> None:
        if self.last_stamp is not None and pose.stamp <= self.last_stamp:
            return  # the sensor clock has not moved past what was processed
        try:
            events = self.core.tick(pose.stamp)
        except StampOutOfOrder as exc:
            raise Rejected("stamp_out_of_order", str(exc)) from None
        if events:
            self.last_stamp = pose.stamp
            patch_set = self.core.patch_set(pose.stamp)
            self._save()
            self._publish(events)
            self.active.put(patch_set)

    async def on_start(self) -> None:
        if self.restored and self.last_stamp is not None:
            self.active.put(self.core.patch_set(self.last_stamp))
            self._save()

    def _save(self) -> None:
        """Snapshot before publishing: what fusion saw is never newer than what a restart has."""
        if self.snapshot_path:
            save_snapshot(self.core, self.snapshot_path)

    def _publish(self, events: list[PatchEvent]) -> None:
        for ev in events:
            self.events.put(ev)

    def extra_counters(self) -> dict[str, int]:
        return dict(self.core.counters)
