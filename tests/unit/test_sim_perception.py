"""The simulated perception: its error rates match their parameters, and it is reproducible.

Over 300 lines because each error rate gets its own statistical check.

Rates are checked over many draws against the parameter within 3 binomial (or Poisson) standard
deviations; the frames are small and the reference resolution is set to their size, so the pixel
areas in a test are the areas of the error-model file.
"""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from testkit import quiet_error_models

from navpatch.shared.backends import ensure_backend_registered
from navpatch.shared.messages import Proposal, RgbImage
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel, Intrinsics, Transform
from navpatch.sim.backends import SimGroundingBackend, SimVlmBackend
from navpatch.sim.error_formulas import (
    bleed_mask,
    ellipse_mask,
    false_positive_rates,
    recall_probability,
)
from navpatch.sim.error_models import DEFAULT_PATH, backend_rng, load_error_models, trial_seed
from navpatch.sim.truth import (
    AnswerRecord,
    FrameTruth,
    ObjectTruth,
    PerceptionState,
    TruthStore,
    register_truth,
    unregister_truth,
)

H, W = 60, 80
RATE_HZ = 6.0
CONE = ObjectTruth(
    0,
    "traffic cone",
    "orange traffic cone",
    Action.EXTEND,
    ExtendMode.AROUND,
    ExtentLevel.MEDIUM,
    distance_m=3.0,
)
CURTAIN = ObjectTruth(1, "curtain", "grey curtain", Action.REMOVE, distance_m=2.5)
CABLE = ObjectTruth(2, "floor cable", "black floor cable", Action.ADD, distance_m=1.5)
CHAIR = ObjectTruth(3, "chair", "chair", None, distance_m=2.0)


def params(**values):
    """The default error models at this test's resolution, all optional errors off unless set;
    the recall size at its reasoned 150 px, which the areas here use."""
    return quiet_error_models(H * W, **values)


CERTAIN = {"grounding.recall.max": 1.0, "grounding.recall.area50_px": 1e-3}
"""Recall overrides that make every visible object found."""


def rect(inst, index, y0, y1, x0, x1):
    inst[y0:y1, x0:x1] = index + 1


def store_of(frames):
    store = TruthStore(capacity=10_000)
    for f in frames:
        store.put(f)
    return store


def frames(n, instance, objects, yaw=0.0, depth=None, start=0):
    return [
        FrameTruth(s, s / RATE_HZ, instance, tuple(objects), yaw, depth)
        for s in range(start, start + n)
    ]


def image(seq):
    intr = Intrinsics(fx=60.0, fy=60.0, cx=W / 2, cy=H / 2, width=W, height=H)
    return RgbImage(
        stamp=seq / RATE_HZ,
        frame_id="camera",
        seq=seq,
        intrinsics=intr,
        extrinsic=Transform(),
        image=np.zeros((H, W, 3), np.uint8),
    )


def scene():
    """A cone (150 px), a curtain at the left border, a tiny cable (6 px), a chair."""
    inst = np.zeros((H, W), np.int32)
    rect(inst, 0, 20, 35, 30, 40)
    rect(inst, 1, 10, 50, 0, 12)
    rect(inst, 2, 55, 57, 60, 63)
    rect(inst, 3, 5, 15, 60, 75)
    depth = np.full((H, W), 6.0, np.float32)
    depth[inst == 1] = 3.0
    depth[inst == 2] = 2.5
    return inst, [CONE, CURTAIN, CABLE, CHAIR], depth


def proposal(obj, action=None):
    action = action or obj.action
    extend = action is Action.EXTEND
    return Proposal(
        category=obj.category,
        phrase=obj.phrase,
        action=action,
        confidence=0.9,
        mode=ExtendMode.AROUND if extend else None,
        extent=ExtentLevel.SMALL if extend else None,
    )


def within_3_sigma(rate, p, n):
    return abs(rate - p) <= 3 * math.sqrt(p * (1 - p) / n) + 1e-9


# error-model file ------------------------------------------------------------------------------


def test_every_parameter_in_the_file_carries_its_reason():
    for line in DEFAULT_PATH.read_text().splitlines():
        if re.match(r"^\s*[\w.]+:\s*\S", line) and not line.strip().startswith("#"):
            assert "#" in line, f"no reason given for: {line.strip()}"


