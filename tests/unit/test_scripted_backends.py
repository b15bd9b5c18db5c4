"""The scripted VLM and grounding backends: entry selection, file validation, perfect detection."""

from __future__ import annotations

import numpy as np
import pytest

from navpatch.services.grounding.scripted import ScriptedGroundingBackend
from navpatch.services.vlm.scripted import ScriptedVlmBackend, ScriptError
from navpatch.shared.backends import build_backend, ensure_backend_registered
from navpatch.shared.messages import Proposal, RgbImage
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel, Intrinsics, Transform
from navpatch.synthetic.backends import scripted_grounding, scripted_vlm
from navpatch.synthetic.scenario import CABLE_ID, CONE_ID, SyntheticScenario


def _image(stamp: float = 0.0, seq: int = 0, h: int = 20, w: int = 30) -> RgbImage:
    return RgbImage(
        stamp=stamp,
        frame_id="cam",
        seq=seq,
        intrinsics=Intrinsics(fx=20, fy=20, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h),
        extrinsic=Transform(),
        image=np.zeros((h, w, 3), np.uint8),
    )


def _answer(stamp: float, category: str, latency: float = 1.8) -> dict:
    return {
        "stamp": stamp,
        "latency_s": latency,
        "proposals": [
            {"category": category, "phrase": category, "action": "ADD", "confidence": 0.9}
        ],
    }


# scripted VLM -------------------------------------------------------------------------------------


def test_vlm_answers_with_the_last_entry_not_after_the_image():
    vlm = ScriptedVlmBackend(
        script={"answers": [_answer(1.0, "a", 1.5), _answer(5.0, "b"), _answer(10.0, "c")]}
    )
    assert vlm.propose(_image(0.5)).proposals == []
    expected = {
        1.0: ("a", 1.5),
        4.99: ("a", 1.5),
        5.0: ("b", 1.8),
        9.0: ("b", 1.8),
        10.0: ("c", 1.8),
        99.0: ("c", 1.8),
    }
    for stamp, (category, latency) in expected.items():
        answer = vlm.propose(_image(stamp))
        assert [p.category for p in answer.proposals] == [category], stamp
        assert answer.latency_s == latency


def test_vlm_accepts_a_bare_list_and_returns_copies():
    vlm = ScriptedVlmBackend(script=[_answer(0.0, "a")])
    first = vlm.propose(_image(1.0)).proposals[0]
    first.phrase = "changed"
    assert vlm.propose(_image(1.0)).proposals[0].phrase == "a"
    assert ensure_backend_registered("vlm", "scripted").factory is scripted_vlm
    assert ensure_backend_registered("grounding", "scripted").factory is scripted_grounding


def test_vlm_reads_the_synthetic_script_from_a_file(tmp_path):
    scenario = SyntheticScenario()
    path = scenario.write_vlm_script(tmp_path / "vlm.yaml")
    vlm = ScriptedVlmBackend(script_path=str(path))
    answer = vlm.propose(_image(0.0))
    assert answer.latency_s == pytest.approx(1.8)
    by_category = {p.category: p for p in answer.proposals}
    assert by_category["traffic cone"].mode is ExtendMode.AROUND
    assert by_category["traffic cone"].extent is ExtentLevel.MEDIUM
    assert by_category["curtain"].action is Action.REMOVE
    assert by_category["box"].confidence < 0.65
    # backend "scripted" with no script is the same synthetic script
    default = build_backend("vlm", "scripted").propose(_image(0.0))
    assert default.proposals == answer.proposals


@pytest.mark.parametrize(
    ("entry", "words"),
    [
        (
            {
                "stamp": 5.0,
                "latency_s": 1.0,
                "proposals": [{"category": "x", "phrase": "x", "action": "FLY", "confidence": 0.9}],
            },
            ["answer 1", "stamp 5.0", "proposals.0.action"],
        ),
        (
            {
                "stamp": 5.0,
                "latency_s": 1.0,
                "proposals": [
                    {"category": "x", "phrase": "x", "action": "EXTEND", "confidence": 0.9}
                ],
            },
            ["answer 1", "mode and an extent"],
        ),
        ({"stamp": 5.0, "proposals": []}, ["answer 1", "latency_s"]),
        ({"stamp": 5.0, "latency_s": 1.0, "proposals": [], "extra": 1}, ["answer 1", "extra"]),
        ({"stamp": 0.5, "latency_s": 1.0, "proposals": []}, ["answer 1", "must not decrease"]),
        ("nonsense", ["answer 1"]),
    ],
)
def test_vlm_malformed_script_names_the_bad_entry(tmp_path, entry, words):
    import yaml

    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"answers": [_answer(1.0, "a"), entry]}))
    with pytest.raises(ScriptError) as err:
        ScriptedVlmBackend(script_path=str(path))
    message = str(err.value)
    assert str(path) in message
    for word in words:
        assert word in message


