"""The per-modality quality score and the admission rule (SPEC: quality, admission).

For instance i and modality m (LiDAR or depth), exactly as SPEC writes them::

    q_bnd = (N_int + 0.5) / (N_tot + 1)             mask pixels outside the border band / all
    q_pts = (min(N_cand, N_ref) + 0.5) / (N_ref + 1)
    q_clu = (N_clu + 0.5) / (N_cand + 1)            selected-cluster points / candidates
    q     = q_bnd * q_pts * q_clu

The +0.5 / +1 terms keep every factor in (0, 1] even for empty masks or no points. A modality
passes when q >= q_min and it has a region (its selected cluster reached
``min_selected_cluster_points``); the admitted region is the union of the passing modalities'
regions and the weight is the largest passing q.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navpatch.shared.grid import Region


def border_counts(mask: np.ndarray, band_px: int) -> tuple[int, int]:
    """(N_int, N_tot) of a (H, W) mask; a pixel lies in the band when its column c < band or
    c >= W - band, or its row r < band or r >= H - band. The core counts both in its one scan of
    a frame's packed masks (``candidates.FrameMasks``); this is the rule, which a property test
    holds that scan to."""
    m = np.asarray(mask, dtype=bool)
    h, w = m.shape
    n_tot = int(np.count_nonzero(m))
    if band_px <= 0:
        return n_tot, n_tot
    if h <= 2 * band_px or w <= 2 * band_px:
        return 0, n_tot
    return int(np.count_nonzero(m[band_px : h - band_px, band_px : w - band_px])), n_tot


def q_bnd(n_int: int, n_tot: int) -> float:
    """Border term: share of mask pixels away from the image border."""
    return (n_int + 0.5) / (n_tot + 1)


def q_pts(n_cand: int, n_ref: int) -> float:
    """Point term: enough candidate points, saturating at N_ref."""
    return (min(n_cand, n_ref) + 0.5) / (n_ref + 1)


def q_clu(n_clu: int, n_cand: int) -> float:
    """Cluster term: share of candidates in the selected cluster."""
    return (n_clu + 0.5) / (n_cand + 1)


@dataclass(frozen=True)
class ModalityQuality:
    """The counts and terms of one modality of one instance."""

    n_int: int
    n_tot: int
    n_cand: int
    n_clu: int
    q_bnd: float
    q_pts: float
    q_clu: float
    q: float


def modality_quality(
    n_int: int, n_tot: int, n_cand: int, n_clu: int, n_ref: int
) -> ModalityQuality:
    """All SPEC quality terms of one modality from its counts."""
    b, p, c = q_bnd(n_int, n_tot), q_pts(n_cand, n_ref), q_clu(n_clu, n_cand)
    return ModalityQuality(n_int, n_tot, n_cand, n_clu, b, p, c, b * p * c)


def passes(q: float, region: Region | None, q_min: float) -> bool:
    """A modality passes with q >= q_min and a non-empty region."""
    return region is not None and not region.is_empty and q >= q_min


@dataclass(frozen=True)
class Admission:
    """Outcome of the admission rule for one instance."""

    admitted: bool
    region: Region | None  # union of passing regions, None when nothing passed
    weight: float  # largest passing q, 0 when nothing passed
    passed: tuple[bool, ...]  # per modality, in the order given


def admit(modalities: list[tuple[float, Region | None]], q_min: float) -> Admission:
    """SPEC admission over (q, region) pairs: union of passing regions, weight = max q."""
    flags = tuple(passes(q, r, q_min) for q, r in modalities)
    passing = [(q, r) for (q, r), ok in zip(modalities, flags, strict=True) if ok]
    if not passing:
        return Admission(False, None, 0.0, flags)
    region = passing[0][1]
    for _, r in passing[1:]:
        region = region.union(r)
    return Admission(True, region, max(q for q, _ in passing), flags)
