"""Cross-frame evidence of one instance: a sliding window of weighted regions and its support.

Paper (cross frame patch maintenance): the accepted regions of an instance are kept in a 1.5 s
window with at least 0.20 s between evidence samples; their evidence is ``E = sum of q``; per
cell, the q of the window regions containing it are summed and well supported cells are kept
(ours: support >= 0.5 * E, ``cell_support_ratio``). The kept cells are the region to COMMIT, or
to REPLACE with, once ``E >= E_min``; which samples of the window count for that is ``confirm``'s
decision (ours: those agreeing with the newest one).

Windows are immutable values: ``offer`` returns a new window, so the strategy owns no hidden
state, and a window has a plain-data form for snapshots. Time is the sensor stamp of the samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from navpatch.shared.grid import Region
from navpatch.shared.messages import RegionMsg

from .config import TOLERANCE


@dataclass(frozen=True)
class Sample:
    """One evidence sample: the accepted region at ``stamp``, its weight q and its anchor;
    ``truncated`` when the view was cut by the image border (see ``confirm``)."""

    stamp: float
    region: Region
    q: float
    anchor_xy: tuple[float, float] | None = None
    truncated: bool = False


@dataclass(frozen=True)
class EvidenceWindow:
    """The evidence samples of one instance, oldest first."""

    samples: tuple[Sample, ...] = ()

    @property
    def evidence(self) -> float:
        """E: the sum of the samples' q."""
        return float(sum(s.q for s in self.samples))

    @property
    def is_empty(self) -> bool:
        return not self.samples


def slide(window: EvidenceWindow, stamp: float, window_s: float) -> EvidenceWindow:
    """Drop the samples older than ``stamp - window_s`` (a sample exactly that old stays)."""
    oldest = stamp - window_s - TOLERANCE
    kept = tuple(s for s in window.samples if s.stamp >= oldest)
    return window if len(kept) == len(window.samples) else EvidenceWindow(kept)


def offer(
    window: EvidenceWindow, sample: Sample, window_s: float, spacing_s: float
) -> tuple[EvidenceWindow, bool]:
    """Slide the window to the sample's stamp and add the sample if it is spaced enough.

    A sample closer than ``spacing_s`` to the newest sample still in the window is not taken
    (it is still a valid update of the instance, which the caller handles). Returns the new
    window and whether the sample was taken.
    """
    window = slide(window, sample.stamp, window_s)
    if window.samples and sample.stamp - window.samples[-1].stamp < spacing_s - TOLERANCE:
        return window, False
    return EvidenceWindow((*window.samples, sample)), True


def cell_support(
    regions: Sequence[Region], weights: Sequence[float]
) -> tuple[np.ndarray, np.ndarray]:
    """Per cell, the summed weight of the regions that contain it: (sorted cell keys, support)."""
    if not regions:
        return np.zeros(0, np.int64), np.zeros(0, np.float64)
    keys = np.concatenate([r.keys for r in regions])
    w = np.repeat(np.asarray(weights, dtype=np.float64), [len(r) for r in regions])
    unique, inverse = np.unique(keys, return_inverse=True)
    return unique, np.bincount(inverse.ravel(), weights=w, minlength=unique.size)


def supported_region(window: EvidenceWindow, ratio: float) -> Region:
    """The cells whose support is at least ``ratio * E``: the region the window confirms."""
    if window.is_empty:
        raise ValueError("an empty evidence window supports no region")
    first = window.samples[0].region
    keys, support = cell_support([s.region for s in window.samples], [s.q for s in window.samples])
    keep = support >= ratio * window.evidence - TOLERANCE
    return Region.from_keys(keys[keep], first.resolution_m, first.frame_id)


def weighted_anchor(samples: Sequence[Sample], fallback: Region) -> tuple[float, float]:
    """q-weighted mean of the samples' anchors; the centroid of ``fallback`` when none has one."""
    with_anchor = [s for s in samples if s.anchor_xy is not None]
    weights = np.array([s.q for s in with_anchor], dtype=np.float64)
    if not with_anchor or weights.sum() <= 0.0:
        cx, cy = fallback.centroid
        return float(cx), float(cy)
    xy = np.array([s.anchor_xy for s in with_anchor], dtype=np.float64)
    mean = (weights[:, None] * xy).sum(axis=0) / weights.sum()
    return float(mean[0]), float(mean[1])


# plain-data form, for snapshots ------------------------------------------------------------


def region_to_data(region: Region) -> dict[str, Any]:
    """A region as a ``RegionMsg``-compatible dict of plain values."""
    data = RegionMsg.from_region(region).model_dump()
    data["indices"] = data["indices"].tolist()
    return data


def region_from_data(data: dict[str, Any]) -> Region:
    return RegionMsg.model_validate(data).to_region()


def window_to_data(window: EvidenceWindow) -> list[dict[str, Any]]:
    return [
        {
            "stamp": s.stamp,
            "region": region_to_data(s.region),
            "q": s.q,
            "anchor_xy": None if s.anchor_xy is None else list(s.anchor_xy),
            "truncated": s.truncated,
        }
        for s in window.samples
    ]


def window_from_data(data: list[dict[str, Any]]) -> EvidenceWindow:
    """Inverse of ``window_to_data``; samples of older snapshots, without ``truncated``, load
    as not truncated."""
    return EvidenceWindow(
        tuple(
            Sample(
                s["stamp"],
                region_from_data(s["region"]),
                s["q"],
                None if s["anchor_xy"] is None else tuple(s["anchor_xy"]),
                bool(s.get("truncated", False)),
            )
            for s in data
        )
    )
