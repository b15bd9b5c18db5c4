"""Pure core of the grounding stage: which proposals apply to a frame, and the output message.

Each RGB frame is matched with the newest proposal set whose ``valid_from`` is not after the
frame's stamp (SPEC: a proposal is active until the next VLM answer); every detection the backend
returns becomes its own instance and inherits its proposal's action. Detections whose mask does
not match the image are dropped and counted rather than passed downstream.

Several workers share the frames through ``WorkerRing``: frame ``seq`` belongs to the live worker
at rank ``seq mod n`` among the live worker ids in order, so the frames go round robin, every
worker decides alone (no dispatcher, no extra hop, nothing to fail in between), and a worker
that dies or stalls drops out of every ring as soon as its peers see it go.

A REMOVE proposal whose phrase names more than its category and descriptive words
(``shared.remove_phrase``) is refused here too, whoever published it (the VLM's policy refuses it
first; this is the second line, so a misconfigured or hostile publisher cannot clear a person's
cells); the rest of its set stays in force. Refusals are counted in ``refused`` and logged.
"""

from __future__ import annotations

import bisect
import logging
from collections import Counter

from navpatch.shared.messages import Detection, Detections, ProposalSet, RgbImage
from navpatch.shared.remove_phrase import remove_phrase_problem
from navpatch.shared.schemas import Action
from navpatch.shared.service import Rejected

from .config import GroundingConfig

log = logging.getLogger(__name__)


def _rank_key(worker: str) -> tuple:
    """Numeric ids in numeric order (2 before 10), then the others by name."""
    return (0, int(worker), "") if worker.isdigit() else (1, 0, worker)


class WorkerRing:
    """Which live grounding worker takes which frame (round robin by frame sequence number)."""

    def __init__(self, me: str):
        self.me = me
        self.live: tuple[str, ...] = (me,)

    def set_live(self, workers) -> None:
        """The live peers as the liveliness watch sees them; this worker is always in."""
        self.live = tuple(sorted({*workers, self.me}, key=_rank_key))

    def owner(self, seq: int) -> str:
        return self.live[seq % len(self.live)]

    def mine(self, seq: int) -> bool:
        return self.owner(seq) == self.me


class GroundingCore:
    def __init__(self, config: GroundingConfig):
        self.config = config
        self._sets: list[ProposalSet] = []  # sorted by valid_from
        self.dropped: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()

    def add_proposals(self, ps: ProposalSet) -> None:
        if any(s.seq == ps.seq and s.source == ps.source for s in self._sets):
            raise Rejected("duplicate_proposal_set", f"seq {ps.seq}")
        ps = self._refuse_unsafe(ps)
        keys = [s.valid_from for s in self._sets]
        self._sets.insert(bisect.bisect_right(keys, ps.valid_from), ps)
        if len(self._sets) > 8:  # older sets can no longer be the newest active one
            del self._sets[0]

    def _refuse_unsafe(self, ps: ProposalSet) -> ProposalSet:
        """``ps`` without the REMOVE proposals whose phrase the REMOVE rule refuses."""
        if not self.config.remove_phrase_strict:
            return ps
        kept = []
        for p in ps.proposals:
            why = None
            if p.action is Action.REMOVE:
                why = remove_phrase_problem(p.phrase, p.category, self.config.remove_extra_words)
            if why is None:
                kept.append(p)
                continue
            self.refused["remove_phrase"] += 1
            log.warning(
                "refused REMOVE %r (phrase %r) of set %d: %s", p.category, p.phrase, ps.seq, why
            )
        return ps if len(kept) == len(ps.proposals) else ps.model_copy(update={"proposals": kept})

    def active(self, stamp: float) -> ProposalSet | None:
        """The proposal set in force at ``stamp`` (None when none is, or it aged out)."""
        keys = [s.valid_from for s in self._sets]
        i = bisect.bisect_right(keys, stamp + 1e-9) - 1
        if i < 0:
            return None
        ps = self._sets[i]
        if stamp - ps.valid_from > self.config.proposal_max_age_s:
            return None
        return ps

    def build(
        self, image: RgbImage, proposals: ProposalSet | None, found: list[Detection]
    ) -> Detections:
        h, w = image.image.shape[:2]
        kept = []
        for d in found:
            if (d.mask.width, d.mask.height) != (w, h):
                self.dropped["mask_size_mismatch"] += 1
                continue
            kept.append(d)
        if len(kept) > self.config.max_detections:
            self.dropped["over_cap"] += len(kept) - self.config.max_detections
            kept = sorted(kept, key=lambda d: -d.score)[: self.config.max_detections]
        return Detections(
            stamp=image.stamp,
            frame_id=image.frame_id,
            image_seq=image.seq,
            image_width=w,
            image_height=h,
            intrinsics=image.intrinsics,
            camera_extrinsic=image.extrinsic,
            proposal_seq=proposals.seq if proposals is not None else -1,
            proposal_view=proposals.view if proposals is not None else None,
            detections=kept,
        )
