"""``navpatch bench latency`` end to end on two trials: the JSON has every key the issue names,
and both Zenoh modes (peer links, through the router) deliver commits."""

import json

import pytest
from typer.testing import CliRunner

from navpatch.cli import app

pytestmark = pytest.mark.integration


def test_latency_json_keys(tmp_path):
    result = CliRunner().invoke(app, ["bench", "latency", "--out", str(tmp_path), "--trials", "2"])
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "latency.json").read_text())
    for path in ("zenoh", "zenoh_via_router", "inproc", "inproc_after_gap"):
        stats = data["detection_to_commit_ms"][path]
        assert stats["n"] >= 4  # four instances commit per trial
        assert 0 < stats["median"] <= stats["p99"]
    stages = data["stage_ms"]
    assert {"geometry", "geometry_after_idle", "patches", "patches_commit"} <= set(stages)
    assert stages["geometry_after_idle"]["idle_s"] == 0.15
    fusion = data["fusion_ms"]
    for name in ("tick_400", "tick_400_scattered", "tick_2000", "tick_2000_scattered"):
        tick = fusion[name]
        # 60 scans at 10 Hz give a costmap per 5 Hz tick: 30, the first 3 untimed (warm-up)
        assert (tick["scans"], tick["costmaps"], tick["ticks_timed"]) == (60, 30, 27)
        assert 0 < tick["median"] <= tick["p99"]
        assert set(tick["parts"]) == {"scan", "patches", "compose", "encode"}
        # each part is inside the tick it was timed in
        assert all(part["median"] <= tick["p99"] for part in tick["parts"].values())
    assert fusion["floor_2000"]["copy_grid"] > 0 and fusion["target_2000"]["median"] == 10.0
    assert fusion["compose_only_2000"]["median"] > 0
    assert data["frame"] == {"lidar_points": 20000, "depth": [240, 424], "instances": 4}
    assert data["machine"]["cores"] >= 1
    # the traced peer run: every committing frame's steps, through both service processes
    steps = data["detection_to_commit_steps_ms"]
    assert steps["frames"]["traced"] == steps["frames"]["committing"] >= 2
    assert {"to_geometry", "geometry_decode", "geometry_compute", "patches_compute"} <= set(steps)
    assert steps["total"]["n"] == steps["frames"]["traced"] and steps["samples"]["n"] >= 4
    assert all(steps[k]["median"] > 0 for k in ("to_geometry", "geometry_compute", "to_bench"))
    # issue 15's targets, each beside this run's figure, and the machine's own bare hop
    targets = data["targets"]
    zenoh_median = targets["figures"]["detection_to_commit_ms.zenoh.median"]["value"]
    assert zenoh_median == data["detection_to_commit_ms"]["zenoh"]["median"]
    assert len(targets["met"]) + len(targets["not_met"]) == len(targets["figures"]) == 7
    assert targets["machine"]["bare_hop_2kB_ms"] == data["hop_ms"]["bare"]["2kB"]["median"]
    # the raw samples behind each summary, and their histogram beside the JSON
    samples = data["detection_to_commit_samples_ms"]
    assert {k: len(v) for k, v in samples.items()} == {
        k: s["n"] for k, s in data["detection_to_commit_ms"].items()
    }
    assert (tmp_path / "latency.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
