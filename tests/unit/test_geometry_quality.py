"""SPEC's quality terms and admission rule, pinned to values worked out by hand."""

import numpy as np
import pytest
from pydantic import ValidationError

from navpatch.services.geometry.config import GeometryConfig
from navpatch.services.geometry.quality import (
    admit,
    border_counts,
    modality_quality,
    q_bnd,
    q_clu,
    q_pts,
)
from navpatch.shared.grid import Region
from navpatch.shared.schemas import ExtentLevel, Modality

RES = 0.05


def test_border_counts_square_mask_in_20x20_image():
    # 20x20 image, band 8: the interior is rows 8..11 x cols 8..11 (4x4 = 16 pixels).
    # The mask is rows 6..13 x cols 6..13 (8x8 = 64 pixels); 16 of them are interior.
    mask = np.zeros((20, 20), bool)
    mask[6:14, 6:14] = True
    assert border_counts(mask, 8) == (16, 64)
    # q_bnd = (16 + 0.5) / (64 + 1) = 16.5 / 65
    assert q_bnd(16, 64) == pytest.approx(0.2538461538)


def test_border_band_edges_are_exact():
    # W = 20, band 8: column c is in the band when c < 8 or c >= 12. Row 10 is interior.
    # Pixels at columns 7 (band), 8 (interior), 11 (interior), 12 (band): N_int 2 of N_tot 4.
    mask = np.zeros((20, 20), bool)
    mask[10, [7, 8, 11, 12]] = True
    assert border_counts(mask, 8) == (2, 4)
    assert q_bnd(2, 4) == pytest.approx(2.5 / 5)  # = 0.5
    # the same along rows
    mask = np.zeros((20, 20), bool)
    mask[[7, 8, 11, 12], 10] = True
    assert border_counts(mask, 8) == (2, 4)


def test_border_counts_small_image_and_empty_mask():
    # a 12x12 image with band 8 has no interior at all
    assert border_counts(np.ones((12, 12), bool), 8) == (0, 144)
    assert border_counts(np.zeros((20, 20), bool), 8) == (0, 0)
    assert q_bnd(0, 0) == pytest.approx(0.5)  # (0 + 0.5) / (0 + 1)
    assert border_counts(np.ones((3, 3), bool), 0) == (9, 9)


@pytest.mark.parametrize(
    ("n_cand", "expected"),
    [
        (0, 0.5 / 17),  # (0 + 0.5) / 17 = 0.0294
        (5, 5.5 / 17),  # 0.3235
        (16, 16.5 / 17),  # 0.9706: saturated
        (40, 16.5 / 17),  # min(40, 16) = 16
    ],
)
def test_q_pts_by_hand(n_cand, expected):
    assert q_pts(n_cand, 16) == pytest.approx(expected)


def test_q_clu_by_hand():
    assert q_clu(30, 40) == pytest.approx(30.5 / 41)  # 0.7439
    assert q_clu(0, 0) == pytest.approx(0.5)  # no candidates at all
    assert q_clu(8, 8) == pytest.approx(8.5 / 9)  # every candidate in the cluster: 0.9444


def test_modality_quality_is_the_product():
    # N_int 16, N_tot 64, N_cand 40, N_clu 30, N_ref 16:
    # q = 16.5/65 * 16.5/17 * 30.5/41 = 0.25385 * 0.97059 * 0.74390 = 0.18328
    m = modality_quality(16, 64, 40, 30, 16)
    assert (m.n_int, m.n_tot, m.n_cand, m.n_clu) == (16, 64, 40, 30)
    assert m.q == pytest.approx(16.5 / 65 * 16.5 / 17 * 30.5 / 41)
    assert m.q == pytest.approx(0.18328, abs=1e-5)


def _cells(*cells):
    return Region.from_cells(np.array(cells), RES)


def test_admission_union_and_max_weight():
    lidar, depth = _cells((0, 0), (1, 0)), _cells((1, 0), (2, 0))
    a = admit([(0.5, lidar), (0.45, depth)], q_min=0.40)
    assert a.admitted and a.passed == (True, True)
    assert a.weight == pytest.approx(0.5)  # max(0.5, 0.45)
    assert a.region.same_cells(_cells((0, 0), (1, 0), (2, 0)))  # the union


def test_admission_only_passing_modalities_count():
    lidar, depth = _cells((0, 0)), _cells((5, 5))
    a = admit([(0.3, lidar), (0.6, depth)], q_min=0.40)
    assert a.admitted and a.passed == (False, True)
    assert a.weight == pytest.approx(0.6)
    assert a.region.same_cells(depth)
    # q exactly at q_min passes (q >= q_min)
    assert admit([(0.40, lidar)], q_min=0.40).admitted


def test_admission_none_passes():
    a = admit([(0.39, _cells((0, 0))), (0.2, _cells((1, 1)))], q_min=0.40)
    assert not a.admitted and a.region is None and a.weight == 0.0
    assert a.passed == (False, False)


def test_admission_needs_a_region():
    # a high q without a region (selected cluster < 8 points) does not pass
    a = admit([(0.9, None), (0.8, Region.empty(RES))], q_min=0.40)
    assert not a.admitted and a.passed == (False, False)
    assert not admit([], q_min=0.40).admitted


def test_config_defaults_extents_and_validation():
    cfg = GeometryConfig()
    assert cfg.extent_m(ExtentLevel.SMALL) == 0.30
    assert cfg.extent_m(ExtentLevel.MEDIUM) == 0.80
    assert cfg.extent_m(ExtentLevel.LARGE) == 1.50
    assert cfg.extent_m("large") == 1.50
    assert cfg.n_ref(Modality.LIDAR) == 16 and cfg.n_ref(Modality.DEPTH) == 16
    assert (cfg.q_min, cfg.border_band_px, cfg.cluster_distance_m) == (0.40, 8, 0.12)
    with pytest.raises(ValidationError):
        GeometryConfig(cluster_distnace_m=0.1)  # typo: extra fields are refused
    with pytest.raises(ValidationError):
        GeometryConfig(remove_closing_kernel_cells=4)  # even kernels have no centre
    with pytest.raises(ValidationError):
        GeometryConfig(depth_min_m=3.0, depth_max_m=2.0)
