"""Which evidence samples confirm a region, and what a confirmed replacement writes (ours).

Closed-loop simulation showed three ways a confirmation went wrong; each fix is a decision of
ours (SPEC.md's evidence and hold/replace rows do not settle them), configurable in
``PatchConfig``:

* ``confirm_agreeing_only`` (default True): when a sample is offered, the confirming set is the
  window samples that agree with the newest one, agreeing meaning IoU > 0 or a centroid distance
  below ``replace_centroid_m`` (the replace thresholds; the newest agrees with itself). E, the
  cell support and E_min are taken over that set only; the other samples stay in the window and
  slide out as usual. Without it a window holding a border-cut partial view plus an unrelated
  wall blob confirmed a REPLACE built from both.
* ``truncated_never_shrinks`` (default True): an observation is truncated when its mask touches
  the image-border band (some modality has ``n_int_px < n_tot_px``). A replacement confirmed
  from a set holding a truncated sample writes the union of the confirmed region and the current
  patch, which can grow but never loses cells, and keeps the patch's anchor (a partial view
  misplaces the centre); a union with exactly the patch's cells writes nothing (a hold).
* ``remove_replace_keeps_cells`` (default True): a REMOVE patch whose confirmed replacement
  overlaps it (IoU > 0) is replaced by the union of the two, so a curtain seen from several
  viewpoints accumulates instead of re-blocking the cells it was clearing while it is still
  there; only a replacement disjoint from the patch (the object moved) replaces it outright.
  Fusion never clears static-map cells, so the union cannot open a wall. A union that adds no
  cell is a hold here too, or every view of a grown curtain would count as a patch update.
"""

from __future__ import annotations

from dataclasses import dataclass

from navpatch.shared.grid import Region
from navpatch.shared.messages import InstanceObservation
from navpatch.shared.schemas import Action

from .config import TOLERANCE, PatchConfig
from .evidence import EvidenceWindow, Sample, offer, supported_region, weighted_anchor
from .track import PatchState


@dataclass(frozen=True)
class Confirmation:
    """A region the evidence confirms, and the samples that confirmed it."""

    samples: tuple[Sample, ...]
    region: Region

    @property
    def anchor_xy(self) -> tuple[float, float]:
        """q-weighted mean of the confirming samples' anchors (region centroid without any)."""
        return weighted_anchor(self.samples, self.region)

    @property
    def truncated(self) -> bool:
        """Whether a border-truncated view is among the confirming samples."""
        return any(s.truncated for s in self.samples)


def is_truncated(obs: InstanceObservation) -> bool:
    """A view cut by the image border: some modality's mask has pixels in the border band."""
    return any(m.n_int_px < m.n_tot_px for m in obs.modalities)


def agrees(region: Region, newest: Region, config: PatchConfig) -> bool:
    """Two regions of one object: they overlap, or their centroids are closer than the replace
    threshold (the complement of "the centroid moved")."""
    if region.iou(newest) > 0.0:
        return True
    return region.centroid_distance_m(newest) < config.replace_centroid_m - TOLERANCE


def confirming_samples(
    window: EvidenceWindow, newest: Sample, config: PatchConfig
) -> tuple[Sample, ...]:
    """The samples of ``window`` that count for a confirmation when ``newest`` was just taken:
    those that agree with it, or all of them without ``confirm_agreeing_only``."""
    if not config.confirm_agreeing_only:
        return window.samples
    return tuple(
        s for s in window.samples if s is newest or agrees(s.region, newest.region, config)
    )


def confirm(
    window: EvidenceWindow, sample: Sample, config: PatchConfig
) -> tuple[EvidenceWindow, Confirmation | None]:
    """Offer the sample; also the confirmation once the confirming set's E reaches E_min.

    A confirmed region needs at least one cell with support >= ratio * E of the set; regions
    that disagree too much (for instance disjoint ones when every sample counts) confirm nothing.
    """
    window, taken = offer(window, sample, config.evidence_window_s, config.evidence_spacing_s)
    if not taken:
        return window, None
    samples = confirming_samples(window, sample, config)
    confirming = EvidenceWindow(samples)
    if confirming.evidence < config.commit_evidence - TOLERANCE:
        return window, None
    region = supported_region(confirming, config.cell_support_ratio)
    return window, (None if region.is_empty else Confirmation(samples, region))


def replacement(
    confirmation: Confirmation, patch: PatchState, action: Action, config: PatchConfig
) -> tuple[Region, tuple[float, float], str] | None:
    """(region, anchor, reason) a confirmed replacement of ``patch`` writes; None: a hold.

    ``action`` is the instance's current action (its newest observation's).
    """
    region = confirmation.region
    truncated = config.truncated_never_shrinks and confirmation.truncated
    keeps = (
        config.remove_replace_keeps_cells
        and patch.action is Action.REMOVE
        and action is Action.REMOVE
        and region.iou(patch.region) > 0.0
    )
    if not (truncated or keeps):
        return region, confirmation.anchor_xy, "replacement_confirmed"
    union = region.union(patch.region)
    if union.same_cells(patch.region):
        return None
    if truncated:
        return union, patch.anchor_xy, "replacement_grown_truncated"
    return union, confirmation.anchor_xy, "replacement_grown_remove"
