"""``navpatch bench grounding --tiny`` end to end: random tiny models, a few frames, the JSON.

``--random-weights`` (the real architectures) is too slow for the CPU here; its configs are checked
in ``tests/unit/test_grounding_random.py`` and its run belongs to ``deploy/gpu_check.sh``.
"""

import json

import PIL  # noqa: F401  (the grounding extra: a missing one fails here, never skips)
import torch  # noqa: F401
import transformers  # noqa: F401
from typer.testing import CliRunner

from navpatch.cli import app


def test_bench_grounding_tiny_writes_its_json(tmp_path):
    args = ["bench", "grounding", "--tiny", "--frames", "2", "--width", "160", "--height", "120"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "grounding.json").read_text())
    assert report["frames"] == 2 and report["phrase_counts"] == [1, 4, 8]
    assert report["image"] == {"width": 160, "height": 120}
    assert report["device"] == "cpu" and report["dtype"]["detector"] == "float32"
    assert set(report["phrases"]) == {"1", "4", "8"}
    tokens = []
    for n, run in report["phrases"].items():
        assert run["prompt"].count(".") == int(n)
        for part in ("total_ms", "detector_ms", "segmenter_ms"):
            assert 0 <= run[part]["median"] <= run[part]["p99"]
        assert run["total_ms"]["median"] > 0
        assert run["detector_ms"]["median"] + run["segmenter_ms"]["median"] <= (
            run["total_ms"]["max"] + 1
        )
        assert run["max_boxes"] == int(n)  # random weights: one box per phrase at most
        assert run["boxes_per_frame"]["max"] <= int(n)
        tokens.append(run["tokens"])
    assert tokens == sorted(tokens) and tokens[0] == 6  # [CLS] orange traffic cone . [SEP]
    assert report["target"] == {"phrases": 4, "total_median_ms": 40.0, "device": "H100"}
    assert report["segmenter_fixed_boxes_ms"]["boxes"] == 4
    assert report["models"]["weights"] == "tiny"
    assert report["config"]["detector_hub_id"] == "IDEA-Research/grounding-dino-tiny"
    assert {"torch", "transformers"} <= set(report["machine"]["packages"])
    assert "4 phrases: total" in result.output and "target 40.0 ms" in result.output


def test_bench_grounding_phrase_counts_and_box_cap_are_options(tmp_path):
    args = ["bench", "grounding", "--tiny", "--frames", "1", "--width", "64", "--height", "48"]
    args += ["--phrases", "2", "--max-boxes", "3", "--out", str(tmp_path)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "grounding.json").read_text())
    assert list(report["phrases"]) == ["2"] and report["phrases"]["2"]["max_boxes"] == 3
    for bad in ("0", "9", "one"):
        result = CliRunner().invoke(app, [*args[:-4], "--phrases", bad, "--out", str(tmp_path)])
        assert result.exit_code != 0


def test_bench_grounding_half_precision_segmenter_is_compared_with_float32(tmp_path):
    args = ["bench", "grounding", "--tiny", "--frames", "1", "--width", "64", "--height", "48"]
    args += ["--segmenter-dtype", "bfloat16", "--out", str(tmp_path)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "grounding.json").read_text())
    assert report["dtype"]["segmenter"] == "bfloat16"
    iou = report["mask_iou_vs_float32"]
    assert 0.0 <= iou["min"] <= iou["mean"] <= 1.0


def test_bench_grounding_needs_one_source_of_weights(tmp_path):
    result = CliRunner().invoke(app, ["bench", "grounding", "--out", str(tmp_path)])
    assert result.exit_code != 0
    both = ["bench", "grounding", "--tiny", "--random-weights", "--out", str(tmp_path)]
    assert CliRunner().invoke(app, both).exit_code != 0
    missing = ["bench", "grounding", "--model-dir", str(tmp_path), "--out", str(tmp_path)]
    result = CliRunner().invoke(app, missing)
    assert result.exit_code != 0 and "hf download" in result.output


def test_bench_grounding_sweeps_the_speed_levers_into_its_json(tmp_path):
    args = ["bench", "grounding", "--tiny", "--frames", "1", "--width", "64", "--height", "48"]
    args += ["--phrases", "1", "--sweep", "default,torch_preprocess,concurrent,tf32"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "grounding.json").read_text())
    sweep = report["sweep"]
    assert list(sweep) == ["default", "torch_preprocess", "concurrent", "tf32"]
    assert sweep["default"]["options"] == {} and sweep["default"]["speed"] == report["speed"]
    assert sweep["torch_preprocess"]["speed"]["detector_preprocess"] == "torch"
    assert sweep["concurrent"]["speed"]["segmenter_concurrent"] == "cpu thread"
    assert sweep["tf32"]["speed"]["detector_tf32"] == "no-op on cpu"
    for entry in sweep.values():
        assert entry["phrases"]["1"]["total_ms"]["median"] > 0
    assert "sweep concurrent: median ms 1 phrases" in result.output
    bad = [*args[:-1], "warp_drive", "--out", str(tmp_path)]
    result = CliRunner().invoke(app, bad)
    assert result.exit_code != 0 and "unknown sweep" in result.output