def test_vlm_unreadable_or_shapeless_scripts_fail_clearly(tmp_path):
    with pytest.raises(ScriptError, match="cannot read"):
        ScriptedVlmBackend(script_path=str(tmp_path / "missing.yaml"))
    with pytest.raises(ScriptError, match="answers"):
        ScriptedVlmBackend(script={"entries": []})
    with pytest.raises(ScriptError, match="list of answers"):
        ScriptedVlmBackend(script=42)
    with pytest.raises(ValueError, match="one of them"):
        ScriptedVlmBackend()  # the synthetic default is backend "scripted"'s, not the mechanism's


# scripted grounding ------------------------------------------------------------------------------


def _ground_truth() -> tuple[np.ndarray, dict[int, str]]:
    ids = np.zeros((20, 30), np.int32)
    ids[2:6, 3:9] = 1  # a cone, 24 px
    ids[10:18, 20:25] = 2  # another cone, 40 px
    ids[15:17, 2:4] = 3  # a tiny cone, 4 px
    ids[0:4, 25:30] = 5  # a curtain, 20 px
    return ids, {1: "Traffic Cone", 2: "traffic cone", 3: "traffic cone", 5: "curtain", 9: "cable"}


CONE = Proposal(
    category="traffic cone",
    phrase="orange cone",
    action=Action.EXTEND,
    confidence=0.9,
    mode=ExtendMode.AROUND,
    extent=ExtentLevel.MEDIUM,
)


def test_grounding_gives_one_detection_per_visible_object_of_the_category():
    ids, cats = _ground_truth()
    backend = ScriptedGroundingBackend(lambda image: (ids, cats), min_pixels=10)
    found = backend.detect(_image(), [CONE])
    assert len(found) == 2  # objects 1 and 2; object 3 has 4 px < 10
    for det, obj in zip(found, (1, 2), strict=True):
        np.testing.assert_array_equal(det.mask.to_array(), ids == obj)
        rows, cols = np.nonzero(ids == obj)
        assert det.box == (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
        assert det.category == "traffic cone" and det.phrase == "orange cone"
        assert det.action is Action.EXTEND and det.mode is ExtendMode.AROUND
        assert det.extent is ExtentLevel.MEDIUM and det.score == pytest.approx(0.9)
    assert found[0].box == (3.0, 2.0, 9.0, 6.0)


def test_grounding_min_pixels_and_unknown_or_unseen_categories():
    ids, cats = _ground_truth()
    backend = ScriptedGroundingBackend(lambda image: (ids, cats), min_pixels=30)
    assert len(backend.detect(_image(), [CONE])) == 1  # only the 40 px cone
    other = Proposal(category="Floor Lamp", phrase="lamp", action=Action.ADD, confidence=0.9)
    unseen = Proposal(category="cable", phrase="cable", action=Action.ADD, confidence=0.9)
    assert backend.detect(_image(), [other, unseen]) == []
    assert backend.detect(_image(), []) == []
    curtain = Proposal(category="CURTAIN", phrase="curtain", action=Action.REMOVE, confidence=0.8)
    (det,) = ScriptedGroundingBackend(lambda image: (ids, cats), min_pixels=5).detect(
        _image(), [curtain]
    )
    assert det.action is Action.REMOVE and det.mode is None and det.category == "CURTAIN"


def test_grounding_rejects_an_instance_image_of_another_size():
    ids, cats = _ground_truth()
    backend = ScriptedGroundingBackend(lambda image: (ids[:10], cats))
    with pytest.raises(ValueError, match="does not match"):
        backend.detect(_image(), [CONE])


def test_grounding_from_the_synthetic_scenario_by_frame_seq():
    scenario = SyntheticScenario()
    backend = build_backend("grounding", "scripted", {"seed": 0})
    assert isinstance(backend, ScriptedGroundingBackend)
    frame = scenario.frame(12)
    cable = Proposal(category="floor cable", phrase="cable", action=Action.ADD, confidence=0.8)
    found = backend.detect(frame.rgb, [CONE, cable])
    assert [d.category for d in found] == ["traffic cone", "floor cable"]
    np.testing.assert_array_equal(found[0].mask.to_array(), frame.instances == CONE_ID)
    np.testing.assert_array_equal(found[1].mask.to_array(), frame.instances == CABLE_ID)
    late = scenario.frame(scenario.n_frames - 1)
    assert [d.category for d in backend.detect(late.rgb, [CONE, cable])] == ["traffic cone"]
    with pytest.raises(ValueError, match="no frame"):
        backend.detect(_image(stamp=0.3, seq=1), [CONE])
