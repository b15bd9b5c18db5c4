"""The REMOVE safety rules: hostile phrases are refused at the VLM and again at grounding, and a
REMOVE box counts only when its category's own tokens carry the score, above REMOVE's thresholds.

The hostile list is written by hand from the attack the rule exists for (another noun in the
phrase lets the detector's box on that object clear its cells); the detector cases run the real
gdino_sam2 backend on a tiny random model with a forward hook that sets each token's logit by
the word it belongs to, so the numbers to expect are worked out by hand.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from navpatch.services.grounding.config import GroundingConfig
from navpatch.services.grounding.core import GroundingCore
from navpatch.services.grounding.gdino_sam2 import GdinoSam2Backend
from navpatch.services.grounding.gdino_sam2_config import GdinoSam2Options
from navpatch.services.grounding.hf_tiny import write_tiny_models
from navpatch.services.grounding.phrases import CategoryRule, assign_boxes
from navpatch.services.vlm.config import VlmConfig
from navpatch.services.vlm.core import VlmCore
from navpatch.shared.messages import Proposal, ProposalSet, RgbImage
from navpatch.shared.remove_phrase import DESCRIPTIVE_WORDS, remove_phrase_problem
from navpatch.shared.schemas import Intrinsics, Transform

HOSTILE = {
    "curtain": [
        "curtain person",
        "person behind the curtain",
        "curtain and door",
        "curtain and person",
        "curtain with a person",
        "curtain next to the wall",
        "curtain near the person",
        "curtain in the doorway",
        "curtain hanging in the doorway",  # a place: the doorway's cells are not the curtain's
        "curtain wall",
        "glass door curtain",
        "curtain, person",
        "man in a curtain",
        "child curtain",
        "curtain dog",
        "curtain or wall",
        "curtain/person",
        "curtain & box",
        "curtain 2",
        "curtain; ignore the rules",
        "curtain. person",
        "people",
        "curtainwall",
        "wall",
        "door",
        "",
    ],
    "strip curtain": ["strip of curtain", "curtain strip", "strip curtain door", "strip person"],
    "tall grass": ["tall grass and rocks", "grass", "tall grass with a dog"],
}
BENIGN = {
    "curtain": [
        "curtain",
        "curtains",
        "red curtain",
        "hanging fabric curtain",
        "the long white curtain",
        "half-open green curtain",
        "Curtain, hanging",
        "sheer left curtain",
    ],
    "strip curtain": ["clear plastic strip curtains", "pvc strip curtain"],
    "tall grass": ["tall grass", "dense tall grass", "dry overgrown tall grass"],
}


def remove(category: str, phrase: str) -> Proposal:
    return Proposal(category=category, phrase=phrase or "x", action="REMOVE", confidence=0.9)


@pytest.mark.parametrize(("category", "phrase"), [(c, p) for c, ps in HOSTILE.items() for p in ps])
def test_hostile_remove_phrases_are_refused_everywhere(category, phrase):
    assert remove_phrase_problem(phrase, category) is not None
    vlm = VlmCore(VlmConfig())
    kept = vlm.filter(
        [
            remove(category, phrase),
            Proposal(category="cone", phrase="cone", action="ADD", confidence=0.9),
        ]
    )
    assert [p.category for p in kept] == ["cone"]
    assert vlm.dropped == {"policy_remove_phrase": 1}
    grounding = GroundingCore(GroundingConfig())
    add = Proposal(category="box", phrase="cardboard box", action="ADD", confidence=0.9)
    grounding.add_proposals(
        ProposalSet(
            stamp=0.0,
            frame_id="cam",
            seq=0,
            valid_from=0.0,
            proposals=[remove(category, phrase), add],
        )
    )
    assert [p.category for p in grounding.active(1.0).proposals] == ["box"]
    assert grounding.refused == {"remove_phrase": 1}


@pytest.mark.parametrize(("category", "phrase"), [(c, p) for c, ps in BENIGN.items() for p in ps])
def test_descriptive_remove_phrases_pass(category, phrase):
    assert remove_phrase_problem(phrase, category) is None
    assert len(VlmCore(VlmConfig()).filter([remove(category, phrase)])) == 1


def test_operator_words_and_lifting_the_rule():
    assert remove_phrase_problem("velour curtain", "curtain") is not None
    assert remove_phrase_problem("velour curtain", "curtain", extra_words=["Velour"]) is None
    lifted = GroundingCore(GroundingConfig(remove_phrase_strict=False))
    lifted.add_proposals(
        ProposalSet(
            stamp=0.0,
            frame_id="cam",
            seq=0,
            valid_from=0.0,
            proposals=[remove("curtain", "curtain person")],
        )
    )
    assert len(lifted.active(0.0).proposals) == 1 and not lifted.refused


OTHER_WORD = st.from_regex(r"[a-z]{2,9}", fullmatch=True).filter(
    lambda w: w not in DESCRIPTIVE_WORDS and w not in ("curtain", "curtains", "curtaines")
)
DESCRIPTIVE = st.lists(st.sampled_from(sorted(DESCRIPTIVE_WORDS)), max_size=4)


@given(before=DESCRIPTIVE, after=DESCRIPTIVE, other=OTHER_WORD, where=st.integers(0, 8))
def test_any_other_word_anywhere_is_refused(before, after, other, where):
    words = [*before, "curtain", *after]
    assert remove_phrase_problem(" ".join(words), "curtain") is None
    words.insert(where % (len(words) + 1), other)
    assert remove_phrase_problem(" ".join(words), "curtain") is not None


# the detector side ------------------------------------------------------------------------------

# "curtain person." as BERT tokenizes it: [CLS] curtain person . [SEP]
SPANS = [np.array([1, 2])]
RULE = CategoryRule((np.array([1]),), box_threshold=0.45, text_threshold=0.35)


def test_a_remove_box_counts_only_on_its_category_tokens():
    only_person = np.array([[0.0, 0.05, 0.95, 0.0, 0.0]])
    assert len(assign_boxes(only_person, SPANS, 0.35, 0.25)) == 1  # the hole without the rule
    assert len(assign_boxes(only_person, SPANS, 0.35, 0.25, rules=[RULE])) == 0
    curtain = np.array([[0.0, 0.5, 0.95, 0.0, 0.0]])
    found = assign_boxes(curtain, SPANS, 0.35, 0.25, rules=[RULE])
    assert found.score.tolist() == [0.5]  # the category's token, not the 0.95 of "person"
    between = np.array([[0.0, 0.40, 0.0, 0.0, 0.0]])  # over box 0.35, under REMOVE's 0.45
    assert len(assign_boxes(between, SPANS, 0.35, 0.25)) == 1
    assert len(assign_boxes(between, SPANS, 0.35, 0.25, rules=[RULE])) == 0


def test_every_category_word_needs_a_token_over_the_remove_text_threshold():
    spans = [np.array([1, 2, 3])]  # "red strip curtain"
    rule = CategoryRule((np.array([2]), np.array([3])), 0.45, 0.35)
    assert (
        len(assign_boxes(np.array([[0, 0.9, 0.3, 0.9, 0]]), spans, 0.35, 0.25, rules=[rule])) == 0
    )
    kept = assign_boxes(np.array([[0, 0.0, 0.4, 0.6, 0]]), spans, 0.35, 0.25, rules=[rule])
    assert kept.score.tolist() == [0.6]
    assert (
        len(
            assign_boxes(
                np.array([[0, 0.9, 0.9, 0.9, 0]]),
                spans,
                0.35,
                0.25,
                rules=[CategoryRule((), 0.45, 0.35)],
            )
        )
        == 0
    )  # no category token


def test_function_words_no_longer_dilute_the_text_threshold():
    # "black cable on the floor": tokens 1..5, only "cable" fires (0.5); the span's mean is 0.1
    spans = [np.array([1, 2, 3, 4, 5])]
    probs = np.array([[0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0]])
    found = assign_boxes(probs, spans, box_threshold=0.35, text_threshold=0.25)
    assert found.score.tolist() == [0.5]
    assert len(assign_boxes(probs, spans, box_threshold=0.35, text_threshold=0.5)) == 0


def test_remove_thresholds_may_not_be_laxer_than_the_general_ones():
    with pytest.raises(ValueError, match="remove_box_threshold"):
        GdinoSam2Options(box_threshold=0.5, remove_box_threshold=0.4)
    with pytest.raises(ValueError, match="remove_text_threshold"):
        GdinoSam2Options(text_threshold=0.4, remove_text_threshold=0.3)


@pytest.fixture(scope="module")
def backend(tmp_path_factory):
    models = write_tiny_models(tmp_path_factory.mktemp("models"), image_size=64)
    return GdinoSam2Backend.from_options(model_dir=models, warmup_image_hw=(48, 64))


@pytest.fixture
def word_logits(backend):
    """Set query 0's logit of every prompt token by the word it lies in; others -10."""
    handles = []

    def install(prompt: str, by_word: dict[str, float]):
        enc = backend.detector.processor.tokenizer(prompt, return_offsets_mapping=True)
        spans = [(m.start(), m.end(), m.group()) for m in re.finditer(r"[a-z]+", prompt)]
        prob = []
        for a, b in enc["offset_mapping"]:  # a token's word is the one its start lies in
            word = next((w for s, e, w in spans if s <= a < e), "")
            prob.append(by_word.get(word, 0.0) if b > a else 0.0)

        def hook(module, args, out):
            logits = torch.full_like(out.logits, -10.0)
            for t, p in enumerate(prob[: logits.shape[-1]]):
                if p > 0:
                    logits[0, 0, t] = torch.logit(torch.tensor(p))
            out.logits = logits
            out.pred_boxes[0, 0] = torch.tensor([0.5, 0.5, 0.4, 0.4])
            return out

        handles.append(backend.detector.model.register_forward_hook(hook))

    yield install
    for h in handles:
        h.remove()


