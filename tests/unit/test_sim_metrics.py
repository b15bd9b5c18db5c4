"""The evaluation metrics and the ablation report, pinned to hand-worked event sequences.

Over 300 lines because each metric is pinned to its own hand-worked event sequence.

Every object is a 0.4 m square footprint; distances in the comments are from an anchor to the
nearest edge of that square.
"""

import json

import numpy as np
import pytest

from navpatch.shared.grid import Region
from navpatch.shared.messages import Patch, PatchEvent, RegionMsg
from navpatch.shared.schemas import Action
from navpatch.sim.metrics import (
    Counts,
    GroundTruthObject,
    TrialRecord,
    match_event,
    point_polygon_distance,
    pool,
    run_medians,
    runtime_medians,
    trial_counts,
)
from navpatch.sim.report import PAPER_CONFIGS, build_report, render_markdown, write_report


def square(cx, cy, half=0.2):
    return np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * half + (cx, cy)


def obj(index, action, cx, cy=0.0, visible=True):
    return GroundTruthObject(index, f"thing{index}", Action(action), square(cx, cy), visible)


def ev(kind, action, instance_id, x, y=0.0, stamp=0.0):
    return {
        "kind": kind,
        "action": action,
        "instance_id": instance_id,
        "anchor_xy": (x, y),
        "stamp": stamp,
    }


def record(events=(), objects=(), **kw):
    base = {"layout": "Mixed-A", "config": "navpatch", "seed": 0, "reached_goal": True}
    return TrialRecord(**(base | kw), events=list(events), objects=list(objects))


# distance and matching ---------------------------------------------------------------------


def test_point_polygon_distance():
    sq = square(2.0, 0.0)  # x in [1.8, 2.2], y in [-0.2, 0.2]
    assert point_polygon_distance((2.1, 0.1), sq) == 0.0  # inside
    assert point_polygon_distance((2.2, 0.0), sq) == 0.0  # on the edge
    assert point_polygon_distance((2.4, 0.0), sq) == pytest.approx(0.2)  # beyond the x = 2.2 edge
    # beyond the corner (2.2, 0.2) by (0.3, 0.4): 0.5
    assert point_polygon_distance((2.5, 0.6), sq) == pytest.approx(0.5)
    # concave L: the notch point (1.5, 1.5) is outside, 0.5 from the edges of the notch
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    assert point_polygon_distance((1.5, 1.5), ell) == pytest.approx(0.5)
    assert point_polygon_distance((0.5, 1.5), ell) == 0.0
    # degenerate footprints: a segment and a single point
    assert point_polygon_distance((1.0, 1.0), np.array([[0, 0], [2, 0]], float)) == 1.0
    assert point_polygon_distance((3.0, 4.0), np.array([[0, 0]], float)) == 5.0


def test_match_add_commit_within_tolerance_action_consistent():
    objects = [obj(0, "ADD", 2.0)]  # footprint edge at x = 2.2
    assert match_event(ev("COMMIT", "ADD", 1, 2.4), objects) == 0  # 0.2 m <= 0.25 m
    assert match_event(ev("COMMIT", "ADD", 1, 2.5), objects) is None  # 0.3 m > 0.25 m
    assert match_event(ev("COMMIT", "EXTEND", 1, 2.0), objects) is None  # inside, wrong action
    assert match_event(ev("COMMIT", "ADD", 1, 2.0), objects, exclude={0}) is None


def test_match_picks_the_nearest_object():
    objects = [obj(0, "ADD", 2.0), obj(1, "ADD", 2.8)]  # edges at x = 2.2 and x = 2.6
    assert match_event(ev("COMMIT", "ADD", 1, 2.35), objects) == 0  # 0.15 m vs 0.25 m
    assert match_event(ev("COMMIT", "ADD", 1, 2.45), objects) == 1  # 0.25 m vs 0.15 m