def test_file_is_calibrated_by_its_protocol():
    p = load_error_models()
    cal = p.calibration
    assert cal.status == "calibrated" and cal.target == "frame-wise"
    # the record holds the values in force, each on the grid stated before the run
    assert cal.record["values"] == {
        "grounding.recall.area50_px": p.grounding.recall.area50_px,
        "grounding.false_positives.scale": p.grounding.false_positives.scale,
    }
    assert all(v in cal.grid[k] for k, v in cal.record["values"].items())
    assert p.calibration.target == "frame-wise"
    assert p.calibration.target_row == {
        "SR": 70.0,
        "FCR": 68.4,
        "FCR_patch": 68.4,
        "MCR": 22.4,
        "PUR": 95.4,
    }
    assert p.vlm.latency.median_s == 1.801 and p.grounding.latency.median_s == 0.1311
    for path, values in p.calibration.grid.items():
        for v in values:
            p.with_values({path: v})  # every grid point is a valid file
    with pytest.raises(KeyError):
        p.with_values({"grounding.recall.nope": 1})


def test_recall_and_false_positive_formulas_by_hand():
    r = load_error_models().grounding.recall
    assert recall_probability(r.area50_px, r) == pytest.approx(r.max / 2)
    a = r.area50_px * math.exp(r.log_width)
    assert recall_probability(a, r) == pytest.approx(r.max / (1 + math.exp(-1)))
    assert recall_probability(4 * r.area50_px, r, scale=4.0) == pytest.approx(r.max / 2)
    assert recall_probability(0, r) == 0.0
    reasoned = {"grounding.false_positives.scale": 1.0}  # the calibration multiplies these
    fp = load_error_models(overrides=reasoned).grounding.false_positives
    base, stale, per = false_positive_rates(fp, math.pi / 2, [1.0, 6.0])
    assert base == pytest.approx(0.02) and stale == pytest.approx(0.15 * math.pi / 2)
    assert per == pytest.approx([0.0, 0.16])


def test_mask_formulas_by_hand():
    disc = ellipse_mask((101, 101), (50.0, 50.0), math.pi * 20**2, 1.0)
    assert disc.sum() == pytest.approx(math.pi * 400, rel=0.02)
    assert disc[50, 70] and not disc[50, 71] and disc[30, 50] and not disc[29, 50]
    wide = ellipse_mask((101, 101), (50.0, 50.0), math.pi * 200, 2.0)  # semi-axes 20 and 10
    assert wide[50, 70] and not wide[50, 71] and wide[40, 50] and not wide[39, 50]
    mask = np.zeros((5, 7), bool)
    mask[2, 3] = True
    depth = np.full((5, 7), 3.0, np.float32)
    depth[2, 2], depth[2, 4], depth[1, 3] = 1.0, 0.0, 2.8  # nearer, invalid, within tolerance
    grown = bleed_mask(mask, depth, 1, 0.25)
    assert grown[2, 3] and grown[2, 4] and grown[1, 3] and grown[3, 3] and not grown[2, 2]
    assert bleed_mask(mask, None, 1, 0.25).sum() == 5


def test_rng_streams_and_trial_seeds():
    a, b = backend_rng(7, "sim-vlm").random(4), backend_rng(7, "sim-vlm").random(4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, backend_rng(7, "sim-grounding").random(4))
    p = load_error_models()
    assert trial_seed(p, "Mixed-A", 3) == trial_seed(p, "Mixed-A", 3)
    evaluation = {trial_seed(p, lay, i) for lay in ("Mixed-A", "Mixed-B") for i in range(10)}
    calibration = {trial_seed(p, lay, i, True) for lay in ("Mixed-A", "Mixed-B") for i in range(10)}
    assert len(evaluation) == 20 and not evaluation & calibration


# VLM -------------------------------------------------------------------------------------------


def vlm_answers(n, p, objects=(CONE,), seed=0):
    inst = np.zeros((H, W), np.int32)
    for k, obj in enumerate(objects):
        rect(inst, obj.index, 5, 20, 5 + 15 * k, 15 + 15 * k)
    store = store_of(frames(n, inst, objects))
    vlm = SimVlmBackend(store, params=p, seed=seed, state=PerceptionState())
    return [vlm.propose(image(s)) for s in range(n)], vlm


