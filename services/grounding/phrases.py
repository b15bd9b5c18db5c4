"""Pure core of open-vocabulary grounding: one prompt for all phrases, boxes back to phrases.

GroundingDINO scores each of its query boxes against every token of one text prompt. NavPatch puts
all active phrases into that one prompt ("orange traffic cone. curtain.", lower case, each ending
with a dot) so a frame costs one forward pass whatever the number of proposals, and maps each box
back to its proposal itself rather than decoding the tokens above a threshold into text, as
transformers' post-processing does (that label can merge two phrases, or be none of them):

* a phrase's **span** is the tokens whose character offsets lie inside the phrase (special tokens
  and the separating dots excluded; tokens past the model's text length are dropped);
* a box's **phrase** is the one whose span scores highest, the span score being the mean
  (``phrase_score="mean"``, default) or the max of the box's token probabilities over the span;
  mean is the default because phrases that share a word ("floor cable", "floor mat") tie on max;
* a box is **kept** when the best token probability inside its phrase's span exceeds
  ``box_threshold`` (that best probability is the detection's score) and, as GroundingDINO applies
  its text threshold per token, some token of the span exceeds ``text_threshold``: the mean over
  the whole span is not used for the test, so function words ("hanging in the doorway") cannot
  dilute a phrase out. Defaults 0.35 and 0.25 are ours, taken from GroundingDINO's own demo;
* a **REMOVE** phrase's box is held to a ``CategoryRule`` instead (ours): its score is the best
  probability over the category's own tokens only, which must exceed the rule's (higher) box
  threshold, and every category word must have a token above the rule's text threshold (the
  label GroundingDINO would decode names the whole category). A box on which only a descriptive
  word or another noun fires ("person" in "curtain person") never counts for the REMOVE.

Boxes of one phrase that overlap by more than ``nms_iou`` are suppressed (the best one stays) and
at most ``max_boxes`` survive a frame (best first), which bounds the segmenter's batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from navpatch.shared.remove_phrase import category_word_ranges


def normalize_phrase(phrase: str) -> str:
    """Lower case, single spaces, no trailing dots: the form a phrase takes in the prompt."""
    return " ".join(phrase.lower().replace(".", " ").split())


def build_prompt(phrases: Sequence[str]) -> tuple[str, list[tuple[int, int]]]:
    """The prompt "p1. p2. ..." of already normalized phrases and each phrase's character range."""
    parts, ranges, pos = [], [], 0
    for p in phrases:
        if not p:
            raise ValueError("an empty phrase cannot be grounded")
        ranges.append((pos, pos + len(p)))
        parts.append(p + ".")
        pos += len(p) + 2  # the dot and the separating space
    return " ".join(parts), ranges


def token_spans(
    offsets: np.ndarray,
    special: np.ndarray,
    char_ranges: Sequence[tuple[int, int]],
    n_tokens: int | None = None,
) -> list[np.ndarray]:
    """For each character range, the indices of the tokens that lie inside it.

    ``offsets`` (T, 2) are the tokenizer's character offsets of each token, ``special`` (T,)
    marks [CLS], [SEP] and padding; ``n_tokens`` is the model's text length (tokens past it
    carry no logits).
    """
    offsets = np.asarray(offsets, dtype=np.int64).reshape(-1, 2)
    special = np.asarray(special, dtype=bool).reshape(-1)
    limit = len(offsets) if n_tokens is None else min(len(offsets), n_tokens)
    idx = np.arange(limit)
    start, end = offsets[:limit, 0], offsets[:limit, 1]
    usable = ~special[:limit] & (end > start)
    return [idx[usable & (start >= a) & (end <= b)] for a, b in char_ranges]


def category_tokens(
    offsets: np.ndarray,
    special: np.ndarray,
    phrase: str,
    start: int,
    category: str,
    n_tokens: int | None = None,
) -> tuple[np.ndarray, ...]:
    """Token indices of each of the category's words inside ``phrase`` (which starts at
    character ``start`` of the prompt); empty when the phrase does not name the category."""
    ranges = category_word_ranges(phrase, category)
    if ranges is None:
        return ()
    shifted = [(start + a, start + b) for a, b in ranges]
    return tuple(token_spans(offsets, special, shifted, n_tokens))


@dataclass(frozen=True)
class Assignment:
    """Kept boxes: their query index, phrase index and score, best score first."""

    query: np.ndarray
    phrase: np.ndarray
    score: np.ndarray

    def __len__(self) -> int:
        return len(self.query)