def test_patch_event_message_and_dict_forms_agree():
    region = RegionMsg.from_region(Region.from_cells(np.array([[48, 0]]), 0.05))
    patch = Patch(
        instance_id=4,
        category="cable",
        action=Action.ADD,
        region=region,
        anchor_xy=(2.4, 0.0),
        committed_at=1.0,
        updated_at=1.0,
        expires_at=21.0,
    )
    msg = PatchEvent(stamp=1.0, frame_id="map", kind="COMMIT", patch=patch)
    objects = [obj(0, "ADD", 2.0)]
    assert match_event(msg, objects) == match_event(ev("COMMIT", "ADD", 4, 2.4), objects) == 0
    counts = trial_counts(record([msg], objects))
    assert (counts.committed, counts.false_commits, counts.missed) == (1, 0, 0)


# FCR, MCR, PUR ------------------------------------------------------------------------------


def test_fcr_counts_every_commit_and_replace():
    objects = [obj(0, "ADD", 2.0), obj(1, "EXTEND", 5.0)]
    events = [
        ev("COMMIT", "ADD", 1, 2.1, stamp=1.0),  # inside object 0: correct
        ev("COMMIT", "EXTEND", 2, 5.3, stamp=2.0),  # 0.1 m from object 1: correct
        ev("COMMIT", "ADD", 3, 8.0, stamp=3.0),  # nothing near: false
        ev("REPLACE", "ADD", 1, 3.0, stamp=4.0),  # drifted 0.8 m off object 0: false
        ev("REVOKE", "ADD", 3, 8.0, stamp=5.0),  # not a committed patch
    ]
    c = trial_counts(record(events, objects))
    assert (c.committed, c.false_commits) == (4, 2)  # FCR = 2/4
    assert pool([c]).fcr == 0.5
    assert c.missed == 0  # object 0 was covered before the drift


def test_one_to_one_duplicate_instance_is_false_until_the_holder_is_revoked():
    objects = [obj(0, "ADD", 2.0)]
    events = [
        ev("COMMIT", "ADD", 1, 2.0, stamp=1.0),  # instance 1 binds object 0
        ev("COMMIT", "ADD", 2, 2.1, stamp=2.0),  # duplicate of a held object: false
        ev("REPLACE", "ADD", 1, 2.05, stamp=3.0),  # the holder's own REPLACE keeps it: correct
        ev("REVOKE", "ADD", 1, 2.05, stamp=4.0),  # frees object 0
        ev("REPLACE", "ADD", 2, 2.1, stamp=5.0),  # now instance 2 may take it: correct
    ]
    c = trial_counts(record(events, objects))
    assert (c.committed, c.false_commits) == (4, 1)
    loose = trial_counts(record(events, objects), one_to_one=False)
    assert (loose.committed, loose.false_commits) == (4, 0)


def test_events_are_judged_in_stamp_order():
    objects = [obj(0, "ADD", 2.0)]
    events = [ev("COMMIT", "ADD", 2, 2.0, stamp=2.0), ev("COMMIT", "ADD", 1, 2.0, stamp=1.0)]
    assert trial_counts(record(events, objects)).false_commits == 1  # instance 2 came second


def test_mcr_over_visible_objects_only():
    objects = [
        obj(0, "ADD", 2.0),
        obj(1, "REMOVE", 4.0),
        obj(2, "EXTEND", 6.0),  # visible, never gets a correct patch
        obj(3, "ADD", 8.0, visible=False),  # never in view: excluded from MCR
    ]
    events = [
        ev("COMMIT", "ADD", 1, 2.0, stamp=1.0),
        ev("COMMIT", "REMOVE", 2, 4.1, stamp=2.0),
        ev("COMMIT", "ADD", 3, 6.0, stamp=3.0),  # on object 2 but with the wrong action
    ]
    c = trial_counts(record(events, objects))
    assert (c.visible, c.missed) == (3, 1)  # MCR = 1/3
    assert pool([c]).mcr == pytest.approx(1 / 3)


def test_pur_is_changed_over_routed():
    c = trial_counts(record(observations_routed=40, observations_changed=3))
    assert (c.routed, c.changed) == (40, 3)
    assert pool([c]).pur == pytest.approx(0.075)  # 3/40


# pooling and SR ------------------------------------------------------------------------------


