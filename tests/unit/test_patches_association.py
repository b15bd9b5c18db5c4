"""Association tiers, their boundaries and the one-to-one assignment within a frame."""

from __future__ import annotations

import numpy as np

from navpatch.services.patches.association import (
    MatchTier,
    Query,
    Reference,
    associate,
    match_tier,
)
from navpatch.services.patches.config import PatchConfig
from navpatch.shared.grid import Region

RES = 0.05
CFG = PatchConfig()


def box(i0: int, j0: int, w: int, h: int) -> Region:
    """The w x h block of lattice cells whose lower corner is cell (i0, j0)."""
    ii, jj = np.meshgrid(np.arange(i0, i0 + w), np.arange(j0, j0 + h), indexing="ij")
    return Region.from_cells(np.stack([ii.ravel(), jj.ravel()], axis=1), RES)


def test_overlap_tier_reports_iou():
    # 4x4 and the same shifted by 2 cells: 8 shared of 24 -> IoU 1/3.
    tier, value = match_tier(box(0, 0, 4, 4), box(2, 0, 4, 4), CFG)
    assert tier is MatchTier.OVERLAP and abs(value - 1 / 3) < 1e-12


def test_centroid_boundary_050_m():
    # single cells 10 cells apart: centroid distance exactly 0.50 m -> match; 11 cells: 0.55 m,
    # and the minimum distance is 0.55 m > 0.15 m too -> no match.
    tier, value = match_tier(box(0, 0, 1, 1), box(10, 0, 1, 1), CFG)
    assert tier is MatchTier.CENTROID and abs(value - 0.5) < 1e-9
    assert match_tier(box(0, 0, 1, 1), box(11, 0, 1, 1), CFG) is None


def test_min_distance_boundary_015_m():
    # Two 30-cell rows (1.5 m long) end to end. Gap of 3 cells between the closest centres:
    # min distance 0.15 m -> match; centroids are 33 cells = 1.65 m apart (> 0.50 m).
    a = box(0, 0, 30, 1)
    tier, value = match_tier(a, box(32, 0, 30, 1), CFG)
    assert tier is MatchTier.PROXIMITY and abs(value - 0.15) < 1e-9
    # one cell farther: 0.20 m -> no match.
    assert match_tier(a, box(33, 0, 30, 1), CFG) is None


def test_diagonal_proximity_uses_cell_centres():
    # closest centres (29, 0) and (31, 2): hypot(2, 2) * 0.05 = 0.1414 m <= 0.15 m.
    tier, value = match_tier(box(0, 0, 30, 1), box(31, 2, 30, 1), CFG)
    assert tier is MatchTier.PROXIMITY and abs(value - np.hypot(0.1, 0.1)) < 1e-9


def test_thresholds_are_configurable():
    cfg = PatchConfig(association_centroid_m=0.30, association_min_distance_m=0.05)
    assert match_tier(box(0, 0, 1, 1), box(10, 0, 1, 1), cfg) is None
    # adjacent rows: closest centres 0.05 m apart -> still a match at 0.05 m
    assert match_tier(box(0, 0, 30, 1), box(30, 0, 30, 1), cfg)[0] is MatchTier.PROXIMITY
    assert match_tier(box(0, 0, 30, 1), box(31, 0, 30, 1), cfg) is None


def test_different_resolution_never_matches():
    fine = Region.from_cells(np.array([[0, 0]]), 0.025)
    assert match_tier(box(0, 0, 2, 2), fine, CFG) is None


def test_overlap_beats_closer_centroid():
    # Query overlaps A by one column (IoU 4/28 = 0.14) but its centroid is 0.05 m from B's,
    # which does not overlap it: the overlap tier wins regardless of distance.
    query = box(0, 0, 4, 4)
    refs = [Reference(1, "cone", box(3, 0, 4, 4)), Reference(2, "cone", box(0, 4, 4, 1))]
    centroid_b = query.centroid_distance_m(refs[1].region)
    assert centroid_b < query.centroid_distance_m(refs[0].region)
    match = associate([Query("cone", query)], refs, CFG)[0]
    assert (match.instance_id, match.tier) == (1, MatchTier.OVERLAP)


def test_highest_iou_wins_within_tier():
    query = box(0, 0, 4, 4)
    refs = [Reference(1, "cone", box(2, 0, 4, 4)), Reference(2, "cone", box(1, 0, 4, 4))]
    assert associate([Query("cone", query)], refs, CFG)[0].instance_id == 2


def test_smallest_centroid_distance_wins_within_tier():
    refs = [Reference(1, "cone", box(9, 0, 1, 1)), Reference(2, "cone", box(0, 6, 1, 1))]
    # distances 0.45 m and 0.30 m
    assert associate([Query("cone", box(0, 0, 1, 1))], refs, CFG)[0].instance_id == 2


def test_different_category_never_matches():
    r = box(0, 0, 4, 4)
    assert associate([Query("cable", r)], [Reference(1, "cone", r)], CFG) == {}


def test_one_to_one_within_a_frame():
    # Both detections overlap instance 1; the one with the higher IoU (identical cells) gets it,
    # the other is left unmatched (it will be a new instance) even though it overlaps too.
    refs = [Reference(1, "cone", box(0, 0, 4, 4))]
    queries = [Query("cone", box(2, 0, 4, 4)), Query("cone", box(0, 0, 4, 4))]
    matches = associate(queries, refs, CFG)
    assert list(matches) == [1] and matches[1].instance_id == 1


def test_greedy_assignment_gives_each_query_its_best_free_instance():
    # q0 overlaps only instance 1; q1 overlaps 1 better than 2 but 1 goes to the strongest pair
    # (q0, 1: IoU 1) -> q1 falls back to instance 2.
    refs = [Reference(1, "cone", box(0, 0, 4, 4)), Reference(2, "cone", box(4, 0, 4, 4))]
    queries = [Query("cone", box(0, 0, 4, 4)), Query("cone", box(1, 0, 4, 4))]
    matches = associate(queries, refs, CFG)
    assert matches[0].instance_id == 1 and matches[1].instance_id == 2


def test_accepted_observation_served_before_rejected():
    # The rejected query has IoU 1 with the instance, the accepted one 1/3; with
    # association_accepted_first (ours) the accepted one takes the instance.
    refs = [Reference(1, "cone", box(0, 0, 4, 4))]
    queries = [Query("cone", box(0, 0, 4, 4), accepted=False), Query("cone", box(2, 0, 4, 4))]
    assert associate(queries, refs, CFG)[1].instance_id == 1
    plain = PatchConfig(association_accepted_first=False)
    assert associate(queries, refs, plain)[0].instance_id == 1
