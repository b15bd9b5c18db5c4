"""The grounding core's prompt, token spans and box-to-phrase mapping, on hand-made numbers."""

import numpy as np
import pytest

from navpatch.services.grounding.phrases import (
    Assignment,
    assign_boxes,
    box_iou,
    boxes_to_pixels,
    build_prompt,
    normalize_phrase,
    select_boxes,
    token_spans,
)


def test_prompt_is_lower_case_phrases_each_ending_with_a_dot():
    phrases = [normalize_phrase(p) for p in ("Orange Traffic  Cone.", "curtain", " floor cable ")]
    prompt, ranges = build_prompt(phrases)
    assert prompt == "orange traffic cone. curtain. floor cable."
    assert [prompt[a:b] for a, b in ranges] == ["orange traffic cone", "curtain", "floor cable"]
    assert normalize_phrase("...") == ""
    with pytest.raises(ValueError, match="empty phrase"):
        build_prompt(["cone", ""])


# "a cone. floor cable." as BERT tokenizes it: [CLS] a cone . floor cable . [SEP] [PAD]
OFFSETS = np.array([(0, 0), (0, 1), (2, 6), (6, 7), (8, 13), (14, 19), (19, 20), (0, 0), (0, 0)])
SPECIAL = np.array([1, 0, 0, 0, 0, 0, 0, 1, 1], dtype=bool)


def test_token_spans_hold_the_phrase_tokens_only():
    _, ranges = build_prompt(["a cone", "floor cable"])
    spans = token_spans(OFFSETS, SPECIAL, ranges)
    assert [s.tolist() for s in spans] == [[1, 2], [4, 5]]  # no dot, no [CLS]/[SEP]
    # the model's text length cuts the prompt: tokens past it carry no logits
    cut = token_spans(OFFSETS, SPECIAL, ranges, n_tokens=5)
    assert [s.tolist() for s in cut] == [[1, 2], [4]]


def probs_for(rows: dict[int, dict[int, float]], q: int = 5, t: int = 10) -> np.ndarray:
    p = np.full((q, t), 0.01)
    for query, tokens in rows.items():
        for token, value in tokens.items():
            p[query, token] = value
    return p


SPANS = [np.array([1, 2]), np.array([4, 5]), np.array([7])]  # 3 phrases, token indices


def test_each_box_goes_to_the_phrase_whose_span_scores_highest():
    probs = probs_for(
        {
            0: {7: 0.9},  # phrase 2
            1: {1: 0.6, 2: 0.5, 4: 0.7},  # mean 0.55 (phrase 0) beats 0.355 (phrase 1)
            2: {4: 0.3, 5: 0.3},  # best token 0.30 <= box threshold 0.35: dropped
            3: {0: 0.99, 9: 0.99},  # high only on tokens of no phrase ([CLS], padding)
        }
    )
    found = assign_boxes(probs, SPANS, box_threshold=0.35, text_threshold=0.25)
    assert found.query.tolist() == [0, 1]  # best score first
    assert found.phrase.tolist() == [2, 0]
    assert found.score == pytest.approx([0.9, 0.6])  # best token inside its own phrase


def test_text_threshold_applies_per_token_not_to_the_span_mean():
    probs = probs_for({0: {4: 0.5, 5: 0.01}})  # phrase 1: max 0.5, mean 0.255
    for score in ("mean", "max"):  # the phrase score picks the phrase; the test is per token
        kept = assign_boxes(probs, SPANS, 0.35, 0.3, phrase_score=score)
        assert kept.phrase.tolist() == [1] and kept.score.tolist() == [0.5]
        assert len(assign_boxes(probs, SPANS, 0.35, 0.5, phrase_score=score)) == 0  # 0.5 !> 0.5
    assert len(assign_boxes(probs, SPANS, box_threshold=0.5, text_threshold=0.0)) == 0  # 0.5 !> 0.5


def test_shared_word_mean_separates_phrases_max_ties_to_the_first():
    # "floor cable. floor mat.": tokens 1, 2 and 3, 4; a mat's box scores both "floor"s alike
    spans = [np.array([1, 2]), np.array([3, 4])]
    probs = probs_for({0: {1: 0.9, 2: 0.1, 3: 0.9, 4: 0.8}})
    assert assign_boxes(probs, spans, 0.35, 0.25).phrase.tolist() == [1]
    assert assign_boxes(probs, spans, 0.35, 0.25, phrase_score="max").phrase.tolist() == [0]


def test_no_phrase_or_no_query_gives_nothing_and_a_truncated_phrase_gets_no_box():
    probs = probs_for({0: {1: 0.9}})
    assert len(assign_boxes(probs, [], 0.35, 0.25)) == 0
    assert len(assign_boxes(np.zeros((0, 10)), SPANS, 0.35, 0.25)) == 0
    found = assign_boxes(probs, [np.array([], dtype=int), np.array([1])], 0.35, 0.25)
    assert found.phrase.tolist() == [1]
    with pytest.raises(ValueError, match="phrase_score"):
        assign_boxes(probs, SPANS, 0.35, 0.25, phrase_score="median")


def test_boxes_to_pixels_by_hand():
    boxes = boxes_to_pixels(np.array([[0.5, 0.5, 0.2, 0.4], [0.95, 0.1, 0.2, 0.4]]), 100, 50)
    np.testing.assert_allclose(boxes, [[40, 15, 60, 35], [85, 0, 100, 15]])  # second clipped


def test_iou_by_hand():
    a = np.array([[0, 0, 10, 10]], dtype=float)
    b = np.array([[5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 0, 5]], dtype=float)
    assert box_iou(a, b)[0].tolist() == pytest.approx([50 / 150, 0.0, 0.0])


def test_select_suppresses_same_phrase_duplicates_drops_empty_boxes_and_caps():
    boxes = np.array(
        [
            [0, 0, 10, 10],  # q0 phrase 0
            [1, 0, 11, 10],  # q1 phrase 0, IoU 0.82 with q0: duplicate
            [1, 0, 11, 10],  # q2 phrase 1, same place, other phrase: kept
            [5, 5, 5, 9],  # q3 empty box
            [30, 30, 40, 40],  # q4 phrase 0 elsewhere
        ],
        dtype=float,
    )
    found = Assignment(np.arange(5), np.array([0, 0, 1, 0, 0]), np.linspace(0.9, 0.5, 5))
    kept, kept_boxes = select_boxes(found, boxes, nms_iou=0.8, max_boxes=10)
    assert kept.query.tolist() == [0, 2, 4]
    assert kept_boxes.tolist() == boxes[[0, 2, 4]].tolist()
    assert select_boxes(found, boxes, nms_iou=1.0, max_boxes=10)[0].query.tolist() == [0, 1, 2, 4]
    assert select_boxes(found, boxes, nms_iou=0.8, max_boxes=2)[0].query.tolist() == [0, 2]
    none, none_boxes = select_boxes(Assignment(*(np.zeros(0, int),) * 3), boxes, 0.8, 4)
    assert len(none) == 0 and none_boxes.shape == (0, 4)
