"""The project's GroundingDINO box decoding against transformers' own post-processing.

One forward pass of the tiny random detector (``hf_tiny``) is captured by a forward hook, and the
boxes ``GdinoSam2Backend.find_boxes`` keeps are compared with what
``GroundingDinoProcessor.post_process_grounded_object_detection`` makes of that same output:
pixel boxes (x0, y0, x1, y1) and box scores (the best token probability).

The two differ by design in which tokens count. transformers scores a box over every token of the
prompt, [CLS], the dots and [SEP] included; NavPatch over its phrase's own tokens (so a box that
only fires on a dot is nobody's). With those other tokens' logits pushed to -inf in the captured
output (the project never reads them) the definitions coincide and the single-phrase results must
be the same list. Unmasked, every project box must still be one of transformers' with a score no
higher, and equal where transformers' best token lies in the phrase. With several phrases
transformers gives one score over all phrases; a box's project score must be its own phrase's best
probability, and transformers' the best over all of them. Which text threshold applies, and how
(GroundingDINO's per-token test, REMOVE's own thresholds), is not compared: text_threshold 0.
transformers' boxes are not clipped to the image; NavPatch's are, so transformers' are clipped
before comparing.
"""

import numpy as np
import PIL  # noqa: F401  (the grounding extra: a missing one fails here, never skips)
import pytest
import torch

from navpatch.services.grounding.gdino_sam2 import GdinoSam2Backend
from navpatch.services.grounding.hf_tiny import write_tiny_models

H, W = 96, 128
DOT, CLS, SEP = 1012, 101, 102


@pytest.fixture(scope="module")
def backend(tmp_path_factory):
    root = write_tiny_models(tmp_path_factory.mktemp("models"), image_size=64)
    opts = {"text_threshold": 0.0, "nms_iou": 1.0, "max_boxes": 1000, "warmup": False}
    return GdinoSam2Backend.from_options(model_dir=root, device="cpu", **opts)


def phrase_positions(ids: list[int]) -> list[list[int]]:
    """Token positions of each phrase: the runs between [CLS], the dots and [SEP]."""
    runs, run = [], []
    for i, t in enumerate(ids):
        if t in (DOT, SEP):
            if run:
                runs.append(run)
            run = []
        elif t != CLS:
            run.append(i)
    return runs


def run_both(backend, phrases, mask_others: bool, box_threshold: float | None = None):
    """One detector pass: the project's (assignment, boxes), transformers' (scores, boxes, best
    token, query index of each), the prompt's token ids, the captured (Q, T) probabilities."""
    captured = {}

    def hook(module, args, kwargs, out):
        ids = kwargs["input_ids"][0].tolist()
        if mask_others:
            keep = torch.zeros(out.logits.shape[-1], dtype=torch.bool)
            keep[[i for run in phrase_positions(ids) for i in run]] = True
            out.logits = out.logits.masked_fill(~keep, float("-inf"))
        captured.update(out=out, ids=ids)
        return out

    image = np.random.default_rng(3).integers(0, 256, (H, W, 3), dtype=np.uint8)
    handle = backend.detector.model.register_forward_hook(hook, with_kwargs=True)
    try:
        if box_threshold is not None:
            backend.options = backend.options.model_copy(update={"box_threshold": box_threshold})
        found, boxes = backend.find_boxes(image, phrases)
    finally:
        handle.remove()
    out, ids = captured["out"], captured["ids"]
    threshold = backend.options.box_threshold
    (ref,) = backend.detector.processor.post_process_grounded_object_detection(
        out, torch.tensor([ids]), threshold=threshold, text_threshold=0.0, target_sizes=[(H, W)]
    )
    probs = out.logits[0].float().sigmoid()  # what both post-processings start from
    keep = probs.max(-1).values > threshold  # the queries transformers kept, in its order
    best_token = probs[keep].argmax(-1).numpy()
    ref_boxes = np.clip(ref["boxes"].numpy(), 0, [W, H, W, H])
    ref_query = np.flatnonzero(keep.numpy())
    return (found, boxes), (ref["scores"].numpy(), ref_boxes, best_token, ref_query), ids, probs


def threshold_for(backend, phrases, keep: int) -> float:
    """A box threshold that lets about ``keep`` of the random model's boxes through."""
    _, _, ids, probs = run_both(backend, phrases, mask_others=True, box_threshold=0.0)
    span = [i for run in phrase_positions(ids) for i in run]
    return float(np.sort(probs.numpy()[:, span].max(1))[-keep - 1])


def row(query: int, ref_query: np.ndarray) -> int:
    """Where transformers' results hold the box of ``query``."""
    (hit,) = np.flatnonzero(ref_query == query)
    return int(hit)


def test_single_phrase_boxes_and_scores_equal_transformers(backend):
    phrases = ["orange traffic cone"]
    thr = threshold_for(backend, phrases, keep=8)
    (found, boxes), (scores, ref_boxes, _, ref_query), _, _ = run_both(backend, phrases, True, thr)
    assert len(found) == len(scores) >= 8
    order = np.argsort(-scores, kind="stable")  # NavPatch lists best first
    np.testing.assert_array_equal(found.query, ref_query[order])
    np.testing.assert_allclose(found.score, scores[order], rtol=0, atol=1e-6)
    np.testing.assert_allclose(boxes, ref_boxes[order], rtol=0, atol=1e-3)
    assert (found.phrase == 0).all()


def test_single_phrase_unmasked_boxes_are_transformers_own(backend):
    phrases = ["orange traffic cone"]
    thr = threshold_for(backend, phrases, keep=8)
    (found, boxes), (scores, ref_boxes, best, ref_query), ids, _ = run_both(
        backend, phrases, False, thr
    )
    span = phrase_positions(ids)[0]
    assert len(found) >= 1
    same = 0
    for q, box, score in zip(found.query, boxes, found.score, strict=True):
        k = row(q, ref_query)  # every project box is one transformers keeps
        np.testing.assert_allclose(box, ref_boxes[k], rtol=0, atol=1e-3)
        assert score <= scores[k] + 1e-6  # transformers' max also runs over [CLS], "." and [SEP]
        if best[k] in span:
            assert score == pytest.approx(scores[k], abs=1e-6)
            same += 1
    assert same >= 1


def test_several_phrases_compare_box_by_box(backend):
    phrases = ["orange traffic cone", "hanging fabric curtain", "black cable on the floor"]
    thr = threshold_for(backend, phrases, keep=12)
    (found, boxes), (scores, ref_boxes, _, ref_query), ids, probs = run_both(
        backend, phrases, True, thr
    )
    runs = phrase_positions(ids)
    assert [len(r) for r in runs] == [3, 3, 5]
    assert len(found) >= 3
    for q, box, score, k in zip(found.query, boxes, found.score, found.phrase, strict=True):
        i = row(q, ref_query)  # every project box is one transformers keeps, same pixels
        np.testing.assert_allclose(box, ref_boxes[i], rtol=0, atol=1e-3)
        own = probs[q, runs[k]].max().item()
        assert score == pytest.approx(own, abs=1e-6)  # its own phrase's best probability
        assert score <= scores[i] + 1e-6  # transformers': the best over all phrases
