"""``navpatch bench grounding --tiny`` end to end: random tiny models, a few frames, the JSON."""

import json

import pytest
from typer.testing import CliRunner

pytest.importorskip("torch")
pytest.importorskip("transformers")

from navpatch.cli import app


def test_bench_grounding_tiny_writes_its_json(tmp_path):
    args = ["bench", "grounding", "--tiny", "--frames", "3", "--width", "160", "--height", "120"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "grounding.json").read_text())
    assert report["frames"] == 3 and report["phrases"] == 4
    assert report["image"] == {"width": 160, "height": 120}
    assert report["device"] == "cpu" and report["dtype"]["detector"] == "float32"
    lat = report["latency_ms"]
    for part in ("total", "detector", "segmenter"):
        assert 0 < lat[part]["median"] <= lat[part]["p99"]
    assert lat["detector"]["median"] + lat["segmenter"]["median"] <= lat["total"]["max"] + 1
    assert report["segmenter_fixed_boxes_ms"]["boxes"] == 4
    assert report["models"]["tiny"] is True
    assert report["config"]["detector_hub_id"] == "IDEA-Research/grounding-dino-tiny"
    assert {"torch", "transformers"} <= set(report["machine"]["packages"])


def test_bench_grounding_half_precision_segmenter_is_compared_with_float32(tmp_path):
    args = ["bench", "grounding", "--tiny", "--frames", "1", "--width", "64", "--height", "48"]
    args += ["--segmenter-dtype", "bfloat16", "--out", str(tmp_path)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "grounding.json").read_text())
    assert report["dtype"]["segmenter"] == "bfloat16"
    iou = report["mask_iou_vs_float32"]
    assert 0.0 <= iou["min"] <= iou["mean"] <= 1.0


def test_bench_grounding_needs_weights_or_tiny(tmp_path):
    result = CliRunner().invoke(app, ["bench", "grounding", "--out", str(tmp_path)])
    assert result.exit_code != 0
    missing = ["bench", "grounding", "--model-dir", str(tmp_path), "--out", str(tmp_path)]
    result = CliRunner().invoke(app, missing)
    assert result.exit_code != 0 and "hf download" in result.output
