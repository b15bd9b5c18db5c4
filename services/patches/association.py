"""Association of one frame's observations with persistent object instances.

SPEC.md (association row, ours): an observation can only match an instance of its own category;
it matches when the regions overlap (IoU > 0), else when their centroids are within
``association_centroid_m``, else when their closest cells are within
``association_min_distance_m``. The tiers rank matches: any overlap beats any centroid match,
which beats any proximity match; within a tier the higher IoU or the smaller distance wins.

Every detection of a frame is its own instance (paper: "multiple detections of the same category
are treated as independent object instances"), so within one frame the assignment is one to one:
greedy over all (observation, instance) pairs, best pair first. With
``association_accepted_first`` (ours) accepted observations are served before quality-rejected
ones, which may only take what is left.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from navpatch.shared.grid import Region

from .config import TOLERANCE, PatchConfig


class MatchTier(IntEnum):
    """Which association test matched; a lower value is a stronger match."""

    OVERLAP = 0
    CENTROID = 1
    PROXIMITY = 2


@dataclass(frozen=True)
class Reference:
    """An instance as association sees it: its id, category and reference region."""

    instance_id: int
    category: str
    region: Region


@dataclass(frozen=True)
class Query:
    """An observation to associate; ``accepted`` is False for a quality-rejected one."""

    category: str
    region: Region
    accepted: bool = True


@dataclass(frozen=True)
class Match:
    """The instance a query was assigned to, by which tier, with its IoU or distance (m)."""

    query_index: int
    instance_id: int
    tier: MatchTier
    value: float


def _bbox_gap_m(a: Region, b: Region) -> float:
    """Lower bound of the distance between two regions' cell centres, from their bounding boxes."""
    ai, aj, aw, ah = a.bbox()
    bi, bj, bw, bh = b.bbox()
    gi = max(0, bi - (ai + aw - 1), ai - (bi + bw - 1))
    gj = max(0, bj - (aj + ah - 1), aj - (bj + bh - 1))
    return math.hypot(gi, gj) * a.resolution_m


def _same_resolution(a: float, b: float) -> bool:
    """``np.isclose(a, b, rtol=1e-9)`` (atol 1e-8) on two floats, numpy's formula written out:
    ``|a - b| <= atol + rtol * |b|`` for a finite b, or a == b; without the array conversions
    that cost some 25 us a call, once per same-category query and instance of an update."""
    return a == b or (math.isfinite(b) and abs(a - b) <= 1e-8 + 1e-9 * abs(b))


def match_tier(
    query: Region, reference: Region, config: PatchConfig
) -> tuple[MatchTier, float] | None:
    """The strongest tier at which two regions match, with its IoU or distance; None if none.

    Regions of different resolutions or frames never match: they cannot be compared cell for cell.
    """
    if query.is_empty or reference.is_empty or query.frame_id != reference.frame_id:
        return None
    if not _same_resolution(query.resolution_m, reference.resolution_m):
        return None
    gap = _bbox_gap_m(query, reference)
    if gap == 0.0:
        iou = query.iou(reference)
        if iou > 0.0:
            return MatchTier.OVERLAP, iou
    centroid = query.centroid_distance_m(reference)
    if centroid <= config.association_centroid_m + TOLERANCE:
        return MatchTier.CENTROID, centroid
    if gap > config.association_min_distance_m + TOLERANCE:
        return None
    nearest = query.min_distance_m(reference)
    if nearest <= config.association_min_distance_m + TOLERANCE:
        return MatchTier.PROXIMITY, nearest
    return None


def associate(
    queries: Sequence[Query], references: Sequence[Reference], config: PatchConfig
) -> dict[int, Match]:
    """Assign queries to instances one to one; returns the matches keyed by query index.

    A query without a key found no free instance of its category within the thresholds.
    """
    pairs: list[tuple[tuple, Match]] = []
    for qi, query in enumerate(queries):
        for ref in references:
            if ref.category != query.category:
                continue
            found = match_tier(query.region, ref.region, config)
            if found is None:
                continue
            tier, value = found
            served_late = config.association_accepted_first and not query.accepted
            score = -value if tier is MatchTier.OVERLAP else value
            key = (served_late, int(tier), score, qi, ref.instance_id)
            pairs.append((key, Match(qi, ref.instance_id, tier, value)))
    pairs.sort(key=lambda p: p[0])

    matches: dict[int, Match] = {}
    taken: set[int] = set()
    for _, match in pairs:
        if match.query_index in matches or match.instance_id in taken:
            continue
        matches[match.query_index] = match
        taken.add(match.instance_id)
    return matches
