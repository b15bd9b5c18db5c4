"""Smoke run of ``navpatch bench ablation``: one short trial per layout for navpatch and the
geometric-only baseline, in spawned workers, through the command line; the report's shape,
its pooled counts and the paper's figures beside ours are checked, not the rates themselves
(4 s of sim time is far too short for a trial to reach its goal)."""

import json
import multiprocessing as mp
import os
import shutil
import signal
import threading

import pytest
from typer.testing import CliRunner

from navpatch.cli import app
from navpatch.shared.schemas import Action
from navpatch.sim.ablation import (
    TrialTask,
    record_from_dict,
    record_to_dict,
    resolve_layouts,
    result_record,
    run_pool,
)
from navpatch.sim.layout import load_layout, shipped_layouts
from navpatch.sim.metrics import Counts, GroundTruthObject, TrialRecord, trial_counts

pytestmark = pytest.mark.integration

CONFIGS = ("navpatch", "geometric-only")
RATES = ("sr", "fcr", "mcr", "pur")


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("ablation")
    args = ["bench", "ablation", "--trials", "1", "--out", str(out), "--timeout-s", "4"]
    args += ["--configs", ",".join(CONFIGS), "--workers", "2", "--no-progress"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    return out, json.loads((out / "ablation.json").read_text())


def test_the_figure_beside_the_report(smoke):
    out, _ = smoke
    assert (out / "ablation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def check_entry(entry, trials):
    assert set(entry) >= {*RATES, "trials", "counts"}
    assert entry["trials"] == trials == entry["counts"]["trials"]
    c = entry["counts"]
    for rate, (num, den) in {
        "sr": ("success", "trials"),
        "fcr": ("false_commits", "committed"),
        "mcr": ("missed", "visible"),
        "pur": ("changed", "routed"),
    }.items():
        assert 0 <= c[num] <= c[den]
        assert entry[rate] == (c[num] / c[den] if c[den] else None)
        assert entry[rate] is None or 0.0 <= entry[rate] <= 1.0


def test_report_keys_rates_and_counts(smoke):
    _, report = smoke
    layouts = [load_layout(p).name for p in shipped_layouts().values()]
    assert list(report["configs"]) == list(CONFIGS)
    assert set(report["per_layout"]) == set(layouts)
    for name in CONFIGS:
        check_entry(report["configs"][name], len(layouts))
        per = [report["per_layout"][lay][name] for lay in layouts]
        for entry in per:
            check_entry(entry, 1)
        pooled = sum((Counts(**e["counts"]) for e in per), Counts())
        assert pooled.as_dict() == report["configs"][name]["counts"]
    assert len(report["runs"]) == 2 * len(layouts)
    assert report["ablation"]["crashed"] == []
    assert all(run["sim_time_s"] <= 4.0 + 0.05 + 1e-6 for run in report["runs"])  # + one step
    # paired trials: both configurations of a layout ran on the same seed
    seeds = {(r["layout"], r["config"]): r["seed"] for r in report["runs"]}
    assert all(seeds[(lay, "navpatch")] == seeds[(lay, "geometric-only")] for lay in layouts)
    assert {"pipeline_step", "sim_camera"} <= set(report["runtime_ms"]["navpatch"])
    assert report["config"]["configurations"]["geometric-only"]["fusion.apply_patches"] is False
    assert report["error_models"]["version"] >= 1
    # every failed run carries its chain; the sums per configuration cover every failed run
    for name in CONFIGS:
        chains = report["failure_chains"][name]
        failed = [r for r in report["runs"] if r["config"] == name and r["failure"]]
        assert chains["failed"] == len(failed) and chains["failed_without_chain"] == 0
        assert sum(chains["kinds"].values()) == len(failed)
    assert report["provenance"]["command"] and "git_commit" in report["provenance"]


def test_markdown_holds_the_papers_figures(smoke):
    out, _ = smoke
    md = (out / "ablation.md").read_text()
    for figure in ("86.0 %", "40.7 %", "24.9 %", "6.9 %", "47.3 %", "27.3 %", "8.5 %"):
        assert figure in md
    assert "geometric-only" in md and "EXTEND-focused" in md


def test_a_crashing_and_a_hung_trial_are_recorded_as_failed():
    # geometric-only on REMOVE-focused stays behind the curtain until its sim timeout (tens of
    # seconds of wall time), so it is always still running when the 1.5 s wall limit fires
    remove = str(shipped_layouts()["remove_focused"])
    tasks = [
        TrialTask("/nonexistent/layout.yaml", "Nowhere", "navpatch", 0, 0, 5.0),
        TrialTask(remove, "REMOVE-focused", "geometric-only", 0, 0, 60.0),  # stopped by the limit
    ]
    missing, hung = run_pool(tasks, workers=1, wall_limit_s=1.5)
    assert "no layout file" in missing["error"] and missing["record"] is None
    assert "wall-clock limit" in hung["error"]
    counts = trial_counts(result_record(missing))
    assert (counts.trials, counts.success, counts.visible, counts.committed) == (1, 0, 0, 0)


def test_resolve_layouts_from_a_folder_by_any_spelling(tmp_path):
    shutil.copy(shipped_layouts()["remove_focused"], tmp_path / "mine.yaml")
    assert resolve_layouts(None, tmp_path) == {"REMOVE-focused": tmp_path / "mine.yaml"}
    assert list(resolve_layouts(["remove-focused"], tmp_path)) == ["REMOVE-focused"]
    assert list(resolve_layouts(["Mixed_A", "add_focused"])) == ["Mixed-A", "ADD-focused"]
    with pytest.raises(ValueError, match="unknown layout"):
        resolve_layouts(["mixed_a"], tmp_path)
    shutil.copy(tmp_path / "mine.yaml", tmp_path / "again.yaml")
    with pytest.raises(ValueError, match="in both"):
        resolve_layouts(None, tmp_path)


def test_record_round_trip_keeps_the_counts():
    square = [[0.0, 0.0], [0.4, 0.0], [0.4, 0.4], [0.0, 0.4]]
    objects = (
        GroundTruthObject(0, "cable", Action.ADD, square),
        GroundTruthObject(1, "x", "ADD", square),
    )
    events = [
        {
            "kind": "COMMIT",
            "action": "ADD",
            "instance_id": 1,
            "anchor_xy": (0.2, 0.2),
            "stamp": 1.0,
        },
        {
            "kind": "COMMIT",
            "action": "ADD",
            "instance_id": 2,
            "anchor_xy": (3.0, 0.2),
            "stamp": 2.0,
        },
    ]
    rec = TrialRecord(
        "L", "navpatch", 7, True, events=events, objects=objects, stage_ms={"plan": [1.0]}
    )
    back = record_from_dict(json.loads(json.dumps(record_to_dict(rec))))
    assert trial_counts(back) == trial_counts(rec)
    assert back.stage_ms == {"plan": [1.0]} and back.success


def test_a_dying_worker_is_retried_once_then_recorded():
    task = TrialTask(str(shipped_layouts()["mixed_b"]), "Mixed-B", "navpatch", 0, 0, 120.0)
    killed: set[int] = set()
    stop = threading.Event()

    def kill_workers():  # SIGKILL every worker process of the pool, once each
        while not stop.wait(0.2):
            for p in mp.active_children():
                if p.pid not in killed:
                    killed.add(p.pid)
                    os.kill(p.pid, signal.SIGKILL)

    killer = threading.Thread(target=kill_workers, daemon=True)
    killer.start()
    try:
        (result,) = run_pool([task], workers=1, wall_limit_s=30.0)
    finally:
        stop.set()
        killer.join()
    assert result["error"].startswith("worker process died") and result["record"] is None
    assert len(killed) == 2  # the first pool's worker and the retry's
