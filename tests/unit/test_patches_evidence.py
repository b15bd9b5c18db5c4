"""Evidence window, spacing, cell support and anchors of the patch stage, worked by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest

from navpatch.services.patches.evidence import (
    EvidenceWindow,
    Sample,
    cell_support,
    offer,
    region_from_data,
    region_to_data,
    slide,
    supported_region,
    weighted_anchor,
    window_from_data,
    window_to_data,
)
from navpatch.shared.grid import Region

RES = 0.05
WINDOW_S = 1.5
SPACING_S = 0.20


def box(i0: int, j0: int, w: int, h: int) -> Region:
    """The w x h block of lattice cells whose lower corner is cell (i0, j0)."""
    ii, jj = np.meshgrid(np.arange(i0, i0 + w), np.arange(j0, j0 + h), indexing="ij")
    return Region.from_cells(np.stack([ii.ravel(), jj.ravel()], axis=1), RES)


def feed(stamps: list[float], q: float = 0.45, region: Region | None = None):
    """Offer one sample per stamp; the windows' E after each offer and whether it was taken."""
    region = region if region is not None else box(0, 0, 4, 4)
    window, out = EvidenceWindow(), []
    for t in stamps:
        window, taken = offer(window, Sample(t, region, q), WINDOW_S, SPACING_S)
        out.append((round(window.evidence, 9), taken))
    return window, out


def test_evidence_sums_q_of_spaced_samples():
    # q = 0.45 at 0.25 s spacing: E = 0.45, 0.90, 1.35 -> E >= 1.0 first at the third sample.
    _, out = feed([0.0, 0.25, 0.5])
    assert out == [(0.45, True), (0.9, True), (1.35, True)]


def test_observation_closer_than_spacing_is_not_a_sample():
    # 0.10 s after the last sample: not taken, E stays 0.45; 0.20 s exactly is a sample again.
    _, out = feed([0.0, 0.10, 0.20])
    assert out == [(0.45, True), (0.45, False), (0.9, True)]


def test_spacing_is_measured_from_the_last_sample_not_the_last_observation():
    # 0.0 sample, 0.15 not (0.15 < 0.20), 0.25 is (0.25 after the 0.0 sample, 0.10 after 0.15).
    _, out = feed([0.0, 0.15, 0.25])
    assert [taken for _, taken in out] == [True, False, True]


def test_window_drops_samples_older_than_window():
    # samples at 0.0 and 1.0 (E 0.90); at 2.0 the window starts at 0.5, so 0.0 is gone:
    # E = 0.45 (1.0) + 0.45 (2.0) = 0.90, not 1.35.
    window, out = feed([0.0, 1.0, 2.0])
    assert out[-1] == (0.9, True)
    assert [s.stamp for s in window.samples] == [1.0, 2.0]


def test_sample_exactly_window_old_stays():
    # 1.6 - 1.5 = 0.10000000000000009 in floating point; the 0.1 sample must still count.
    window, out = feed([0.1, 1.6])
    assert out[-1] == (0.9, True)
    assert len(slide(window, 1.6 + 1e-3, WINDOW_S).samples) == 1


def test_spacing_restarts_after_window_emptied():
    window, _ = feed([0.0])
    window = slide(window, 5.0, WINDOW_S)
    assert window.is_empty and window.evidence == 0.0
    window, taken = offer(window, Sample(5.0, box(0, 0, 1, 1), 0.5), WINDOW_S, SPACING_S)
    assert taken and window.evidence == 0.5


def test_cell_support_three_overlapping_regions_by_hand():
    # Row j = 0. A = i 0..3 (q 0.6), B = i 2..5 (q 0.5), C = i 3..6 (q 0.4).
    # support: i0 .6, i1 .6, i2 1.1, i3 1.5, i4 .9, i5 .9, i6 .4;  E = 1.5, keep >= 0.75
    # -> cells i = 2, 3, 4, 5 survive; i = 0, 1 (0.6) and 6 (0.4) are dropped.
    a, b, c = box(0, 0, 4, 1), box(2, 0, 4, 1), box(3, 0, 4, 1)
    keys, support = cell_support([a, b, c], [0.6, 0.5, 0.4])
    cells = Region.from_keys(keys, RES).cells[:, 0]
    assert cells.tolist() == [0, 1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose(support, [0.6, 0.6, 1.1, 1.5, 0.9, 0.9, 0.4])

    window = EvidenceWindow((Sample(0.0, a, 0.6), Sample(0.2, b, 0.5), Sample(0.4, c, 0.4)))
    assert window.evidence == pytest.approx(1.5)
    kept = supported_region(window, 0.5)
    assert kept.cells[:, 0].tolist() == [2, 3, 4, 5]


def test_cell_support_cell_exactly_at_ratio_is_kept():
    # Two disjoint regions with q 0.5 each: E = 1.0, every cell has support 0.5 = 0.5 * E.
    window = EvidenceWindow((Sample(0.0, box(0, 0, 2, 1), 0.5), Sample(0.2, box(5, 0, 2, 1), 0.5)))
    assert len(supported_region(window, 0.5)) == 4


def test_disjoint_regions_can_confirm_nothing():
    # Three disjoint regions at q 0.45: E = 1.35, threshold 0.675, every cell has 0.45.
    window = EvidenceWindow(tuple(Sample(0.2 * k, box(10 * k, 0, 2, 2), 0.45) for k in range(3)))
    assert supported_region(window, 0.5).is_empty


def test_cell_support_of_nothing_is_empty():
    keys, support = cell_support([], [])
    assert keys.size == 0 and support.size == 0
    with pytest.raises(ValueError):
        supported_region(EvidenceWindow(), 0.5)


def test_weighted_anchor_is_q_weighted_mean():
    # q 0.6 at (0, 0), q 0.4 at (1, 2): (0.4 * 1, 0.4 * 2) / 1.0 = (0.4, 0.8).
    r = box(0, 0, 2, 2)
    samples = [Sample(0.0, r, 0.6, (0.0, 0.0)), Sample(0.2, r, 0.4, (1.0, 2.0))]
    assert weighted_anchor(samples, r) == pytest.approx((0.4, 0.8))


def test_weighted_anchor_falls_back_to_region_centroid():
    # cells (0..1, 0..1): centres at 0.025 and 0.075 -> centroid (0.05, 0.05).
    r = box(0, 0, 2, 2)
    assert weighted_anchor([Sample(0.0, r, 0.6)], r) == pytest.approx((0.05, 0.05))


def test_window_plain_data_round_trip():
    window = EvidenceWindow(
        (
            Sample(0.0, box(-3, 2, 3, 2), 0.6, (1.0, -2.0), truncated=True),
            Sample(0.25, box(0, 0, 1, 1), 0.4),
        )
    )
    data = json.loads(json.dumps(window_to_data(window)))
    back = window_from_data(data)
    assert [(s.stamp, s.q, s.anchor_xy, s.truncated) for s in back.samples] == [
        (0.0, 0.6, (1.0, -2.0), True),
        (0.25, 0.4, None, False),
    ]
    for a, b in zip(window.samples, back.samples, strict=True):
        assert a.region.same_cells(b.region)
    # a snapshot written before samples had the flag loads as not truncated
    for s in data:
        del s["truncated"]
    assert [s.truncated for s in window_from_data(data).samples] == [False, False]
    assert region_from_data(region_to_data(box(-7, -9, 4, 3))).same_cells(box(-7, -9, 4, 3))