def test_vlm_miss_rate_matches_its_parameter():
    n = 2000
    answers, vlm = vlm_answers(n, params(**{"vlm.miss_probability": 0.2}))
    missed = sum(not a.proposals for a in answers)
    assert within_3_sigma(missed / n, 0.2, n)
    assert vlm.state.counters["vlm_missed"] == missed


def test_wrong_action_rate_and_targets():
    n = 2000
    p = params(**{"vlm.miss_probability": 0.0, "vlm.wrong_action_probability": 0.3})
    answers, _ = vlm_answers(n, p, objects=(CONE, CURTAIN, CABLE))
    by_truth = {CONE.category: CONE, CURTAIN.category: CURTAIN, CABLE.category: CABLE}
    wrong = 0
    for a in answers:
        assert len(a.proposals) == 3
        for q in a.proposals:
            truth = by_truth[q.category]
            if q.action is not truth.action:
                wrong += 1
                assert q.action in p.vlm.wrong_action_to[truth.action]
            if q.action is Action.EXTEND:
                assert q.mode is not None and q.extent is not None
    assert within_3_sigma(wrong / (3 * n), 0.3, 3 * n)
    remove_wrong = {q.action for a in answers for q in a.proposals if q.category == "curtain"}
    assert remove_wrong == {Action.REMOVE, Action.ADD}


def test_confidence_jitter_and_latency_median():
    n = 2000
    answers, _ = vlm_answers(n, params(**{"vlm.miss_probability": 0.0}))
    conf = np.array([a.proposals[0].confidence for a in answers])
    c = load_error_models().vlm.confidence
    below = 0.5 * (1 + math.erf((0.65 - c.base) / c.sigma / math.sqrt(2)))
    right = np.array([a.proposals[0].action is Action.EXTEND for a in answers])
    assert within_3_sigma(float((conf[right] < 0.65).mean()), below, int(right.sum()))
    assert conf.min() >= 0.0 and conf.max() <= 1.0
    latency = np.median([a.latency_s for a in answers])
    assert latency == pytest.approx(1.801, abs=0.04)


def test_vlm_proposes_visible_actionable_categories_once():
    inst = np.zeros((H, W), np.int32)
    two_cones = ObjectTruth(
        4, CONE.category, CONE.phrase, CONE.action, CONE.mode, CONE.extent, distance_m=4.0
    )
    rect(inst, 0, 5, 20, 5, 15)
    rect(inst, 4, 30, 40, 5, 10)
    rect(inst, 2, 50, 52, 40, 44)  # 8 px: below min_visible_px
    rect(inst, 3, 5, 20, 40, 60)  # distractor: no action
    objects = [CONE, CURTAIN, CABLE, CHAIR, two_cones]  # curtain out of view
    overrides = {"reference_image_px": H * W, "vlm.min_visible_px": 20, "vlm.miss_probability": 0}
    vlm = SimVlmBackend(store_of(frames(1, inst, objects)), params=overrides)  # dotted overrides
    answer = vlm.propose(image(0))
    assert [q.category for q in answer.proposals] == ["traffic cone"]
    assert vlm.state.answers[-1].categories == {"traffic cone"}


# grounding -------------------------------------------------------------------------------------


def grounding_run(p, n, instance, objects, yaw=0.0, depth=None, seed=0, props=None):
    store = store_of(frames(n, instance, objects, yaw, depth))
    state = PerceptionState()
    state.record_answer(AnswerRecord(0, 0.0, 0.0, 0.0, frozenset(_cats(objects))))
    g = SimGroundingBackend(store, params=p, seed=seed, state=state)
    props = props if props is not None else [proposal(o) for o in objects if o.action]
    return [g.detect(image(s), props) for s in range(n)], g


def _cats(objects):
    return {o.category for o in objects}


def test_recall_at_the_half_area_is_half_the_maximum():
    n = 2000
    inst = np.zeros((H, W), np.int32)
    rect(inst, 0, 20, 35, 30, 40)  # 150 px = area50_px at the reference resolution
    p = params()
    out, _ = grounding_run(p, n, inst, [CONE])
    rate = sum(len(d) for d in out) / n
    assert within_3_sigma(rate, p.grounding.recall.max / 2, n)


def test_misses_persist_but_keep_their_rate():
    n = 3000
    inst = np.zeros((H, W), np.int32)
    rect(inst, 0, 20, 35, 30, 40)
    out, _ = grounding_run(params(**{"grounding.recall.correlation_time_s": 0.5}), n, inst, [CONE])
    hits = np.array([len(d) for d in out], dtype=float)
    assert abs(hits.mean() - 0.475) < 0.05
    flips = float(np.mean(hits[1:] != hits[:-1]))
    assert flips < 0.8 * 2 * 0.475 * 0.525  # independent draws would flip this often


