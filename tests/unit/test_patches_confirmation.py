"""Confirmation from agreeing samples, truncated views and REMOVE unions (issue 9, rules 2-4).

Over 300 lines because each confirmation rule gets its own hand-worked sequences.

Regions are blocks of 0.05 m cells (``box(i0, j0, w, h)``); ``R`` is a 10 x 10 block, i 0..9.
Numbers in the comments are worked by hand from the defaults: window 1.5 s, spacing 0.20 s,
E_min 1.0, cell support 0.5 * E, replace at 0.20 m / 50 % / IoU 0.35; agreement is IoU > 0 or a
centroid distance < 0.20 m. Observations have q 0.6 unless said, so two samples give E 1.2.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from navpatch.services.patches.config import PatchConfig
from navpatch.services.patches.confirm import agrees, confirm, is_truncated
from navpatch.services.patches.core import PatchCore
from navpatch.services.patches.evidence import EvidenceWindow, Sample
from navpatch.shared.grid import Region
from navpatch.shared.messages import (
    InstanceObservation,
    ModalityObservation,
    ObservationSet,
    RegionMsg,
)
from navpatch.shared.schemas import Action, Modality, PatchEventKind

RES = 0.05
COMMIT, REPLACE = PatchEventKind.COMMIT, PatchEventKind.REPLACE
CFG = PatchConfig()


def box(i0: int, j0: int, w: int = 10, h: int = 10) -> Region:
    """The w x h block of lattice cells whose lower corner is cell (i0, j0)."""
    ii, jj = np.meshgrid(np.arange(i0, i0 + w), np.arange(j0, j0 + h), indexing="ij")
    return Region.from_cells(np.stack([ii.ravel(), jj.ravel()], axis=1), RES)


R = box(0, 0)


def modality(truncated: bool) -> ModalityObservation:
    """A LiDAR modality whose mask has 100 pixels, 10 of them in the border band if truncated."""
    return ModalityObservation(
        modality=Modality.LIDAR,
        n_tot_px=100,
        n_int_px=90 if truncated else 100,
        n_cand=16,
        n_clu=16,
        q_bnd=0.9,
        q_pts=1.0,
        q_clu=1.0,
        q=0.6,
        passed=True,
    )


def obs(
    region: Region,
    q: float = 0.6,
    *,
    truncated: bool = False,
    action: Action = Action.ADD,
    anchor: tuple[float, float] | None = None,
) -> InstanceObservation:
    msg = RegionMsg.from_region(region)
    return InstanceObservation(
        detection_index=0,
        category="curtain" if action is Action.REMOVE else "cone",
        phrase="thing",
        action=action,
        score=0.9,
        modalities=[modality(truncated)],
        admitted=True,
        region=msg,
        candidate_region=msg,
        weight=q,
        anchor_xy=anchor,
    )


def frame(stamp: float, *observations: InstanceObservation) -> ObservationSet:
    return ObservationSet(
        stamp=stamp, frame_id="map", image_seq=0, robot_xy=(0.0, 0.0), observations=observations
    )


def run(core: PatchCore, *frames: ObservationSet):
    """Feed frames; (kind, revision, stamp, reason) of every event."""
    out = []
    for f in frames:
        events, _ = core.update(f)
        out += [(e.kind, e.patch.revision, e.stamp, e.reason) for e in events]
    return out


def patch_region(core: PatchCore) -> Region:
    (patch,) = core.active_patches()
    return patch.region.to_region()


def committed(config: PatchConfig = CFG, region: Region = R, **kw) -> PatchCore:
    # q 0.6 at 0.0 and 0.25: E 1.2 -> COMMIT at 0.25 with ``region``
    core = PatchCore(config)
    events = run(core, frame(0.0, obs(region, **kw)), frame(0.25, obs(region, **kw)))
    assert [e[:3] for e in events] == [(COMMIT, 0, 0.25)]
    return core


# rule 2: agreement ---------------------------------------------------------------------------


def test_agreement_by_overlap_or_centroid():
    a = box(0, 0, 2, 2)  # centroid x 0.05
    assert agrees(a, box(1, 1, 2, 2), CFG)  # overlap (one cell)
    assert agrees(a, box(3, 0, 2, 2), CFG)  # disjoint, centroids 0.05 and 0.20: 0.15 < 0.20
    assert not agrees(a, box(4, 0, 2, 2), CFG)  # centroid 0.25: exactly 0.20 apart


def test_confirming_set_is_the_samples_agreeing_with_the_newest():
    # window A (0.0), B (0.25), A (0.5), q 0.6; A = i 0..3, B = i 12..13 (centroids 0.10 and
    # 0.65 m: no agreement). Offering B: only B agrees with B, E 0.6 -> nothing; offering A
    # again: {A, A}, E 1.2 -> A, and B stays in the window.
    a, b = box(0, 0, 4, 10), box(12, 0, 2, 10)
    window, found = confirm(EvidenceWindow((Sample(0.0, a, 0.6),)), Sample(0.25, b, 0.6), CFG)
    assert found is None and window.evidence == pytest.approx(1.2)
    window, found = confirm(window, Sample(0.5, a, 0.6), CFG)
    assert [s.stamp for s in found.samples] == [0.0, 0.5] and found.region.same_cells(a)
    assert [s.stamp for s in window.samples] == [0.0, 0.25, 0.5]


def test_partial_view_and_wall_blob_no_longer_confirm_a_replace():
    # committed R. P = i 0..3 (area change 60 %: different), W = i 12..13 (20 cells, 0.15 m
    # from R's last column: associates by proximity; 0.55 m from P's centroid, no overlap).
    # Old rule at 1.25: E 1.2, support 0.6 on every P and W cell >= 0.6 -> REPLACE with
    # P + W = 40 + 20 = 60 cells. New: {W} has E 0.6 -> nothing; at 1.5 {P, P}: E 1.2 -> P.
    p, w = box(0, 0, 4, 10), box(12, 0, 2, 10)
    frames = [frame(1.0, obs(p)), frame(1.25, obs(w)), frame(1.5, obs(p))]
    core = committed()
    assert [e[:3] for e in run(core, *frames)] == [(REPLACE, 1, 1.5)]
    assert patch_region(core).same_cells(p)

    old = committed(CFG.model_copy(update={"confirm_agreeing_only": False}))
    assert [e[:3] for e in run(old, *frames[:2])] == [(REPLACE, 1, 1.25)]
    assert patch_region(old).same_cells(p.union(w)) and len(patch_region(old)) == 60


def test_disagreeing_sample_stays_in_the_window():
    # P (1.0), W (1.25), W (1.5): at 1.5 the confirming set is {W (1.25), W (1.5)}, E 1.2
    p, w = box(0, 0, 4, 10), box(12, 0, 2, 10)
    core = committed()
    assert [e[:3] for e in run(core, frame(1.0, obs(p)), frame(1.25, obs(w)))] == []
    assert [e[:3] for e in run(core, frame(1.5, obs(w)))] == [(REPLACE, 1, 1.5)]
    assert patch_region(core).same_cells(w)


def test_commit_needs_agreeing_samples_too():
    # A = i 0..3, B = i 7..10 (4 x 4 each): centroids 0.10 and 0.45, 0.35 m apart: B associates
    # by centroid (<= 0.50) but does not agree. Old rule: at 0.25 E 1.2, every cell 0.6 -> COMMIT
    # A + B (32 cells). New: at 0.5 A again, {A, A} E 1.2 -> COMMIT A (16 cells), anchored on
    # A's anchors (0.1, 0.1) only, not B's (0.45, 0.1).
    a, b = box(0, 0, 4, 4), box(7, 0, 4, 4)
    fa = lambda t: frame(t, obs(a, anchor=(0.1, 0.1)))  # noqa: E731
    frames = [fa(0.0), frame(0.25, obs(b, anchor=(0.45, 0.1))), fa(0.5)]
    core = PatchCore()
    assert [e[:3] for e in run(core, *frames)] == [(COMMIT, 0, 0.5)]
    assert patch_region(core).same_cells(a)
    assert core.active_patches()[0].anchor_xy == pytest.approx((0.1, 0.1))
    old = PatchCore(CFG.model_copy(update={"confirm_agreeing_only": False}))
    assert [e[:3] for e in run(old, *frames)] == [(COMMIT, 0, 0.25)]
    assert len(patch_region(old)) == 32


# rule 3: a truncated view never shrinks a patch ----------------------------------------------


def test_truncation_is_read_from_the_border_counts():
    assert is_truncated(obs(R, truncated=True)) and not is_truncated(obs(R))
    assert not is_truncated(obs(R).model_copy(update={"modalities": []}))


def test_truncated_partial_view_holds_the_patch():
    # committed R; a border-cut view P = i 0..3 twice: confirmed P, union P + R = R -> nothing
    # is written; the lifetime is still refreshed. Without the rule: REPLACE with P (40 cells).
    p = box(0, 0, 4, 10)
    frames = [frame(1.0, obs(p, truncated=True)), frame(1.25, obs(p, truncated=True))]
    core = committed()
    assert run(core, *frames) == []
    assert patch_region(core).same_cells(R)
    assert core.active_patches()[0].expires_at == pytest.approx(21.25)
    assert core.counters.observations_changed == 1  # the COMMIT only
    old = committed(CFG.model_copy(update={"truncated_never_shrinks": False}))
    assert [e[:3] for e in run(old, *frames)] == [(REPLACE, 1, 1.25)]
    assert len(patch_region(old)) == 40


def test_truncated_view_can_grow_the_patch_and_keeps_its_anchor():
    # committed R (anchor (0.25, 0.25), the fallback centroid). T = i 5..14: IoU 50 / 150 =
    # 0.33 < 0.35 -> different. Confirmed T is joined with R: i 0..14, 150 cells; the anchor
    # stays the patch's, not T's (0.5, 0.25).
    t = box(5, 0)
    core = committed()
    frames = [frame(1.0, obs(t, truncated=True, anchor=(0.5, 0.25)))]
    frames += [frame(1.25, obs(t, truncated=True, anchor=(0.5, 0.25)))]
    assert run(core, *frames) == [(REPLACE, 1, 1.25, "replacement_grown_truncated")]
    assert patch_region(core).same_cells(box(0, 0, 15, 10))
    assert core.active_patches()[0].anchor_xy == pytest.approx((0.25, 0.25))


def test_one_truncated_sample_in_the_set_suffices_until_it_slides_out():
    # P truncated at 1.0, P whole at 1.25 and 1.5: each confirmation holds the truncated 1.0
    # sample -> union = R -> hold. At 2.6 the window keeps samples >= 1.1: 1.25, 1.5, 2.6, none
    # truncated, E 1.8 -> REPLACE with P.
    p = box(0, 0, 4, 10)
    core = committed()
    head = [frame(1.0, obs(p, truncated=True)), frame(1.25, obs(p)), frame(1.5, obs(p))]
    assert run(core, *head) == []
    assert [e[:3] for e in run(core, frame(2.6, obs(p)))] == [(REPLACE, 1, 2.6)]
    assert patch_region(core).same_cells(p)


def test_truncated_flag_survives_a_snapshot():
    # a pending truncated sample, snapshot, restore: the twin also holds at 1.25
    p = box(0, 0, 4, 10)
    core = committed()
    run(core, frame(1.0, obs(p, truncated=True)))
    data = json.loads(json.dumps(core.snapshot()))
    assert data["tracks"][0]["replacement"][0]["truncated"] is True
    twin = PatchCore.restore(data)
    assert twin.tracks[1].replacement.samples[0].truncated
    assert run(twin, frame(1.25, obs(p))) == [] and patch_region(twin).same_cells(R)
    # an older snapshot, without the field (nor the new configuration fields), loads as not
    # truncated under the default configuration: the twin shrinks to P
    for track in data["tracks"]:
        for s in track["window"] + track["replacement"]:
            del s["truncated"]
    for key in (
        "confirm_agreeing_only",
        "truncated_never_shrinks",
        "remove_replace_keeps_cells",
        "temporal_only_weight",
    ):
        del data["config"][key]
    old = PatchCore.restore(data)
    assert [e[:3] for e in run(old, frame(1.25, obs(p)))] == [(REPLACE, 1, 1.25)]


# rule 4: a REMOVE patch keeps its cells while its object is still there ------------------------


C1 = box(0, 0, 10, 4)  # curtain seen from one side: i 0..9, j 0..3, 40 cells
C2 = box(6, 0, 10, 4)  # from another viewpoint: i 6..15; overlap i 6..9 = 16 cells


def remove(region: Region, **kw) -> InstanceObservation:
    return obs(region, action=Action.REMOVE, **kw)


def test_remove_replacement_overlapping_the_patch_is_joined():
    # C2 against C1: IoU 16 / 64 = 0.25 < 0.35 -> different; confirmed C2 at 1.25 is joined with
    # C1: i 0..15, 64 cells; the anchor is the confirming samples' (0.55, 0.1).
    core = committed(region=C1, action=Action.REMOVE)
    f = [frame(t, remove(C2, anchor=(0.55, 0.1))) for t in (1.0, 1.25)]
    assert run(core, *f) == [(REPLACE, 1, 1.25, "replacement_grown_remove")]
    assert patch_region(core).same_cells(box(0, 0, 16, 4))
    assert core.active_patches()[0].anchor_xy == pytest.approx((0.55, 0.1))
    # without the rule C2 replaces C1 and re-blocks i 0..5
    old = committed(
        CFG.model_copy(update={"remove_replace_keeps_cells": False}), C1, action=Action.REMOVE
    )
    assert [e[:3] for e in run(old, *f)] == [(REPLACE, 1, 1.25)]
    assert patch_region(old).same_cells(C2)


def test_remove_union_adding_nothing_is_a_hold():
    # patch U = i 0..15 (64 cells). S = i 0..3 (16 cells): area change 75 % -> different, but
    # S lies inside U, so the union is U: nothing is written
    core = committed(region=C1, action=Action.REMOVE)
    run(core, *[frame(t, remove(C2)) for t in (1.0, 1.25)])
    s = box(0, 0, 4, 4)
    assert run(core, frame(2.0, remove(s)), frame(2.25, remove(s))) == []
    assert patch_region(core).same_cells(box(0, 0, 16, 4))


def test_remove_replacement_disjoint_from_the_patch_replaces_it():
    # the curtain moved: D = i 18..21 (0.15 m from C1 + C2's last column i 15: associates by
    # proximity), disjoint from the patch -> replaced outright
    core = committed(region=C1, action=Action.REMOVE)
    run(core, *[frame(t, remove(C2)) for t in (1.0, 1.25)])
    d = box(18, 0, 4, 4)
    events = run(core, frame(2.0, remove(d)), frame(2.25, remove(d)))
    assert events == [(REPLACE, 2, 2.25, "replacement_confirmed")]
    assert patch_region(core).same_cells(d)


def test_add_patch_is_replaced_as_before():
    # the same regions as an ADD instance: C2 replaces C1 outright
    core = committed(region=C1)
    assert [e[:3] for e in run(core, *[frame(t, obs(C2)) for t in (1.0, 1.25)])] == [
        (REPLACE, 1, 1.25)
    ]
    assert patch_region(core).same_cells(C2)
