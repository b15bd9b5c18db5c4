"""The patch stage's pure core: observation sets in, patch events and the active patch set out.

One ``update`` per ``ObservationSet`` reads like the paper's cross frame patch maintenance:

1. expire: REVOKE every patch whose lifetime ran out by the set's stamp, and forget uncommitted
   candidate instances idle for ``instance_timeout_s`` (ours);
2. intake: the strategy says what each observation contributes (accepted, quality-rejected,
   ignored when it has no region);
3. associate: one to one with the existing instances of the same category;
4. update: an accepted observation is a valid update of its instance (a new instance when it
   matched none): it refreshes the lifetime, and the strategy decides COMMIT or REPLACE. A
   quality-rejected observation that associates is counted and changes nothing.

A patch's stamps: ``committed_at`` is its COMMIT (kept across REPLACE, like the instance id),
``updated_at`` its last valid update, ``expires_at = updated_at + lifetime_s``, ``revision`` the
number of REPLACEs. A revoked instance is dropped; a later observation starts a new instance.

Time is the sensor stamp of the messages. ``tick`` expires on time alone (the node calls it on
pose messages, so patches are revoked when no observation arrives); ticks have their own
order check, because the pose stream runs ahead of observation sets by the detection latency.
"""

from __future__ import annotations

from typing import Any

from navpatch.shared.messages import (
    InstanceObservation,
    ObservationSet,
    Patch,
    PatchEvent,
    PatchSet,
    RegionMsg,
)
from navpatch.shared.schemas import PatchEventKind

from .association import Query, Reference, associate
from .config import TOLERANCE, PatchConfig
from .confirm import is_truncated
from .counters import PatchCounters
from .evidence import Sample
from .passage import StaticBlocked
from .strategies import Intake, IntakeKind, make_strategy
from .track import PatchState, Track

MAP_FRAME = "map"
ACCEPTED = IntakeKind.ACCEPTED
SNAPSHOT_VERSION = 1