def test_false_detections_grow_with_distance():
    n = 1500
    inst = np.zeros((H, W), np.int32)
    rect(inst, 0, 20, 35, 30, 40)
    p = params(**{"grounding.false_positives.scale": 1.0, "grounding.recall.area50_px": 1e9})
    counts = {}
    for d in (1.0, 6.0):
        cone = ObjectTruth(0, CONE.category, CONE.phrase, CONE.action, CONE.mode, CONE.extent, d)
        out, g = grounding_run(p, n, inst, [cone])
        drawn = sum(v for k, v in g.state.counters.items() if k in ("false_base", "false_distance"))
        lam = 0.02 + 0.04 * max(0.0, d - 2.0)
        assert abs(drawn / n - lam) <= 3 * math.sqrt(lam / n)
        counts[d] = sum(len(x) for x in out)
    assert counts[6.0] > 3 * counts[1.0]


def test_false_detections_grow_with_staleness_on_unrelated_regions():
    n = 1500
    inst, objects, depth = scene()
    p = params(**{"grounding.false_positives.scale": 1.0})
    cable_only = [proposal(CABLE)]
    results = {}
    for yaw in (0.0, math.pi / 2):
        out, g = grounding_run(p, n, inst, objects, yaw, depth, props=cable_only)
        results[yaw] = g.state.counters["false_stale"]
        for dets in out:
            for det in dets:
                assert det.category == "floor cable"
    lam = 0.15 * math.pi / 2
    assert results[0.0] == 0
    assert abs(results[math.pi / 2] / n - lam) <= 3 * math.sqrt(lam / n)


def test_staleness_is_measured_from_the_vlm_answer_in_force():
    state = PerceptionState()
    state.record_answer(AnswerRecord(0, 0.0, 1.8, 3.1, frozenset({"curtain", "traffic cone"})))
    state.record_answer(AnswerRecord(30, 5.0, 6.9, 0.0, frozenset({"curtain"})))
    assert state.staleness_rad(3.0, ["Curtain"], -3.1) == pytest.approx(math.tau - 6.2)
    assert state.staleness_rad(7.0, ["curtain"], 0.5) == pytest.approx(0.5)
    assert state.staleness_rad(7.0, ["traffic cone"], 3.0) == pytest.approx(0.1)
    assert state.staleness_rad(1.0, ["curtain"], 1.0) == 0.0
    assert state.counters["staleness_unknown"] == 1


def test_vlm_and_grounding_share_state_through_a_registered_truth():
    inst, objects, depth = scene()
    truth = frames(60, inst, objects, 0.0, depth) + frames(30, inst, objects, 1.0, depth, 60)
    register_truth("trial-test", store_of(truth))
    try:
        vlm = ensure_backend_registered("vlm", "sim").resolve()(
            truth="trial-test", seed=3, params=params(**{"vlm.miss_probability": 0.0})
        )
        ground = ensure_backend_registered("grounding", "sim").resolve()(
            truth="trial-test", seed=3, params=params()
        )
    finally:
        unregister_truth("trial-test")
    assert vlm.state is ground.state
    answer = vlm.propose(image(0))
    assert answer.proposals
    ground.detect(image(70), answer.proposals)  # 11.7 s: the answer is in force, camera turned
    assert ground.state.staleness_rad(70 / RATE_HZ, ["curtain"], 1.0) == pytest.approx(1.0)
    assert ground.state.grounding_latency_s[70] == ground.last_latency_s
    assert "staleness_unknown" not in ground.state.counters


def test_grounding_latency_median():
    inst, objects, depth = scene()
    _, g = grounding_run(params(), 1000, inst, objects, depth=depth)
    assert np.median(list(g.state.grounding_latency_s.values())) == pytest.approx(0.1311, abs=0.003)


def test_no_detection_without_a_proposal():
    inst, objects, depth = scene()
    p = params(**{"grounding.false_positives.scale": 3.0})
    out, _ = grounding_run(p, 200, inst, objects, 1.0, depth, props=[proposal(CONE)])
    assert {d.category for dets in out for d in dets} == {"traffic cone"}
    assert grounding_run(p, 5, inst, objects, props=[])[0] == [[]] * 5


