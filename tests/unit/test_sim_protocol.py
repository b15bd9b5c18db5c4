"""The trial protocol, by hand: the start hold over two VLM answers, SR strict and SR physical,
keep-out intrusions counted on their own, and a failed trial's kind."""

import pytest

from navpatch.sim.metrics import TrialRecord, pool, trial_counts
from navpatch.sim.trialspec import TrialSpec


def spec(**kw):
    return TrialSpec("mixed_a", **kw)


def test_start_hold_covers_two_answers_and_an_evidence_window():
    s = spec()  # 2 answers + 1.5 s, at most 12 s
    assert (s.start_hold_answers, s.start_hold_extra_s, s.start_hold_max_s) == (2, 1.5, 12.0)
    # no answer yet, or only the first (triggered at 0 s, in force at 1.8 s): hold to the bound
    assert s.hold_until([]) == 12.0
    assert s.hold_until([1.8]) == 12.0
    # the second (triggered at 5 s, in force at 6.8 s): 6.8 + 1.5 = 8.3 s
    assert s.hold_until([1.8, 6.8]) == pytest.approx(8.3)
    assert s.hold_until([1.8, 6.8, 11.9]) == pytest.approx(8.3)  # a third changes nothing
    # a slow second answer (in force at 11 s): 12.5 s, cut to the 12 s bound
    assert s.hold_until([1.8, 11.0]) == 12.0
    # configurable: one answer, no extra; no answer needed at all
    assert spec(start_hold_answers=1, start_hold_extra_s=0.0).hold_until([2.1]) == 2.1
    assert spec(start_hold_answers=0).hold_until([]) == 1.5
    assert spec(start_hold_max_s=2.0).hold_until([1.8, 6.8]) == 2.0


def rec(**kw):
    base = {"layout": "Mixed-A", "config": "navpatch", "seed": 0, "reached_goal": True}
    return TrialRecord(**(base | kw))


def test_sr_strict_and_physical_and_intrusions():
    cone = {"t": 12.3, "object": "cone_a", "state": "revoked"}
    runs = [
        rec(intrusions=[cone]),  # reached the goal through a keep-out zone
        rec(),  # clean success
        rec(reached_goal=False, collided=True, collision_with="object/cable/0"),
        rec(reached_goal=False, timed_out=True, no_path=True),
        rec(reached_goal=False, timed_out=True, intrusions=[cone, cone | {"t": 20.0}]),
    ]
    assert [r.failure for r in runs] == [
        "keep-out intrusion: cone_a (1 entries)",
        None,
        "collision: object/cable/0",
        "timeout (no path)",
        "keep-out intrusion: cone_a (2 entries)",
    ]
    assert [r.failure_physical for r in runs] == [
        None,
        None,
        "collision: object/cable/0",
        "timeout (no path)",
        "timeout",
    ]
    assert [r.failure_kind for r in runs] == [
        "intrusion",
        None,
        "collision",
        "no_path",
        "intrusion",
    ]
    counts = [trial_counts(r) for r in runs]
    rates = pool(counts)
    c = rates.counts
    # strict: only run 2; physical: runs 1 and 2; intrusions: 1 + 2 entries in 2 trials
    assert (c.trials, c.success, c.success_physical, c.intrusions, c.intruded) == (5, 1, 2, 3, 2)
    assert rates.sr == pytest.approx(0.2) and rates.sr_physical == pytest.approx(0.4)
    assert rates.as_dict()["sr_physical"] == pytest.approx(0.4)


def test_curtain_rule_holds_both_ways():
    around = rec(curtain_ok=False)
    assert around.failure == around.failure_physical == "curtain avoided"
    assert around.failure_kind == "other"
