"""The VLM trigger and proposal filter; grounding's choice of the active proposal set."""

import numpy as np
import pytest

from navpatch.services.grounding.config import GroundingConfig
from navpatch.services.grounding.core import GroundingCore
from navpatch.services.vlm.backend import VlmAnswer
from navpatch.services.vlm.config import VlmConfig
from navpatch.services.vlm.core import VlmCore
from navpatch.shared.messages import Detection, Mask, Proposal, ProposalSet, RgbImage
from navpatch.shared.schemas import Intrinsics, Transform
from navpatch.shared.service import Rejected


def prop(cat, conf, action="ADD", **kw) -> Proposal:
    return Proposal(category=cat, phrase=cat, action=action, confidence=conf, **kw)


def test_trigger_every_five_seconds_of_sensor_time():
    core = VlmCore(VlmConfig())
    fired = []
    for k in range(0, 80):  # 6 Hz for 13.3 s
        t = k / 6
        if core.should_request(t):
            fired.append(round(t, 3))
            core.accept(VlmAnswer([], 0.0), t, "cam", "test")
    # first frame, then the first frame at or after each 5 s period: 0, 5.0, 10.0
    assert fired == [0.0, 5.0, 10.0]


def test_no_second_request_while_one_is_in_flight():
    core = VlmCore(VlmConfig())
    assert core.should_request(0.0)
    assert not core.should_request(6.0)  # the answer has not come back
    core.request_failed()
    assert core.should_request(6.0)


def test_threshold_one_per_category_and_valid_from():
    core = VlmCore(VlmConfig())
    answer = VlmAnswer(
        [
            prop("cone", 0.9, "EXTEND", mode="AROUND", extent="medium"),
            prop("box", 0.64),
            prop("Cone", 0.7, "ADD"),
            prop("cable", 0.65),
        ],
        latency_s=1.8,
    )
    ps = core.accept(answer, 10.0, "cam", "test")
    # 0.64 < 0.65 dropped; 0.65 kept (reject only below); the 0.9 cone beats the 0.7 one
    assert [(p.category, p.confidence) for p in ps.proposals] == [("cone", 0.9), ("cable", 0.65)]
    assert ps.valid_from == pytest.approx(11.8)
    assert core.dropped == {"low_confidence": 1, "duplicate_category": 1}


def test_extend_needs_mode_and_extent():
    with pytest.raises(ValueError, match="mode and an extent"):
        prop("cone", 0.9, "EXTEND")
    assert prop("cable", 0.9, "ADD", mode="AROUND", extent="small").mode is None


def pset(seq, valid_from, cats=("cone",)) -> ProposalSet:
    return ProposalSet(
        stamp=max(0.0, valid_from - 1.8),
        frame_id="cam",
        seq=seq,
        valid_from=valid_from,
        proposals=[prop(c, 0.9) for c in cats],
    )


def test_grounding_picks_newest_set_in_force():
    core = GroundingCore(GroundingConfig(proposal_max_age_s=30))
    core.add_proposals(pset(1, 6.8, ("cable",)))
    core.add_proposals(pset(0, 1.8))  # arrives late, still sorted by valid_from
    assert core.active(1.0) is None
    assert core.active(1.8).seq == 0
    assert core.active(6.79).seq == 0
    assert core.active(6.8).seq == 1
    assert core.active(36.9) is None  # 30.1 s old
    with pytest.raises(Rejected):
        core.add_proposals(pset(1, 6.8))


def test_grounding_drops_detections_with_wrong_mask_size():
    img = RgbImage(
        stamp=2.0,
        frame_id="cam",
        seq=3,
        intrinsics=Intrinsics(fx=100, fy=100, cx=4, cy=3, width=8, height=6),
        extrinsic=Transform(),
        image=np.zeros((6, 8, 3), np.uint8),
    )

    def det(h, w):
        return Detection(
            box=(0, 0, 1, 1),
            mask=Mask.from_array(np.ones((h, w), bool)),
            phrase="cone",
            category="cone",
            action="ADD",
            score=0.9,
        )

    core = GroundingCore(GroundingConfig())
    out = core.build(img, pset(0, 1.0), [det(6, 8), det(5, 8)])
    assert len(out.detections) == 1 and out.proposal_seq == 0 and out.image_seq == 3
    assert core.dropped == {"mask_size_mismatch": 1}