class PatchError(ValueError):
    """An input the core refuses; ``reason`` is a short tag the node counts."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


class StampOutOfOrder(PatchError):
    """A stamp older than the newest one already processed on the same input."""

    def __init__(self, detail: str = ""):
        super().__init__("stamp_out_of_order", detail)


class PatchCore:
    """Instances, their evidence and patches, updated by observation sets in stamp order."""

    def __init__(self, config: PatchConfig | None = None, static: StaticBlocked | None = None):
        self.config = config or PatchConfig()
        self.strategy = make_strategy(self.config.strategy, self.config, static)
        self.tracks: dict[int, Track] = {}
        self.counters = PatchCounters()
        self._next_id = 1
        self._seq = 0
        self._newest_update: float | None = None
        self._newest_tick: float | None = None

    # inputs ----------------------------------------------------------------------------------

    def update(self, obs_set: ObservationSet) -> tuple[list[PatchEvent], PatchSet]:
        """Process one observation set; its events (REVOKEs first) and the active patch set."""
        stamp = float(obs_set.stamp)
        _check_order(stamp, self._newest_update, "observation set")
        self._newest_update = stamp
        # expire
        events = self._expire(stamp)
        # intake
        self.strategy.begin_frame(obs_set)
        observations = obs_set.observations
        intakes = [self.strategy.intake(obs) for obs in observations]
        usable = [i for i, it in enumerate(intakes) if it.kind is not IntakeKind.IGNORED]
        self.counters.observations_ignored += len(observations) - len(usable)
        # associate
        queries = [
            Query(observations[i].category, intakes[i].region, intakes[i].kind is ACCEPTED)
            for i in usable
        ]
        references = [
            Reference(t.instance_id, t.category, t.reference_region) for t in self.tracks.values()
        ]
        matches = associate(queries, references, self.config)
        matched = {usable[q]: m.instance_id for q, m in matches.items()}
        # update
        for i in usable:
            obs, intake = observations[i], intakes[i]
            if intake.kind is not ACCEPTED:
                if i in matched:
                    self.counters.quality_rejected_associated += 1
                else:
                    self.counters.quality_rejected_unmatched += 1
                continue
            track = self.tracks[matched[i]] if i in matched else self._new_track(obs, intake, stamp)
            event = self._valid_update(track, obs, intake, stamp)
            if event is not None:
                events.append(event)
        for iid, reason in self.strategy.settle(self.tracks, stamp):  # plus: conflicts
            events.append(self._revoke(iid, stamp, reason))
        return events, self.patch_set(stamp, obs_set.image_seq)

    def tick(self, stamp: float) -> list[PatchEvent]:
        """Expire on time alone: REVOKE every patch whose lifetime ran out by ``stamp``."""
        stamp = float(stamp)
        _check_order(stamp, self._newest_tick, "tick")
        self._newest_tick = stamp
        return self._expire(stamp)

    # outputs ---------------------------------------------------------------------------------

    @property
    def newest_stamp(self) -> float | None:
        """The newest stamp processed, observation set or tick (None before any)."""
        stamps = [s for s in (self._newest_update, self._newest_tick) if s is not None]
        return max(stamps) if stamps else None

    def active_patches(self) -> list[Patch]:
        """The committed patches, by instance id."""
        return [_patch_msg(t) for _, t in sorted(self.tracks.items()) if t.patch is not None]

    def patch_set(self, stamp: float, image_seq: int = -1) -> PatchSet:
        """The active patch set at ``stamp``; each call takes the next sequence number.

        ``image_seq`` names the frame whose observations led to it (-1: a clock-only update).
        """
        msg = PatchSet(
            stamp=stamp,
            frame_id=MAP_FRAME,
            seq=self._seq,
            strategy=self.strategy.name,
            image_seq=image_seq,
            patches=self.active_patches(),
        )
        self._seq += 1
        return msg

    # steps -----------------------------------------------------------------------------------

    def _expire(self, stamp: float) -> list[PatchEvent]:
        events = []
        for iid in sorted(self.tracks):
            track = self.tracks[iid]
            if track.patch is not None:
                if stamp >= track.patch.expires_at - TOLERANCE:
                    events.append(self._revoke(iid, stamp, "lifetime_expired"))
            elif stamp - track.last_accepted_at >= self.config.instance_timeout_s - TOLERANCE:
                self.counters.candidates_forgotten += 1
                del self.tracks[iid]
        return events

    def _revoke(self, iid: int, stamp: float, reason: str) -> PatchEvent:
        event = _event(stamp, PatchEventKind.REVOKE, self.tracks.pop(iid), reason)
        self.counters.revokes += 1
        return event

    def _new_track(self, obs: InstanceObservation, intake: Intake, stamp: float) -> Track:
        track = Track(
            self._next_id, obs.category, obs.action, obs.mode, obs.extent, intake.region, stamp
        )
        self.tracks[track.instance_id] = track
        self._next_id += 1
        self.counters.instances_created += 1
        return track

    def _valid_update(
        self, track: Track, obs: InstanceObservation, intake: Intake, stamp: float
    ) -> PatchEvent | None:
        """Route an accepted observation: refresh the instance, then COMMIT or REPLACE if due."""
        self.counters.observations_routed += 1
        track.action, track.mode, track.extent = obs.action, obs.mode, obs.extent
        track.last_region, track.last_accepted_at = intake.region, stamp
        anchor = None if obs.anchor_xy is None else tuple(map(float, obs.anchor_xy))
        sample = Sample(stamp, intake.region, intake.weight, anchor, is_truncated(obs))
        change = self.strategy.advance(track, sample)

        expires_at = stamp + self.strategy.lifetime_s(track)
        if track.patch is not None:  # every valid update refreshes the lifetime
            track.patch.updated_at, track.patch.expires_at = stamp, expires_at
        if change is None:
            return None
        if change.kind is PatchEventKind.COMMIT:
            track.patch = PatchState(
                change.region,
                change.anchor_xy,
                obs.action,
                obs.mode,
                obs.extent,
                committed_at=stamp,
                updated_at=stamp,
                expires_at=expires_at,
            )
            self.counters.commits += 1
        else:
            patch = track.patch
            patch.region, patch.anchor_xy = change.region, change.anchor_xy
            patch.action, patch.mode, patch.extent = obs.action, obs.mode, obs.extent
            patch.revision += 1
            self.counters.replaces += 1
        self.counters.observations_changed += 1
        return _event(stamp, change.kind, track, change.reason)

    # persistence -----------------------------------------------------------------------------

    def snapshot(self) -> dict[str, Any]:
        """The whole state as plain data (JSON-compatible), for ``restore``."""
        return {
            "version": SNAPSHOT_VERSION,
            "config": self.config.model_dump(),
            "next_id": self._next_id,
            "seq": self._seq,
            "newest_update": self._newest_update,
            "newest_tick": self._newest_tick,
            "counters": self.counters.as_dict(),
            "tracks": [t.to_data() for _, t in sorted(self.tracks.items())],
        }

    @classmethod
    def restore(cls, data: dict[str, Any], static: StaticBlocked | None = None) -> PatchCore:
        """A core in the state a ``snapshot`` recorded (``static``: as for the constructor)."""
        if data.get("version") != SNAPSHOT_VERSION:
            raise PatchError("snapshot_version", f"expected {SNAPSHOT_VERSION}")
        core = cls(PatchConfig(**data["config"]), static)
        core._next_id, core._seq = int(data["next_id"]), int(data["seq"])
        core._newest_update, core._newest_tick = data["newest_update"], data["newest_tick"]
        core.counters = PatchCounters(**data["counters"])
        for t in data["tracks"]:
            track = Track.from_data(t)
            core.tracks[track.instance_id] = track
        return core


# helpers ------------------------------------------------------------------------------------


def _check_order(stamp: float, newest: float | None, what: str) -> None:
    if newest is not None and stamp < newest:
        raise StampOutOfOrder(f"{what} stamp {stamp} < newest {newest}")


def _patch_msg(track: Track) -> Patch:
    p = track.patch
    return Patch(
        instance_id=track.instance_id,
        category=track.category,
        action=p.action,
        mode=p.mode,
        extent=p.extent,
        region=RegionMsg.from_region(p.region),
        anchor_xy=p.anchor_xy,
        committed_at=p.committed_at,
        updated_at=p.updated_at,
        expires_at=p.expires_at,
        revision=p.revision,
    )


def _event(stamp: float, kind: PatchEventKind, track: Track, reason: str) -> PatchEvent:
    return PatchEvent(
        stamp=stamp, frame_id=MAP_FRAME, kind=kind, patch=_patch_msg(track), reason=reason
    )
