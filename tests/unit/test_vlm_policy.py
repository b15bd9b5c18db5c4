"""The VLM core's safety policy and request bookkeeping, the node's deadline, and the pure parts
of the openai backend (prompt, schema, answer parsing, Retry-After)."""

from __future__ import annotations

import asyncio
import json
import threading

import numpy as np
import pytest

from navpatch.services.vlm.answer import parse_answer, retry_after_s
from navpatch.services.vlm.backend import VlmAnswer, VlmBackend, VlmBackendError
from navpatch.services.vlm.config import VlmConfig, VlmPolicy
from navpatch.services.vlm.core import VlmCore
from navpatch.services.vlm.node import VlmNode
from navpatch.services.vlm.prompt import answer_schema, load_prompt
from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Proposal, ProposalSet, RgbImage
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel, Intrinsics, Transform


def prop(cat, action="ADD", phrase=None, conf=0.9, **kw) -> Proposal:
    if action == "EXTEND":
        kw = {"mode": "AROUND", "extent": "small"} | kw
    return Proposal(category=cat, phrase=phrase or cat, action=action, confidence=conf, **kw)


# policy -----------------------------------------------------------------------------------------


def test_default_policy_removes_only_soft_categories_named_in_the_phrase():
    core = VlmCore(VlmConfig())
    kept = core.filter(
        [
            prop("Strip Curtain", "REMOVE", "clear plastic strip curtains"),
            prop("tall grass", "REMOVE", "tall grass"),
            prop("wall", "REMOVE", "white wall"),
            prop("glass door", "REMOVE", "glass door"),
            prop("curtain", "REMOVE", "door behind"),  # phrase does not name the curtain
            prop("wall", "ADD", "low wall"),  # ADD and EXTEND are allowed by default
            prop("traffic cone", "EXTEND"),
        ]
    )
    assert sorted(p.category for p in kept) == [
        "strip curtain",
        "tall grass",
        "traffic cone",
        "wall",
    ]
    assert core.dropped == {"policy_remove_not_allowed": 2, "policy_remove_phrase": 1}


def test_policy_is_applied_before_threshold_and_category_choice():
    # a denied REMOVE with higher confidence must not take the category's slot
    core = VlmCore(VlmConfig())
    kept = core.filter(
        [prop("cable", "REMOVE", conf=0.99), prop("cable", "ADD", conf=0.7), prop("box", conf=0.5)]
    )
    assert [(p.category, p.action) for p in kept] == [("cable", Action.ADD)]
    assert core.dropped == {"policy_remove_not_allowed": 1, "low_confidence": 1}


def test_denied_lists_and_lifting_the_remove_restriction():
    policy = VlmPolicy(
        removable_categories=None,
        remove_phrase_strict=False,
        denied_add_categories=["  Person "],
        denied_extend_categories=["dog"],
    )
    core = VlmCore(VlmConfig(policy=policy))
    kept = core.filter(
        [
            prop("wall", "REMOVE", "anything"),
            prop("person"),
            prop("dog", "EXTEND"),
            prop("dog", "ADD"),
        ]
    )
    assert sorted((p.category, p.action.value) for p in kept) == [
        ("dog", "ADD"),
        ("wall", "REMOVE"),
    ]
    assert core.dropped == {"policy_add_denied": 1, "policy_extend_denied": 1}
    assert policy.denied_add_categories == ["person"]


def test_cap_on_proposals_per_answer():
    core = VlmCore(VlmConfig(max_proposals=2))
    kept = core.filter([prop(f"box {k}", conf=0.7 + k / 100) for k in range(5)])
    assert [p.category for p in kept] == ["box 4", "box 3"] and core.dropped == {"over_cap": 3}


# request ids ------------------------------------------------------------------------------------


def test_only_the_answer_to_the_request_in_flight_is_accepted():
    core = VlmCore(VlmConfig())
    first = core.begin_request(0.0)
    assert core.begin_request(1.0) is None  # one at a time
    core.request_failed(first)  # e.g. abandoned past its deadline
    second = core.begin_request(5.0)
    assert second == first + 1
    core.request_failed(first)  # a late failure of the old request leaves the new one alone
    assert core.in_flight
    assert core.accept(VlmAnswer([prop("box")], 0.1), 0.0, "cam", "t", request_id=first) is None
    assert core.in_flight and core.dropped == {"stale_answer": 1}
    ps = core.accept(VlmAnswer([prop("cone")], 0.1), 5.0, "cam", "t", request_id=second)
    assert ps.seq == 0 and [p.category for p in ps.proposals] == ["cone"] and not core.in_flight
    # once accepted, a duplicate of the same answer is stale too
    assert core.accept(VlmAnswer([], 0.1), 5.0, "cam", "t", request_id=second) is None


# node deadline ----------------------------------------------------------------------------------


class SlowThenQuick(VlmBackend):
    """First call overruns its deadline; later calls answer at once."""

    name = "slow-then-quick"
    deadline_s = 0.05

    def __init__(self):
        self.calls = 0
        self.release = threading.Event()

    def propose(self, image: RgbImage) -> VlmAnswer:
        self.calls += 1
        if self.calls == 1:
            self.release.wait(2.0)
            return VlmAnswer([prop("stale box")], 0.0)
        return VlmAnswer([prop("cone")], 0.2)


