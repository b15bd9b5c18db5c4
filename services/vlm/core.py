"""Pure core of the VLM stage: when to ask, and which proposals to keep.

SPEC: the VLM sees the full RGB scene every 5 s (sensor time), proposals under 0.65 confidence
are rejected, and one proposal per category stays active until the next VLM answer, which
replaces the whole set. The answer takes effect at ``image stamp + latency`` (``valid_from``), so
the scripted backend reproduces the paper's 1.8 s delay on a simulated clock.
"""

from __future__ import annotations

from collections import Counter

from navpatch.shared.messages import Proposal, ProposalSet

from .backend import VlmAnswer
from .config import VlmConfig


class VlmTrigger:
    """The periodic trigger: the first frame, then every ``period_s`` of sensor time."""

    def __init__(self, period_s: float):
        self.period_s = period_s
        self.next_due: float | None = None

    def due(self, stamp: float) -> bool:
        return self.next_due is None or stamp >= self.next_due - 1e-9

    def fire(self, stamp: float) -> None:
        self.next_due = stamp + self.period_s


class VlmCore:
    """Trigger plus proposal filtering; the backend call itself happens in the node."""

    def __init__(self, config: VlmConfig):
        self.config = config
        self.trigger = VlmTrigger(config.period_s)
        self.in_flight = False
        self.seq = 0
        self.dropped: Counter[str] = Counter()
        self.active: ProposalSet | None = None

    def should_request(self, stamp: float) -> bool:
        """True when a frame at ``stamp`` should go to the VLM (and marks the request)."""
        if self.in_flight or not self.trigger.due(stamp):
            return False
        self.trigger.fire(stamp)
        self.in_flight = True
        return True

    def request_failed(self) -> None:
        self.in_flight = False

    def accept(self, answer: VlmAnswer, image_stamp: float, frame_id: str, source: str):
        """Turn a backend answer into the new active ``ProposalSet``."""
        self.in_flight = False
        kept = self.filter(answer.proposals)
        self.active = ProposalSet(
            stamp=image_stamp,
            frame_id=frame_id,
            seq=self.seq,
            valid_from=image_stamp + max(0.0, answer.latency_s),
            source=source,
            proposals=kept,
        )
        self.seq += 1
        return self.active

    def filter(self, proposals: list[Proposal]) -> list[Proposal]:
        """Threshold, then one proposal per category (highest confidence), then the cap."""
        best: dict[str, Proposal] = {}
        for p in proposals:
            if p.confidence < self.config.confidence_threshold:
                self.dropped["low_confidence"] += 1
                continue
            key = p.category.strip().lower()
            if key in best:
                self.dropped["duplicate_category"] += 1
                if p.confidence <= best[key].confidence:
                    continue
            best[key] = p.model_copy(update={"category": key})
        kept = sorted(best.values(), key=lambda p: -p.confidence)
        if len(kept) > self.config.max_proposals:
            self.dropped["over_cap"] += len(kept) - self.config.max_proposals
            kept = kept[: self.config.max_proposals]
        return kept
