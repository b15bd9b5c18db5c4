"""The synthetic scenario end to end: services as processes over Zenoh, and in one process.

Both runs must give every action a COMMIT, at least one REPLACE and one REVOKE, the same events
and exactly the same final costmap; message counts are exact because the driver runs in lockstep
(one Detections, ObservationSet and PatchSet per frame).
"""

import json

import numpy as np
import pytest

from navpatch.replay import replay_synthetic

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for transport in ("inproc", "zenoh"):
        d = tmp_path_factory.mktemp(transport)
        summary, rec = replay_synthetic(d, transport=transport)
        out[transport] = (d, summary, rec)
    return out


def event_key(e):
    return (
        e.kind.value,
        e.patch.action.value,
        e.patch.instance_id,
        round(e.stamp, 6),
        e.patch.region.to_region().keys.tobytes(),
    )


def test_scenario_exercises_every_event(runs):
    d, summary, _ = runs["zenoh"]
    by = summary["events_by_action"]
    for action in ("ADD", "REMOVE", "EXTEND"):
        assert by.get(f"COMMIT.{action}", 0) >= 1, by
    assert sum(n for k, n in by.items() if k.startswith("REPLACE")) >= 1, by
    assert sum(n for k, n in by.items() if k.startswith("REVOKE")) >= 1, by
    events = json.loads((d / "events.json").read_text())
    assert {"kind", "action", "instance_id", "category", "stamp", "cells"} <= events[0].keys()
    assert (d / "costmap.png").stat().st_size > 1000


def test_exact_message_counts(runs):
    from navpatch.synthetic import SyntheticScenario

    n_frames = sum(1 for _ in SyntheticScenario(seed=0).frames())
    for transport in ("inproc", "zenoh"):
        counts = runs[transport][2].counts
        keys = {k.rsplit("/", 2)[-2] + "/" + k.rsplit("/", 1)[-1]: v for k, v in counts.items()}
        assert keys["grounding/detections"] == n_frames, transport
        assert keys["geometry/observations"] == n_frames, transport
        frame_sets = [ps for ps in runs[transport][2].patch_sets if ps.image_seq >= 0]
        assert len(frame_sets) == n_frames, transport


def test_zenoh_and_inproc_agree_exactly(runs):
    a, b = runs["inproc"][2], runs["zenoh"][2]
    assert [event_key(e) for e in a.events] == [event_key(e) for e in b.events]
    assert [c.stamp for c in a.costmaps] == [c.stamp for c in b.costmaps]
    np.testing.assert_array_equal(a.final_costmap.data, b.final_costmap.data)
    assert len(a.proposals) == len(b.proposals)
    assert len(a.occupancy) == len(a.costmaps)  # the bridge converted every costmap


def test_navpatch_plus_runs_as_processes_over_zenoh(tmp_path):
    # the sixth strategy through every service as its own process: each action still commits,
    # and the proposal sets carry the camera view the view trigger and geometry compare
    summary, rec = replay_synthetic(
        tmp_path, transport="zenoh", overrides={"patches": {"strategy": "navpatch-plus"}}
    )
    by = summary["events_by_action"]
    for action in ("ADD", "REMOVE", "EXTEND"):
        assert by.get(f"COMMIT.{action}", 0) >= 1, by
    # (the first image may reach the VLM before any pose has: its view is then unknown)
    assert len(rec.proposals) >= 2 and all(ps.view is not None for ps in rec.proposals[1:])
    assert {ps.strategy for ps in rec.patch_sets} == {"navpatch-plus"}
