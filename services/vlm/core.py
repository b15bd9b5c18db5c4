"""Pure core of the VLM stage: when to ask, which answer counts, and which proposals to keep.

SPEC: the VLM sees the full RGB scene every 5 s (sensor time), proposals under 0.65 confidence
are rejected, and one proposal per category stays active until the next VLM answer, which
replaces the whole set. The answer takes effect at ``image stamp + latency`` (``valid_from``), so
the scripted backend reproduces the paper's 1.8 s delay on a simulated clock.

Ours: each request gets an id and only the answer to the request in flight is accepted; an answer
to a request already given up (failed, or abandoned past its deadline) is stale and discarded, so
a slow answer can never overwrite a newer one. Before the SPEC's rules, the safety policy
(``VlmPolicy``) drops what no answer may ask for; every drop is counted in ``dropped``.

When to ask is the trigger's (``trigger``: SPEC's period, or navpatch-plus's view-aware schedule,
``trigger.py``); the published set carries the camera view of the image the VLM saw
(``ProposalSet.view``), which the node knows from the robot pose.
"""

from __future__ import annotations

import logging
from collections import Counter

from navpatch.shared.messages import CameraView, Proposal, ProposalSet
from navpatch.shared.remove_phrase import remove_phrase_problem
from navpatch.shared.schemas import Action

from .backend import VlmAnswer
from .config import VlmConfig, VlmPolicy, normalize_category
from .trigger import VlmTrigger, make_trigger

__all__ = ["VlmCore", "VlmTrigger", "policy_violation"]

log = logging.getLogger(__name__)


def policy_violation(p: Proposal, policy: VlmPolicy) -> str | None:
    """The counter tag of the rule ``p`` breaks, or None when the policy allows it."""
    cat = normalize_category(p.category)
    if p.action is Action.REMOVE:
        allowed = policy.removable_categories
        if allowed is not None and cat not in allowed:
            return "policy_remove_not_allowed"
        if policy.remove_phrase_strict and remove_phrase_problem(
            p.phrase, cat, policy.remove_extra_words
        ):
            return "policy_remove_phrase"
    elif p.action is Action.ADD and cat in policy.denied_add_categories:
        return "policy_add_denied"
    elif p.action is Action.EXTEND and cat in policy.denied_extend_categories:
        return "policy_extend_denied"
    return None


class VlmCore:
    """Trigger, request bookkeeping and proposal filtering; the backend call is the node's."""

    def __init__(self, config: VlmConfig):
        self.config = config
        self.trigger = make_trigger(config)
        self.pending: int | None = None
        self.next_request = 0
        self.seq = 0
        self.dropped: Counter[str] = Counter()
        self.active: ProposalSet | None = None

    @property
    def in_flight(self) -> bool:
        return self.pending is not None

    def begin_request(self, stamp: float, view: CameraView | None = None) -> int | None:
        """The id of a new request for the frame at ``stamp`` (camera ``view``, None when
        unknown), or None when none is due."""
        if self.in_flight or not self.trigger.due(stamp, view):
            return None
        self.trigger.fire(stamp, view)
        self.pending, self.next_request = self.next_request, self.next_request + 1
        return self.pending

    def should_request(self, stamp: float, view: CameraView | None = None) -> bool:
        """True when a frame at ``stamp`` should go to the VLM (and marks the request)."""
        return self.begin_request(stamp, view) is not None

    def request_counters(self) -> dict[str, int]:
        """Requests sent so far, and how many of them the view change brought early."""
        return {"requests": self.trigger.requests, "requests_early": self.trigger.early}

    def request_failed(self, request_id: int | None = None) -> None:
        """Give up the request ``request_id`` (default: the one in flight)."""
        if request_id is None or request_id == self.pending:
            self.pending = None

    def accept(
        self,
        answer: VlmAnswer,
        image_stamp: float,
        frame_id: str,
        source: str,
        request_id: int | None = None,
        view: CameraView | None = None,
    ) -> ProposalSet | None:
        """The new active ``ProposalSet``, or None for a stale answer (counted, discarded).

        ``request_id`` None means the request in flight (callers that run one at a time);
        ``view`` is the camera view of the image the answer is about.
        """
        if request_id is not None and request_id != self.pending:
            self.dropped["stale_answer"] += 1
            return None
        self.pending = None
        kept = self.filter(answer.proposals)
        self.active = ProposalSet(
            stamp=image_stamp,
            frame_id=frame_id,
            seq=self.seq,
            valid_from=image_stamp + max(0.0, answer.latency_s),
            source=source,
            proposals=kept,
            view=view,
        )
        self.seq += 1
        return self.active

    def filter(self, proposals: list[Proposal]) -> list[Proposal]:
        """Safety policy, threshold, one proposal per category (highest confidence), the cap."""
        best: dict[str, Proposal] = {}
        for p in proposals:
            violation = policy_violation(p, self.config.policy)
            if violation is not None:
                self.dropped[violation] += 1
                detail = None
                if violation == "policy_remove_phrase":
                    detail = remove_phrase_problem(
                        p.phrase, p.category, self.config.policy.remove_extra_words
                    )
                log.warning(
                    "dropped %s %r (phrase %r): %s%s",
                    p.action.value,
                    p.category,
                    p.phrase,
                    violation,
                    f" ({detail})" if detail else "",
                )
                continue
            if p.confidence < self.config.confidence_threshold:
                self.dropped["low_confidence"] += 1
                continue
            key = normalize_category(p.category)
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
