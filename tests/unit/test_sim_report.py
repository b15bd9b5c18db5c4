"""The report's new parts: provenance, failure-chain sums per configuration, SR physical and
FCR per patch columns, and the record's chain surviving the worker pool's round trip."""

import json
import sys

import numpy as np

from navpatch.shared.schemas import Action
from navpatch.sim.metrics import GroundTruthObject, TrialRecord
from navpatch.sim.pool import record_from_dict, record_to_dict
from navpatch.sim.report import build_report, provenance, render_markdown, write_report

SQUARE = np.array([[1.8, -0.2], [2.2, -0.2], [2.2, 0.2], [1.8, 0.2]])
BLOCKER = {"instance_id": 3, "category": "foam board", "action": "ADD", "label": "confusion"}


def rec(config, **kw):
    objects = (GroundTruthObject(0, "traffic cone", Action.EXTEND, SQUARE),)
    base = {"layout": "Mixed-A", "config": config, "seed": 0, "reached_goal": True}
    return TrialRecord(**(base | kw), objects=objects)


def records():
    no_path = {"kind": "no_path", "contacts": [], "no_path": {"cause": "patch"}}
    no_path["no_path"]["blocking"] = [BLOCKER]
    intrusion = {"kind": "intrusion", "no_path": None}
    intrusion["contacts"] = [{"type": "intrusion", "state": "revoked", "patch": BLOCKER}]
    cone = {"t": 4.0, "object": "cone_a", "state": "revoked"}
    return [
        rec("navpatch"),
        rec("navpatch", reached_goal=False, timed_out=True, no_path=True, chain=no_path),
        rec("navpatch", intrusions=[cone], chain=intrusion),
        rec("frame-wise", reached_goal=False, timed_out=True),  # failed without a chain
    ]


def test_failure_chains_are_summed_per_configuration():
    report = build_report(records())
    nav = report["failure_chains"]["navpatch"]
    assert nav["failed"] == 2 and nav["failed_without_chain"] == 0
    assert nav["kinds"] == {"collision": 0, "no_path": 1, "intrusion": 1, "other": 0}
    assert nav["blocking_labels"]["confusion"] == 1 and nav["involved_labels"]["confusion"] == 1
    assert report["failure_chains"]["frame-wise"]["failed_without_chain"] == 1
    rates = report["configs"]["navpatch"]
    assert (rates["sr"], rates["sr_physical"]) == (1 / 3, 2 / 3)  # the intrusion fails strict
    assert rates["counts"]["intrusions"] == 1
    run = report["runs"][2]
    assert run["failure_kind"] == "intrusion" and run["failure_physical"] is None
    assert run["intrusions"] == [{"t": 4.0, "object": "cone_a", "state": "revoked"}]
    assert report["runtime_drawn"] == ["grounding", "vlm"]
    md = render_markdown(report)
    assert "## Failure chains" in md
    # configuration, failed, collision, no path, intrusion, other, no path: patch, ...
    assert "| navpatch | 2 | 0 | 1 | 1 | 0 | 1 | 0 | 0 | 0 |" in md
    assert "| navpatch | 3 (50) | 33.3 % (1/3) | 86.0 % | 66.7 % (2/3) |" in md


def test_provenance_names_commit_and_command(tmp_path):
    p = provenance()
    assert p["command"] == " ".join(sys.argv)
    assert p["git_commit"] is None or len(p["git_commit"].split("-")[0]) >= 4
    assert provenance(tmp_path)["git_commit"] is None  # not a repository: tolerated
    json_path, md_path = write_report(tmp_path, records())
    report = json.loads(json_path.read_text())
    assert report["provenance"]["command"] == p["command"]
    assert f"command `{p['command']}`" in md_path.read_text()


def test_record_round_trip_keeps_chain_and_intrusions():
    r = records()[2]
    back = record_from_dict(json.loads(json.dumps(record_to_dict(r))))
    assert back.chain == r.chain and list(back.intrusions) == list(r.intrusions)
    assert back.failure == r.failure and back.failure_kind == "intrusion"