def rgb(stamp: float) -> RgbImage:
    return RgbImage(
        stamp=stamp,
        frame_id="cam",
        seq=int(stamp),
        intrinsics=Intrinsics(fx=10, fy=10, cx=3.5, cy=2.5, width=8, height=6),
        extrinsic=Transform(),
        image=np.zeros((6, 8, 3), np.uint8),
    )


def test_node_abandons_an_overdue_call_and_discards_its_late_answer():
    async def run():
        bus, keys, got = InprocBus(), Keys("robot0"), []
        backend = SlowThenQuick()
        node = VlmNode(bus, keys, VlmConfig(deadline_grace_s=0.05), backend)
        bus.subscribe(keys.proposals, lambda k, p: got.append(decode(p, ProposalSet)))
        await node.start()
        pub = bus.publisher(keys.rgb)
        pub.put(encode(rgb(0.0)))
        await bus.drain()  # the first call is given up after 0.1 s
        assert node.counters["rejected.backend_deadline"] == 1 and not node.core.in_flight
        pub.put(encode(rgb(5.0)))
        await bus.drain()
        backend.release.set()  # now the abandoned call answers, too late
        for _ in range(100):
            if node.core.dropped["stale_answer"]:
                break
            await asyncio.sleep(0.01)
        await bus.drain()
        await node.on_stop()
        await bus.close()
        return got, node

    got, node = asyncio.run(run())
    assert [[p.category for p in ps.proposals] for ps in got] == [["cone"]]
    assert got[0].seq == 0 and got[0].valid_from == pytest.approx(5.2)
    assert node.core.dropped == {"stale_answer": 1}


# prompt, schema, answers ------------------------------------------------------------------------


@pytest.mark.parametrize("version", ["navpatch_v1", "navpatch_v2"])
def test_prompt_names_every_action_mode_and_extent(version):
    text = load_prompt(version)
    for value in [*Action, *ExtendMode, *ExtentLevel]:
        assert f'"{value.value}"' in text
    for metres in ("0.30 m", "0.80 m", "1.50 m"):  # SPEC's extents
        assert metres in text
    with pytest.raises(ValueError, match="unknown prompt version"):
        load_prompt("navpatch_v0")
    with pytest.raises(ValueError, match="lower-case"):
        load_prompt("../config")


@pytest.mark.parametrize("version", ["navpatch_v1", "navpatch_v2"])
def test_the_prompts_example_answer_is_valid_under_the_schema_and_parser(version):
    text = load_prompt(version)
    example = text[text.index('{"proposals"') : text.index("]}") + 2]
    proposals = parse_answer(example)
    assert [p.action for p in proposals] == [Action.EXTEND, Action.REMOVE]
    schema = answer_schema(16)
    assert schema["properties"]["proposals"]["maxItems"] == 16
    item = schema["properties"]["proposals"]["items"]
    assert (
        set(item["required"]) == set(item["properties"]) == set(json.loads(example)["proposals"][0])
    )


def test_v2_asks_for_short_noun_phrases_its_own_example_keeps_and_the_lidar_blind_height():
    text = load_prompt("navpatch_v2")
    example = parse_answer(text[text.index('{"proposals"') : text.index("]}") + 2])
    assert all(2 <= len(p.phrase.split()) <= 4 for p in example)
    core = VlmCore(VlmConfig())
    assert len(core.filter(example)) == 2 and not core.dropped  # v1's REMOVE example is refused
    v1 = load_prompt("navpatch_v1")
    old = parse_answer(v1[v1.index('{"proposals"') : v1.index("]}") + 2])
    assert [p.action for p in core.filter(old)] == [Action.EXTEND]
    for words in ("2 to 4", "0.5 m", "see clearly", "in the doorway"):
        assert words in text


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (None, "empty_answer"),
        ("   ", "empty_answer"),
        ("[]", "schema_violation"),
        ('{"proposals": 3}', "schema_violation"),
        ('{"proposals": [], "note": "x"}', "schema_violation"),
        ("[" * 100_000, "oversized"),
        ("[" * 5000, "invalid_json"),
    ],
)
def test_parse_answer_refusals(content, reason):
    with pytest.raises(VlmBackendError) as err:
        parse_answer(content, max_bytes=8192)
    assert err.value.reason == reason


def test_parse_answer_accepts_an_empty_list_and_drops_mode_for_add():
    assert parse_answer('{"proposals": []}') == []
    (p,) = parse_answer(
        '{"proposals": [{"category": "cable", "phrase": "cable", "action": "ADD", '
        '"confidence": 0.7, "mode": "AROUND", "extent": "small"}]}'
    )
    assert p.mode is None and p.extent is None


def test_retry_after():
    assert retry_after_s({"Retry-After": "2"}, 0.0) == 2.0
    assert retry_after_s({"retry-after-ms": "250", "Retry-After": "9"}, 0.0) == 0.25
    assert retry_after_s({"Retry-After": "Thu, 01 Jan 1970 00:00:10 GMT"}, 4.0) == 6.0
    assert retry_after_s({"Retry-After": "soon"}, 0.0) is None
    assert retry_after_s({}, 0.0) is None