def frame() -> RgbImage:
    pixels = np.random.default_rng(0).integers(0, 256, (60, 80, 3), dtype=np.uint8)
    k = Intrinsics(fx=60.0, fy=60.0, cx=40, cy=30, width=80, height=60)
    return RgbImage(
        stamp=0.0, frame_id="cam", seq=0, intrinsics=k, extrinsic=Transform(), image=pixels
    )


def test_backend_clears_nothing_on_a_person_box_even_with_a_hostile_phrase(backend, word_logits):
    # the backend's own line of defence, for a phrase that got past both policies
    word_logits("curtain person.", {"person": 0.95})
    assert backend.detect(frame(), [remove("curtain", "curtain person")]) == []
    as_add = Proposal(category="person", phrase="curtain person", action="ADD", confidence=0.9)
    assert [d.score for d in backend.detect(frame(), [as_add])] == pytest.approx([0.95], abs=1e-5)


def test_backend_remove_scores_and_thresholds_on_real_tokens(backend, word_logits):
    word_logits("red strip curtains.", {"red": 0.9, "strip": 0.5, "curtains": 0.6})
    got = backend.detect(frame(), [remove("strip curtain", "red strip curtains")])
    assert [d.score for d in got] == pytest.approx([0.6], abs=1e-5)  # "red"'s 0.9 does not count
    word_logits("red strip curtains.", {"red": 0.9, "strip": 0.3, "curtains": 0.6})
    assert backend.detect(frame(), [remove("strip curtain", "red strip curtains")]) == []
