"""``navpatch bench grounding-fanout`` on a small stream: 1 and 2 real grounding workers, each its
own process over Zenoh (peers), receive every frame whole, keep their round-robin share, and
the JSON's figures are the counts times the encoded frame's size, worked out here."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from navpatch.bench_fanout import bench_image
from navpatch.cli import app
from navpatch.shared.codec import encode

pytestmark = pytest.mark.integration

W, H, RATE, FRAMES = 64, 48, 12.0, 6


def test_every_worker_receives_the_whole_stream_and_keeps_its_share(tmp_path):
    args = ["bench", "grounding-fanout", "--out", str(tmp_path), "--workers", "1,2"]
    args += ["--modes", "peer", "--frames", str(FRAMES), "--rate-hz", str(RATE)]
    args += ["--width", str(W), "--height", str(H)]
    run = CliRunner().invoke(app, args)
    assert run.exit_code == 0, run.output
    data = json.loads((tmp_path / "fanout.json").read_text())
    assert (tmp_path / "config.json").exists()
    assert data["physical_bytes_per_s"] == 64 * 48 * 3 * 12  # 110 592 B/s
    frame_bytes = len(encode(bench_image(0, W, H, RATE, np.random.default_rng(0))))
    assert 64 * 48 * 3 < frame_bytes < 64 * 48 * 3 + 1024  # the pixels and a small header
    one, two = data["runs"]
    assert (one["workers"], two["workers"]) == (1, 2)
    for run_ in (one, two):
        assert run_["frame_bytes"] == frame_bytes
        assert run_["detected"] == FRAMES  # every frame processed by its owner
        for w in run_["per_worker"]:
            assert w["rgb_samples"] == FRAMES  # the whole stream reaches every worker
            assert w["rgb_bytes"] == FRAMES * frame_bytes
            assert w["bytes_per_s"] == pytest.approx(frame_bytes * RATE)  # over 0.5 s of stream
            assert w["frames_kept"] + w["frames_for_peers"] == FRAMES
    assert [w["frames_kept"] for w in one["per_worker"]] == [6]
    assert [w["frames_kept"] for w in two["per_worker"]] == [3, 3]  # round robin
    assert [w["kept_bytes_per_s"] for w in two["per_worker"]] == pytest.approx(
        [frame_bytes * RATE / 2] * 2
    )


def test_the_robot_to_edge_link_carries_the_stream_once_for_two_workers(tmp_path):
    """Split as deployed (camera at the robot's router, workers at the edge's): the link
    between the routers carries each frame once, not once per worker."""
    args = ["bench", "grounding-fanout", "--out", str(tmp_path), "--workers", "2"]
    args += ["--modes", "edge-tcp", "--frames", str(FRAMES), "--rate-hz", str(RATE)]
    args += ["--width", str(W), "--height", str(H)]
    run = CliRunner().invoke(app, args)
    assert run.exit_code == 0, run.output
    (two,) = json.loads((tmp_path / "fanout.json").read_text())["runs"]
    assert [w["rgb_samples"] for w in two["per_worker"]] == [FRAMES, FRAMES]
    once = two["frame_bytes"] * RATE  # the stream, one copy, in B/s
    # the frames plus Zenoh's framing and the control traffic, far below a second copy
    assert once <= two["link_to_edge_bytes_per_s"] < 1.5 * once