def test_pooling_sums_counts_not_rates():
    objects = [obj(0, "ADD", 2.0), obj(1, "ADD", 4.0)]
    run1 = record([ev("COMMIT", "ADD", 1, 2.0), ev("COMMIT", "ADD", 2, 9.0)], objects)  # 1/2
    ten = [ev("COMMIT", "ADD", 1, 2.0, stamp=float(k)) for k in range(10)]  # one instance
    run2 = record(ten, objects)  # 0/10 false: each is instance 1's own patch of object 0
    c1, c2 = trial_counts(run1), trial_counts(run2)
    assert (c1.false_commits, c1.committed, c2.false_commits, c2.committed) == (1, 2, 0, 10)
    rates = pool([c1, c2])
    assert rates.fcr == pytest.approx(1 / 12)  # the mean of rates would be 0.25
    assert rates.counts == c1 + c2 and rates.counts.trials == 2


def test_sr_collision_curtain_avoided_timeout():
    runs = [
        record(curtain_ok=True),  # success
        record(),  # no curtain on the route: success
        record(collided=True, collision_with="cone-1"),
        record(curtain_ok=False),  # reached the goal around the curtain
        record(reached_goal=False, timed_out=True),
    ]
    assert [r.failure for r in runs] == [
        None,
        None,
        "collision: cone-1",
        "curtain avoided",
        "timeout",
    ]
    rates = pool(trial_counts(r) for r in runs)
    assert rates.sr == pytest.approx(2 / 5)
    assert (rates.counts.success, rates.counts.trials) == (2, 5)


def test_empty_denominators_are_undefined():
    rates = pool([Counts()])
    assert (rates.sr, rates.fcr, rates.mcr, rates.pur) == (None, None, None, None)


# runtime -------------------------------------------------------------------------------------


def test_runtime_median_of_run_medians():
    runs = [
        {"grounding": [100.0, 120.0, 200.0], "vlm": [1800.0]},  # medians 120, 1800
        {"grounding": [130.0, 140.0], "vlm": []},  # 135; no vlm sample
        {"grounding": [90.0], "vlm": [1900.0, 2000.0]},  # 90, 1950
    ]
    assert run_medians(runs[1]) == {"grounding": 135.0}
    # grounding: median(120, 135, 90) = 120 (all samples pooled would give 125)
    # vlm: median(1800, 1950) = 1875, the run without samples left out
    assert runtime_medians(runs) == {"grounding": 120.0, "vlm": 1875.0}
    assert runtime_medians([record(stage_ms=runs[0])]) == {"grounding": 120.0, "vlm": 1800.0}


# report --------------------------------------------------------------------------------------


def _records():
    objects = [obj(0, "ADD", 2.0), obj(1, "EXTEND", 5.0)]
    good = [ev("COMMIT", "ADD", 1, 2.0), ev("COMMIT", "EXTEND", 2, 5.0)]
    bad = [ev("COMMIT", "ADD", 1, 9.0)]
    out = []
    for config in ("navpatch", "frame-wise"):
        for layout, events in (("Mixed-A", good), ("add_focused", bad)):
            ok = events is good
            out.append(
                record(
                    events,
                    objects,
                    layout=layout,
                    config=config,
                    reached_goal=ok,
                    observations_routed=10,
                    observations_changed=1 if ok else 5,
                    stage_ms={"grounding": [100.0, 140.0]},
                )
            )
    return out


def test_report_json_keys_and_paper_tables(tmp_path):
    json_path, md_path = write_report(
        tmp_path, _records(), config={"seed": 7}, error_models={"detector_miss_p": 0.1}
    )
    report = json.loads(json_path.read_text())
    nav = report["configs"]["navpatch"]
    assert set(nav) == {"sr", "sr_physical", "fcr", "fcr_patch", "mcr", "pur", "trials", "counts"}
    # navpatch: Mixed-A 2 correct commits + success; add_focused 1 false commit, both missed
    assert (nav["trials"], nav["sr"], nav["fcr"], nav["mcr"]) == (2, 0.5, 1 / 3, 0.5)
    assert nav["pur"] == pytest.approx(6 / 20)
    assert nav["counts"]["false_commits"] == 1 and nav["counts"]["committed"] == 3
    assert list(report["per_layout"]) == ["Mixed-A", "add_focused"]  # paper order
    assert report["per_layout"]["Mixed-A"]["frame-wise"]["fcr"] == 0.0
    assert report["paper"]["configs"]["navpatch"]["sr"] == 0.86
    assert report["paper"]["configs"]["frame-wise"]["fcr"] == 0.684
    assert report["paper"]["per_layout"]["layouts"]["Mixed-A"]["mcr"] == 0.35
    assert report["paper"]["runtime_ms"]["vlm"] == 1801.0
    assert report["runtime_ms"]["navpatch"] == {"grounding": 120.0}
    assert report["config"] == {"seed": 7}
    assert report["error_models"] == {"detector_miss_p": 0.1}
    assert len(report["runs"]) == 4
    assert md_path.read_text() == render_markdown(report)