@dataclass(frozen=True)
class CategoryRule:
    """A REMOVE phrase's category tokens (indices into the prompt, one array per word) and the
    thresholds its boxes must pass on them."""

    words: tuple[np.ndarray, ...]
    box_threshold: float
    text_threshold: float


def assign_boxes(
    probs: np.ndarray,
    spans: Sequence[np.ndarray],
    box_threshold: float,
    text_threshold: float,
    phrase_score: str = "mean",
    rules: Sequence[CategoryRule | None] | None = None,
) -> Assignment:
    """Each query's phrase by span score, and the queries that pass their phrase's thresholds.

    ``probs`` (Q, T) are sigmoid token probabilities of each query box; ``rules[j]``, when given
    and not None, replaces the thresholds of phrase ``j`` (a REMOVE's ``CategoryRule``).
    """
    probs = np.asarray(probs, dtype=np.float64)
    q, k = probs.shape[0], len(spans)
    if q == 0 or k == 0:
        return _empty()
    if phrase_score not in ("mean", "max"):
        raise ValueError(f"phrase_score must be 'mean' or 'max', not {phrase_score!r}")
    span_score = np.full((q, k), -np.inf)
    span_best = np.full((q, k), -np.inf)
    for j, span in enumerate(spans):
        if len(span):
            sub = probs[:, span]
            span_score[:, j] = sub.mean(axis=1) if phrase_score == "mean" else sub.max(axis=1)
            span_best[:, j] = sub.max(axis=1)
    phrase = np.argmax(span_score, axis=1)  # ties go to the earlier phrase
    score = span_best[np.arange(q), phrase]
    ok = (score > box_threshold) & (score > text_threshold)  # best token: the per-token test
    for j, rule in enumerate(rules or ()):
        rows = phrase == j
        if rule is not None and rows.any():
            score[rows], ok[rows] = _category_test(probs[rows], rule)
    keep = np.flatnonzero(ok)
    keep = keep[np.argsort(-score[keep], kind="stable")]
    return Assignment(keep, phrase[keep], score[keep])


def _category_test(probs: np.ndarray, rule: CategoryRule) -> tuple[np.ndarray, np.ndarray]:
    """Score over the category's tokens and whether each box passes the rule."""
    n = len(probs)
    if not rule.words or any(len(w) == 0 for w in rule.words):
        return np.zeros(n), np.zeros(n, dtype=bool)  # a category word past the text length
    word_best = np.stack([probs[:, w].max(axis=1) for w in rule.words], axis=1)
    score = word_best.max(axis=1)
    ok = (score > rule.box_threshold) & (word_best > rule.text_threshold).all(axis=1)
    return score, ok


def _empty() -> Assignment:
    z = np.zeros(0, dtype=np.int64)
    return Assignment(z, z.copy(), np.zeros(0))


def boxes_to_pixels(cxcywh: np.ndarray, width: int, height: int) -> np.ndarray:
    """Normalized (cx, cy, w, h) boxes as (x0, y0, x1, y1) pixels, clipped to the image."""
    b = np.asarray(cxcywh, dtype=np.float64).reshape(-1, 4)
    half = b[:, 2:] / 2
    xyxy = np.concatenate([b[:, :2] - half, b[:, :2] + half], axis=1)
    xyxy *= np.array([width, height, width, height], dtype=np.float64)
    return np.clip(xyxy, 0.0, np.array([width, height, width, height], dtype=np.float64))


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix of (N, 4) and (M, 4) xyxy boxes."""
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def select_boxes(
    found: Assignment, boxes_px: np.ndarray, nms_iou: float, max_boxes: int
) -> tuple[Assignment, np.ndarray]:
    """Drop empty boxes, suppress same-phrase duplicates, keep the best ``max_boxes``.

    ``boxes_px`` (Q, 4) are all queries' pixel boxes; returns the kept assignment (best first)
    and its boxes.
    """
    boxes = boxes_px[found.query]
    keep: list[int] = []
    for i in range(len(found)):
        b = boxes[i]
        if b[2] <= b[0] or b[3] <= b[1]:
            continue
        same = [j for j in keep if found.phrase[j] == found.phrase[i]]
        if same and nms_iou < 1.0 and box_iou(b[None], boxes[same]).max() > nms_iou:
            continue
        keep.append(i)
        if len(keep) == max_boxes:
            break
    k = np.asarray(keep, dtype=np.int64)
    return Assignment(found.query[k], found.phrase[k], found.score[k]), boxes[k]