def test_bleed_goes_only_to_similar_or_farther_depth():
    inst = np.zeros((H, W), np.int32)
    rect(inst, 0, 20, 40, 30, 40)
    rect(inst, 3, 20, 40, 40, 50)  # a chair right of the cone, nearer to the camera
    depth = np.full((H, W), 6.0, np.float32)
    depth[inst == 1] = 3.0
    depth[inst == 4] = 1.0
    p = params(**{"grounding.bleed.probability": 1.0, **CERTAIN})
    out, _ = grounding_run(p, 50, inst, [CONE, CHAIR], depth=depth)
    cone = inst == 1
    for dets in out:
        (det,) = dets
        mask = det.mask.to_array()
        assert mask[cone].all() and mask.sum() > cone.sum()
        assert not mask[inst == 4].any()


def test_border_cut_trims_a_truncated_mask():
    inst = np.zeros((H, W), np.int32)
    rect(inst, 1, 10, 50, 0, 20)
    p = params(**{"grounding.border_cut.probability": 1.0, **CERTAIN})
    out, _ = grounding_run(p, 100, inst, [CURTAIN])
    cuts = set()
    for dets in out:
        (det,) = dets
        cols = np.flatnonzero(det.mask.to_array().any(axis=0))
        cuts.add(int(cols[0]))
        assert cols[-1] == 19
    assert cuts <= set(range(2, 13)) and len(cuts) > 5


def test_same_seed_same_answers_and_detections():
    inst, objects, depth = scene()
    p = params(**{"grounding.false_positives.scale": 2.0, "grounding.bleed.probability": 0.5})

    def run(seed):
        out, _ = grounding_run(p, 60, inst, objects, 0.7, depth, seed=seed)
        answers, _ = vlm_answers(30, p, objects=(CONE, CURTAIN), seed=seed)
        dets = [(d.category, d.box, d.score, d.mask.bits.tobytes()) for x in out for d in x]
        return dets, [a.proposals for a in answers], [a.latency_s for a in answers]

    assert run(5) == run(5)
    assert run(5) != run(6)


@settings(max_examples=25, deadline=None)
@given(
    boxes=st.lists(
        st.tuples(
            st.integers(0, H - 1), st.integers(1, 30), st.integers(0, W - 1), st.integers(1, 30)
        ),
        min_size=1,
        max_size=4,
    ),
    seed=st.integers(0, 2**16),
    yaw=st.floats(-math.pi, math.pi),
)
def test_masks_are_image_sized_and_boxes_bound_them(boxes, seed, yaw):
    objects = [CONE, CURTAIN, CABLE, CHAIR][: len(boxes)]
    inst = np.zeros((H, W), np.int32)
    for obj, (y, h, x, w) in zip(objects, boxes, strict=False):
        rect(inst, obj.index, y, y + h, x, x + w)
    depth = np.where(inst > 0, 2.0, 5.0).astype(np.float32)
    p = params(
        **{
            "grounding.false_positives.scale": 3.0,
            "grounding.bleed.probability": 0.5,
            "grounding.border_cut.probability": 0.5,
        }
    )
    out, _ = grounding_run(p, 6, inst, objects, yaw, depth, seed=seed)
    for dets in out:
        for det in dets:
            mask = det.mask.to_array()
            assert mask.shape == (H, W) and mask.sum() >= 5
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            assert det.box == (cols[0], rows[0], cols[-1] + 1, rows[-1] + 1)
            assert 0.35 <= det.score <= 1.0


def test_truth_rejects_inconsistent_frames():
    inst = np.zeros((H, W), np.int32)
    inst[0, 0] = 9
    with pytest.raises(ValueError, match="no object"):
        FrameTruth(0, 0.0, inst, (CONE,), 0.0)
    with pytest.raises(ValueError, match="depth"):
        FrameTruth(0, 0.0, np.zeros((H, W), np.int32), (CONE,), 0.0, np.zeros((2, 2)))
    assert ObjectTruth(5, "cone", "cone", "EXTEND", "AROUND", "small").action is Action.EXTEND
    with pytest.raises(ValueError, match="needs a mode"):
        ObjectTruth(5, "cone", "cone", "EXTEND")
    with pytest.raises(KeyError, match="seq 4"):
        TruthStore().truth(4)
