"""The VLM's calls per minute in the trial record and the ablation report, worked by hand."""

import json

from navpatch.sim.metrics import TrialRecord
from navpatch.sim.pool import record_from_dict, record_to_dict
from navpatch.sim.report import build_report, render_markdown


def rec(config, requests, early, sensor_s):
    return TrialRecord(
        layout="Mixed-A",
        config=config,
        seed=0,
        reached_goal=True,
        vlm_requests=requests,
        vlm_early_requests=early,
        sensor_time_s=sensor_s,
    )


def test_calls_per_minute_per_trial_and_pooled():
    records = [
        rec("navpatch", 12, 0, 60.0),  # 12 a minute: SPEC's 5 s period
        rec("navpatch-plus", 10, 4, 60.0),  # 10 a minute
        rec("navpatch-plus", 8, 3, 30.0),  # 16 a minute (a burst in a short trial)
        rec("navpatch-plus", 0, 0, 0.0),  # a crashed trial: no sensor time, left out
    ]
    assert records[2].vlm_calls_per_min == 16.0 and records[3].vlm_calls_per_min is None
    report = build_report(records)
    plus = report["vlm_calls"]["navpatch-plus"]
    # pooled: 18 requests over 1.5 sensor minutes = 12 a minute; the highest trial 16
    assert plus == {
        "trials": 2,
        "requests": 18,
        "early_requests": 7,
        "sensor_min": 1.5,
        "calls_per_min": 12.0,
        "trial_max_calls_per_min": 16.0,
    }
    assert report["vlm_calls"]["navpatch"]["calls_per_min"] == 12.0
    assert report["runs"][1]["vlm_calls_per_min"] == 10.0
    assert report["runs"][1]["vlm_early_requests"] == 4
    md = render_markdown(report)
    assert "| navpatch-plus | 2 | 18 | 7 | 1.5 | 12.00 | 16.00 |" in md


def test_the_counts_survive_the_worker_pool():
    r = rec("navpatch-plus", 10, 4, 60.0)
    back = record_from_dict(json.loads(json.dumps(record_to_dict(r))))
    assert (back.vlm_requests, back.vlm_early_requests, back.sensor_time_s) == (10, 4, 60.0)
