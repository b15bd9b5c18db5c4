"""The four patch-update strategies through ``PatchCore``, on scripted observation sequences.

Over 300 lines because each strategy runs the same scripted sequences, worked by hand.

Regions are blocks of 0.05 m cells; ``R`` is a 10 x 10 block (0.5 m square). Numbers in the
comments are worked by hand from SPEC.md's defaults: window 1.5 s, spacing 0.20 s, E_min 1.0,
cell support 0.5 * E, replace at 0.20 m / 50 % / IoU 0.35, lifetime 20 s.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydantic import ValidationError

from navpatch.services.patches.config import PatchConfig
from navpatch.services.patches.core import PatchCore, StampOutOfOrder
from navpatch.services.patches.strategies import STRATEGIES, make_strategy
from navpatch.shared.grid import Region
from navpatch.shared.messages import InstanceObservation, ObservationSet, RegionMsg
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel, PatchEventKind

RES = 0.05
COMMIT, REPLACE, REVOKE = PatchEventKind.COMMIT, PatchEventKind.REPLACE, PatchEventKind.REVOKE


def box(i0: int, j0: int, w: int = 10, h: int = 10) -> Region:
    """The w x h block of lattice cells whose lower corner is cell (i0, j0)."""
    ii, jj = np.meshgrid(np.arange(i0, i0 + w), np.arange(j0, j0 + h), indexing="ij")
    return Region.from_cells(np.stack([ii.ravel(), jj.ravel()], axis=1), RES)


R = box(0, 0)


def obs(
    region: Region,
    q: float = 0.45,
    *,
    admitted: bool = True,
    candidate: Region | None = None,
    category: str = "cone",
    anchor: tuple[float, float] | None = None,
    **labels,
) -> InstanceObservation:
    """An observation as geometry makes it: a rejected one has only its candidate region."""
    cand = candidate if candidate is not None else region
    return InstanceObservation(
        detection_index=0,
        category=category,
        phrase=category,
        action=labels.pop("action", Action.ADD),
        score=0.9,
        modalities=[],
        admitted=admitted,
        region=RegionMsg.from_region(region) if admitted else None,
        candidate_region=RegionMsg.from_region(cand),
        weight=q if admitted else 0.0,
        anchor_xy=anchor,
        **labels,
    )


def frame(stamp: float, *observations: InstanceObservation) -> ObservationSet:
    return ObservationSet(
        stamp=stamp,
        frame_id="map",
        image_seq=0,
        robot_xy=(0.0, 0.0),
        observations=list(observations),
    )


def run(core: PatchCore, *frames: ObservationSet):
    """Feed frames; the list of (kind, instance id, revision, stamp) of every event."""
    out = []
    for f in frames:
        events, _ = core.update(f)
        out += [(e.kind, e.patch.instance_id, e.patch.revision, e.stamp) for e in events]
    return out


def region_of(patch) -> Region:
    return patch.region.to_region()


def committed_navpatch() -> PatchCore:
    # q = 0.45 at 0.25 s spacing: E = 0.45, 0.90, 1.35 -> COMMIT at 0.5 s.
    core = PatchCore(PatchConfig())
    assert run(core, frame(0.0, obs(R)), frame(0.25, obs(R)), frame(0.5, obs(R))) == [
        (COMMIT, 1, 0, 0.5)
    ]
    return core


# configuration and registry ---------------------------------------------------------------


def test_registry_holds_the_four_strategies():
    assert set(STRATEGIES) == {"frame-wise", "quality-only", "temporal-only", "navpatch"}
    assert make_strategy("navpatch", PatchConfig()).name == "navpatch"
    with pytest.raises(ValueError, match="valid strategies: frame-wise"):
        make_strategy("greedy", PatchConfig())


def test_config_rejects_unknown_strategy_naming_valid_ones():
    with pytest.raises(ValidationError, match="quality-only, temporal-only, navpatch"):
        PatchConfig(strategy="framewise")
    with pytest.raises(ValidationError):
        PatchConfig(lifetime=3.0)  # unknown field
    with pytest.raises(ValidationError):
        PatchConfig(instance_timeout_s=1.0)  # shorter than the 1.5 s evidence window


# navpatch -----------------------------------------------------------------------------------


def test_navpatch_commits_at_third_sample():
    core = committed_navpatch()
    (patch,) = core.active_patches()
    assert region_of(patch).same_cells(R)
    assert (patch.committed_at, patch.updated_at, patch.expires_at) == (0.5, 0.5, 20.5)
    # no anchors given: fallback to R's centroid (cell centres 0.025 .. 0.475 -> 0.25)
    assert patch.anchor_xy == pytest.approx((0.25, 0.25))


def test_navpatch_observation_closer_than_spacing_adds_no_evidence():
    # samples at 0.0, 0.25; 0.35 is 0.10 s after the last sample -> no sample, E stays 0.90;
    # 0.45 is 0.20 s after 0.25 -> third sample, E 1.35 -> COMMIT at 0.45.
    core = PatchCore()
    f = [frame(t, obs(R)) for t in (0.0, 0.25, 0.35, 0.45)]
    assert run(core, *f) == [(COMMIT, 1, 0, 0.45)]


def test_navpatch_window_drops_old_samples():
    # samples 0.0 and 1.0 (E 0.90); at 2.0 the 0.0 sample is older than 2.0 - 1.5 -> E 0.90;
    # at 2.25: 1.0 + 2.0 + 2.25 -> E 1.35 -> COMMIT at 2.25.
    core = PatchCore()
    f = [frame(t, obs(R)) for t in (0.0, 1.0, 2.0, 2.25)]
    assert run(core, *f) == [(COMMIT, 1, 0, 2.25)]


def test_navpatch_commits_cell_supported_region_and_weighted_anchor():
    # q 0.6 on cells i 0..3 with anchor (0, 0), q 0.4 on i 2..5 with anchor (1, 2): E = 1.0,
    # support .6 .6 1.0 1.0 .4 .4 -> keep >= 0.5: i 0..3; anchor (0.4, 0.8).
    core = PatchCore()
    events = run(
        core,
        frame(0.0, obs(box(0, 0, 4, 1), 0.6, anchor=(0.0, 0.0))),
        frame(0.2, obs(box(2, 0, 4, 1), 0.4, anchor=(1.0, 2.0))),
    )
    assert events == [(COMMIT, 1, 0, 0.2)]
    (patch,) = core.active_patches()
    assert region_of(patch).cells[:, 0].tolist() == [0, 1, 2, 3]
    assert patch.anchor_xy == pytest.approx((0.4, 0.8))


def test_navpatch_hold_keeps_patch_and_refreshes_lifetime():
    # shifted by one cell: centroid moves 0.05 m, area equal, IoU 90/110 = 0.82 -> hold.
    core = committed_navpatch()
    assert run(core, frame(1.0, obs(box(1, 0))), frame(1.25, obs(box(1, 0)))) == []
    (patch,) = core.active_patches()
    assert region_of(patch).same_cells(R)
    assert (patch.updated_at, patch.expires_at, patch.revision) == (1.25, 21.25, 0)


def test_navpatch_replace_after_evidence_keeps_instance_id():
    # moved 0.4 m (8 cells): IoU 20/180 = 0.11 < 0.35 -> different. The replacement window
    # needs E >= 1.0: 0.45 (1.0), 0.90 (1.25), 1.35 (1.5) -> REPLACE at 1.5, revision 1.
    core = committed_navpatch()
    moved = box(8, 0)
    for t in (1.0, 1.25):
        events, ps = core.update(frame(t, obs(moved)))
        assert events == []
        assert region_of(ps.patches[0]).same_cells(R)  # the old patch stays until then
        assert ps.patches[0].expires_at == t + 20.0  # but each valid update refreshes it
    events, ps = core.update(frame(1.5, obs(moved)))
    assert [(e.kind, e.patch.instance_id, e.patch.revision) for e in events] == [(REPLACE, 1, 1)]
    assert region_of(ps.patches[0]).same_cells(moved)
    assert (ps.patches[0].committed_at, ps.patches[0].updated_at) == (0.5, 1.5)
    # the anchor follows the replacement samples: the centroid of the moved block
    assert ps.patches[0].anchor_xy == pytest.approx((0.65, 0.25))


def test_navpatch_area_change_counts_as_different():
    # 10 x 10 -> 10 x 5: area change 50 % -> different (centroid moves 0.125 m, IoU 0.5).
    core = committed_navpatch()
    f = [frame(t, obs(box(0, 0, 10, 5))) for t in (1.0, 1.25, 1.5)]
    assert run(core, *f) == [(REPLACE, 1, 1, 1.5)]


def test_navpatch_revokes_exactly_lifetime_after_last_valid_update():
    core = committed_navpatch()  # last valid update 0.5 s -> expires 20.5 s
    assert core.tick(20.49) == []
    (event,) = core.tick(20.5)
    assert (event.kind, event.stamp, event.reason) == (REVOKE, 20.5, "lifetime_expired")
    assert event.patch.instance_id == 1
    assert core.active_patches() == [] and core.counters.revokes == 1


def test_update_expires_before_associating():
    # an observation at exactly 20.5 s comes too late: the patch is revoked first, and the
    # observation starts a new instance (id 2).
    core = committed_navpatch()
    events, ps = core.update(frame(20.5, obs(R)))
    assert [(e.kind, e.patch.instance_id) for e in events] == [(REVOKE, 1)]
    assert ps.patches == [] and set(core.tracks) == {2}


def test_quality_rejected_observation_associates_without_effect():
    core = committed_navpatch()
    _, ps = core.update(frame(5.0, obs(R, admitted=False)))
    assert ps.patches[0].expires_at == 20.5  # lifetime not refreshed
    assert core.counters.quality_rejected_associated == 1
    assert core.counters.observations_routed == 3 and core.counters.instances_created == 1
    assert [e.kind for e in core.tick(20.5)] == [REVOKE]


def test_quality_rejected_observation_adds_no_evidence():
    # E: 0.45 (0.0), 0.90 (0.25), rejected at 0.5, 1.35 at 0.75 -> COMMIT at 0.75, not 0.5.
    core = PatchCore()
    f = [frame(0.0, obs(R)), frame(0.25, obs(R)), frame(0.5, obs(R, admitted=False))]
    assert run(core, *f, frame(0.75, obs(R))) == [(COMMIT, 1, 0, 0.75)]


def test_quality_rejected_observation_never_creates_an_instance():
    core = PatchCore()
    assert run(core, frame(0.0, obs(R, admitted=False))) == []
    assert core.tracks == {} and core.counters.quality_rejected_unmatched == 1


def test_observation_without_region_is_ignored():
    core = PatchCore()
    bare = obs(R).model_copy(update={"region": None, "candidate_region": None})
    run(core, frame(0.0, bare))
    assert core.tracks == {} and core.counters.observations_ignored == 1


def test_idle_candidate_is_forgotten():
    # one sample at 0.0, none after: at 3.0 s (instance_timeout_s) the candidate is dropped;
    # the next observation starts instance 2.
    core = PatchCore()
    run(core, frame(0.0, obs(R)))
    assert core.tick(3.0) == [] and core.tracks == {}
    run(core, frame(3.1, obs(R)))
    assert set(core.tracks) == {2} and core.counters.candidates_forgotten == 1


def test_two_detections_in_one_frame_feed_two_instances():
    core = committed_navpatch()
    run(core, frame(1.0, obs(R), obs(box(5, 0))), frame(1.1, obs(R, category="cable")))
    assert set(core.tracks) == {1, 2, 3} and core.counters.instances_created == 3


# frame-wise, quality-only, temporal-only ----------------------------------------------------


def test_frame_wise_commits_first_and_replaces_every_change():
    # candidate regions count with weight 1 and no filter (the observation is not admitted).
    core = PatchCore(PatchConfig(strategy="frame-wise"))
    f = [
        frame(0.0, obs(R, admitted=False)),
        frame(0.1, obs(R, admitted=False)),  # identical cells: a plain refresh
        frame(0.2, obs(box(1, 0), admitted=False)),
        frame(0.3, obs(box(2, 0), admitted=False)),
    ]
    assert run(core, *f) == [(COMMIT, 1, 0, 0.0), (REPLACE, 1, 1, 0.2), (REPLACE, 1, 2, 0.3)]
    c = core.counters
    assert (c.observations_routed, c.observations_changed, c.pur) == (4, 3, 0.75)
    assert core.active_patches()[0].expires_at == pytest.approx(20.3)


def test_frame_wise_uses_candidate_region():
    core = PatchCore(PatchConfig(strategy="frame-wise"))
    run(core, frame(0.0, obs(box(0, 0, 2, 2), candidate=box(0, 0, 4, 2))))
    assert len(region_of(core.active_patches()[0])) == 8


def test_frame_wise_patch_expires_too():
    core = PatchCore(PatchConfig(strategy="frame-wise"))
    run(core, frame(1.0, obs(R)))
    assert [e.kind for e in core.tick(21.0)] == [REVOKE]


def test_quality_only_ignores_non_admitted_and_uses_admitted_region():
    core = PatchCore(PatchConfig(strategy="quality-only"))
    small, big = box(0, 0, 2, 2), box(0, 0, 4, 2)
    f = [
        frame(0.0, obs(R, admitted=False)),
        frame(0.1, obs(small, candidate=big)),
        frame(0.2, obs(box(1, 0, 2, 2), admitted=False, candidate=big)),
        frame(0.3, obs(box(1, 0, 2, 2))),
    ]
    assert run(core, *f) == [(COMMIT, 1, 0, 0.1), (REPLACE, 1, 1, 0.3)]
    assert core.counters.quality_rejected_unmatched == 1
    assert core.counters.quality_rejected_associated == 1


def test_temporal_only_needs_two_agreeing_frames():
    # temporal_only_weight 0.5 (ours), E_min 1.0: every observation weighs 0.5 (any q, admitted
    # or not), so a COMMIT needs two samples >= 0.20 s apart. 0.0: E 0.5. 0.1: too close, not a
    # sample. 0.3: box(1, 0) overlaps R -> E 1.0 -> COMMIT; support 1.0 on the 90 shared cells and
    # 0.5 = 0.5 * E on the 10 + 10 others -> all 110 cells (i 0..10). 0.6: box(8, 0) against
    # i 0..10: IoU 30 / 180 = 0.17 < 0.35 -> replacement window E 0.5; 0.9: E 1.0 -> REPLACE.
    core = PatchCore(PatchConfig(strategy="temporal-only"))
    f = [
        frame(0.0, obs(R, 0.1, admitted=False)),
        frame(0.1, obs(R)),
        frame(0.3, obs(box(1, 0))),
        frame(0.6, obs(box(8, 0))),
        frame(0.9, obs(box(8, 0))),
    ]
    assert run(core, *f) == [(COMMIT, 1, 0, 0.3), (REPLACE, 1, 1, 0.9)]
    assert region_of(core.active_patches()[0]).same_cells(box(8, 0))
    # the hold works as before: a one-cell shift of the patch changes nothing
    assert run(core, frame(1.2, obs(box(9, 0))), frame(1.5, obs(box(9, 0)))) == []


def test_temporal_only_weight_one_commits_on_first_observation():
    # temporal_only_weight 1.0 is SPEC's literal reading: one sample reaches E_min 1.0
    core = PatchCore(PatchConfig(strategy="temporal-only", temporal_only_weight=1.0))
    f = [frame(0.0, obs(R, 0.1, admitted=False)), frame(0.3, obs(box(1, 0)))]
    f += [frame(0.6, obs(box(8, 0)))]
    assert run(core, *f) == [(COMMIT, 1, 0, 0.0), (REPLACE, 1, 1, 0.6)]


# core mechanics ---------------------------------------------------------------------------


def test_stamp_out_of_order_is_rejected():
    core = PatchCore()
    run(core, frame(1.0), frame(1.0))  # equal stamps are fine
    with pytest.raises(StampOutOfOrder) as err:
        core.update(frame(0.9))
    assert err.value.reason == "stamp_out_of_order" and isinstance(err.value, ValueError)
    core.tick(5.0)  # ticks run on their own clock, ahead of observation sets
    run(core, frame(1.2))
    with pytest.raises(StampOutOfOrder):
        core.tick(4.0)


def test_patch_set_fields():
    core = PatchCore()
    _, first = core.update(frame(0.0))
    _, second = core.update(frame(0.1))
    assert (first.seq, second.seq, second.stamp, second.frame_id) == (0, 1, 0.1, "map")
    assert (second.strategy, second.image_seq, core.patch_set(0.2).image_seq) == ("navpatch", 0, -1)
    assert dict(core.counters)["observations_routed"] == 0


def test_snapshot_round_trip_continues_identically():
    ext = {"action": Action.EXTEND, "mode": ExtendMode.AROUND, "extent": ExtentLevel.SMALL}
    head = [
        frame(0.0, obs(R, anchor=(0.2, 0.3)), obs(box(40, 0), 0.6, category="sign", **ext)),
        frame(0.25, obs(R, anchor=(0.3, 0.3))),
        frame(0.5, obs(R, anchor=(0.25, 0.2))),
        frame(1.0, obs(box(8, 0))),  # replacement pending
    ]
    tail = [frame(1.25, obs(box(8, 0)), obs(box(40, 0), 0.6, category="sign", **ext))]
    tail += [frame(1.5, obs(box(8, 0)))]
    core = PatchCore()
    run(core, *head)
    data = json.loads(json.dumps(core.snapshot()))
    twin = PatchCore.restore(data)
    assert twin.snapshot() == data

    def story(c: PatchCore):
        out = []
        for f in tail:
            events, ps = c.update(f)
            for p in [e.patch for e in events] + ps.patches:
                out.append(
                    (
                        p.instance_id,
                        p.action,
                        p.mode,
                        p.revision,
                        p.anchor_xy,
                        p.expires_at,
                        tuple(region_of(p).keys.tolist()),
                    )
                )
            out.append(ps.seq)
        return out, dict(c.counters)

    assert story(core) == story(twin)
    assert [p.mode for p in twin.active_patches()] == [None, ExtendMode.AROUND]