def test_report_markdown_shows_ours_beside_the_paper():
    md = render_markdown(build_report(_records()))
    for figure in ("86.0 %", "40.7 %", "24.9 %", "6.9 %", "68.4 %", "95.4 %", "42.2 %"):
        assert figure in md
    # SR strict ours, paper; SR physical ours; FCR per event ours, paper; FCR per patch ours
    assert "| navpatch | 2 (50) | 50.0 % (1/2) | 86.0 % | 50.0 % (1/2) | 33.3 % (1/3) |" in md
    # "add_focused" is the paper's ADD-focused layout: its navpatch row shows the paper's 47.3 %
    row = "| add_focused | 1 (10) | 0.0 % (0/1) | 100.0 % | 0.0 % (0/1) | 100.0 % (1/1) | 47.3 % |"
    assert row in md
    assert "| overall |" in md
    # runtime: our stage beside the paper's stage of the same name; paper-only stages too; the
    # simulated models' latencies are drawn, not measured, and say so
    assert "| grounding (drawn) | 120.0 | 120.0 | 131.1 |" in md
    assert "| vlm (drawn) | - | - | 1801.0 |" in md
    assert set(PAPER_CONFIGS) == {"frame-wise", "quality-only", "temporal-only", "navpatch"}


def test_fcr_per_patch_beside_fcr_per_event():
    objects = [obj(0, "ADD", 2.0), obj(1, "EXTEND", 5.0)]
    events = [
        ev("COMMIT", "ADD", 1, 2.1, stamp=1.0),  # patch A: inside object 0, correct
        ev("REPLACE", "ADD", 1, 3.0, stamp=2.0),  # A drifts 0.8 m off: a false event
        ev("REPLACE", "ADD", 1, 3.1, stamp=3.0),  # still off: a false event
        ev("COMMIT", "ADD", 2, 8.0, stamp=4.0),  # patch B: nothing near, false
        ev("REPLACE", "ADD", 2, 8.1, stamp=5.0),  # B again, false
        ev("REVOKE", "ADD", 2, 8.1, stamp=6.0),  # B ends
        ev("COMMIT", "EXTEND", 2, 5.0, stamp=7.0),  # the same instance again: patch C, correct
        ev("REPLACE", "EXTEND", 3, 9.0, stamp=8.0),  # no COMMIT seen: patch D, false
    ]
    c = trial_counts(record(events, objects))
    # per event: 7 committed (every COMMIT and REPLACE), false: the two drifts, B twice, D
    assert (c.committed, c.false_commits) == (7, 5)
    # per patch: A (one version matched), B (none), C (matched), D (none)
    assert (c.patches, c.false_patches) == (4, 2)
    rates = pool([c])
    assert rates.fcr == pytest.approx(5 / 7) and rates.fcr_patch == 0.5


def test_fcr_per_patch_keeps_the_one_to_one_binding():
    # instance 2 duplicates the object instance 1 holds: every version of it is false
    objects = [obj(0, "ADD", 2.0)]
    events = [
        ev("COMMIT", "ADD", 1, 2.0, stamp=1.0),
        ev("COMMIT", "ADD", 2, 2.1, stamp=2.0),
        ev("REPLACE", "ADD", 2, 2.05, stamp=3.0),
    ]
    c = trial_counts(record(events, objects))
    assert (c.patches, c.false_patches, c.committed, c.false_commits) == (2, 1, 3, 2)
    loose = trial_counts(record(events, objects), one_to_one=False)
    assert (loose.patches, loose.false_patches) == (2, 0)
