"""Bags and recordings: a rosbag2 written by the test with rosbags replays into the patches the
pipeline commits on the same frames, from sqlite3 and MCAP; ``navpatch record`` writes the
pipeline's outputs as ROS 2 messages into an MCAP file that rosbags reads back."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader
from testkit import matched
from typer.testing import CliRunner

from navpatch.cli import app
from navpatch.launcher import free_port
from navpatch.record import McapRecorder
from navpatch.replay import event_record, replay_bag
from navpatch.services.bridge.config import RosInputTopics
from navpatch.services.bridge.convert import cost_to_occupancy
from navpatch.services.bridge.ros.bag import write_sensor_bag
from navpatch.services.bridge.ros.types import deserialize
from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import decode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Costmap, Detections, PatchEvent, PatchSet
from navpatch.shared.zenoh_bus import ZenohBus, ZenohSettings

pytestmark = pytest.mark.integration
K = Keys("robot0")


def _same_events(got: list[dict], expected: list[dict]) -> None:
    assert [(e["kind"], e["action"], e["category"], e["instance_id"]) for e in got] == [
        (e["kind"], e["action"], e["category"], e["instance_id"]) for e in expected
    ]
    for a, b in zip(got, expected, strict=True):
        assert a["cells"] == b["cells"] and a["anchor_xy"] == b["anchor_xy"]
        assert a["stamp"] == pytest.approx(b["stamp"], abs=1e-6)  # ROS stamps: nanoseconds


def test_sqlite3_bag_replays_into_the_expected_patches(tmp_path, synthetic, captured):
    _, _, config_path, frames = synthetic
    bag = write_sensor_bag(tmp_path / "run", frames[:60], RosInputTopics(), storage="sqlite3")
    assert (bag / "metadata.yaml").exists() and list(bag.glob("*.db3"))
    summary, rec = replay_bag(bag, tmp_path / "out", config=config_path)
    expected = [event_record(decode(p, PatchEvent)) for p in captured[K.patch_events]]
    assert len(expected) >= 3  # cone, cable and curtain committed within these 60 frames
    _same_events([event_record(e) for e in rec.events], expected)
    written = json.loads((tmp_path / "out" / "events.json").read_text())
    _same_events(written, expected)
    final = decode(captured[K.costmap][-1], Costmap)
    assert np.array_equal(np.load(tmp_path / "out" / "costmap.npy"), final.data)
    assert (tmp_path / "out" / "costmap.png").stat().st_size > 1000
    assert summary["bag"]["published"] == {"pose": 60, "lidar": 60, "depth": 60, "rgb": 60}
    assert summary["bag"]["rejected"] == {}


def test_mcap_bag_through_the_cli_with_odometry_and_16uc1_depth(tmp_path, synthetic):
    _, _, config_path, frames = synthetic
    topics = RosInputTopics(depth="/depth", odometry="/odometry/filtered")
    bag = write_sensor_bag(tmp_path / "run.mcap", frames[:24], topics, depth_encoding="16UC1")
    config = yaml.safe_load(Path(config_path).read_text())
    config["bridge"] = {"ros": {"ingest": {"pose_source": "odometry",
                                           "topics": topics.model_dump()}}}  # fmt: skip
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(config))
    out = tmp_path / "out"
    args = ["replay", str(bag), "--out", str(out), "--config", str(tmp_path / "c.yaml")]
    result = CliRunner().invoke(app, [*args, "--realtime", "--rate", "8"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["bag"]["published"]["rgb"] == 24 and summary["bag"]["published"]["pose"] == 24
    assert summary["transport"] == "inproc" and (out / "costmap.png").exists()
    bad = CliRunner().invoke(app, ["replay", str(bag), "--synthetic", "--out", str(out)])
    assert bad.exit_code != 0 and "not both" in bad.output
    none = CliRunner().invoke(app, ["replay", "--out", str(out)])
    assert none.exit_code != 0


def _replay_outputs(captured) -> list[tuple[str, bytes]]:
    keys = (K.costmap, K.patch_set, K.patch_events, K.detections)
    return [(k, p) for k in keys for p in captured[k]]


def _check_mcap(path: Path, captured) -> dict[str, int]:
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns["/navpatch/costmap"].msgtype == "nav_msgs/msg/OccupancyGrid"
        qos = conns["/navpatch/costmap"].ext.offered_qos_profiles[0]
        assert qos.durability == QosDurability.TRANSIENT_LOCAL  # so `ros2 bag play` latches it
        counts: dict[str, int] = {}
        last_grid = None
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            msg = deserialize(raw, conn.msgtype)
            if conn.topic == "/navpatch/costmap":
                last_grid = msg
            if conn.topic == "/navpatch/patch_events":
                assert json.loads(msg.data)["kind"] in {"COMMIT", "REPLACE", "REVOKE"}
    final = decode(captured[K.costmap][-1], Costmap)
    assert np.array_equal(last_grid.data, cost_to_occupancy(final.data).ravel())
    return counts


def test_mcap_recorder_as_a_sink_on_any_bus(tmp_path, captured):
    async def go(path):
        bus = InprocBus()
        with McapRecorder(path, K) as rec:
            rec.attach(bus)
            for key, payload in _replay_outputs(captured):
                bus.publisher(key).put(payload)
            await bus.drain()
            bus.publisher(K.costmap).put(b"garbage")
            await bus.drain()
            await bus.close()
        return rec.counts

    counts = asyncio.run(go(tmp_path / "outputs.mcap"))
    assert counts["rejected"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["outputs.mcap"]  # one file, no folder
    in_file = _check_mcap(tmp_path / "outputs.mcap", captured)
    assert in_file == {
        "/navpatch/costmap": len(captured[K.costmap]),
        "/navpatch/patches": len(captured[K.patch_set]),
        "/navpatch/patch_events": len(captured[K.patch_events]),
        "/navpatch/detections": len(captured[K.detections]),
    }
    with Reader(tmp_path / "outputs.mcap") as reader:
        markers = next(
            deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.topic == "/navpatch/patches" and len(deserialize(raw, c.msgtype).markers) > 1
        )
        dets = [deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                if c.topic == "/navpatch/detections"]  # fmt: skip
    assert markers.markers[0].action == 3 and markers.markers[1].type == 6  # DELETEALL, CUBE_LIST
    first = next(d for d in dets if d.detections)
    source = next(
        decode(p, Detections) for p in captured[K.detections] if decode(p, Detections).detections
    )
    assert first.detections[0].results[0].hypothesis.class_id == source.detections[0].category
    assert isinstance(decode(captured[K.patch_set][-1], PatchSet), PatchSet)


def test_navpatch_record_over_zenoh(tmp_path, captured):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    (tmp_path / "c.yaml").write_text(
        yaml.safe_dump({"zenoh": {"mode": "client", "connect": [endpoint]}})
    )
    out = tmp_path / "rec" / "outputs.mcap"

    async def go():
        router = ZenohBus(ZenohSettings(mode="router", connect=[], listen=[endpoint]))
        cmd = [sys.executable, "-m", "navpatch.cli", "record", "--out", str(out),
               "--config", str(tmp_path / "c.yaml"), "--duration", "6"]  # fmt: skip
        proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
        try:
            line = await asyncio.to_thread(proc.stderr.readline)
            assert "recording" in line, line
            outputs = _replay_outputs(captured)
            pubs = {k: router.publisher(k, block_on_congestion=True) for k, _ in outputs}
            await matched(router.session, pubs)  # the recorder's subscriptions reach the router
            for key, payload in outputs:
                pubs[key].put(payload)
                await asyncio.sleep(0.002)
            rest = await asyncio.to_thread(proc.communicate, timeout=30)
            return proc.returncode, line + rest[1]
        finally:
            if proc.poll() is None:
                proc.kill()
            await router.close()

    t0 = time.monotonic()
    code, err = asyncio.run(go())
    assert code == 0, err
    assert time.monotonic() - t0 < 25
    counts = _check_mcap(out, captured)
    assert counts["/navpatch/costmap"] == len(captured[K.costmap])
    assert counts["/navpatch/patch_events"] == len(captured[K.patch_events])
