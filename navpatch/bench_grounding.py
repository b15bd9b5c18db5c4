"""``navpatch bench grounding``: per-frame latency of GroundingDINO + SAM 2.1 for 1, 4, 8 phrases.

Over 300 lines because inputs, timing, reference checks and report are one measurement.

The frames are the synthetic scenario's RGB frames, resized to the benchmark's image size (640 x
480 by default, the paper's RealSense colour stream). For each phrase count (``phrase_counts``,
default 1, 4, 8) the prompt holds that many VLM phrases (the scenario's four, then four more) and
every frame runs the ``gdino_sam2`` backend's ``detect`` once, after one untimed warm-up frame;
the sample is its wall time, split into detector (prompt, forward pass, box mapping) and
segmenter (image embedding, one batched decode, masks at full size). Because how many boxes the
detector returns depends on the weights and the image, the segmenter is also timed on a fixed
number of boxes per frame, and boxes per frame are reported.

Weights: a downloaded model folder; ``random_weights``, the real architectures with random
weights (``hf_random``: written to a temporary folder and loaded the normal way, so the timing is
the real models'); or ``tiny``, random tiny models (a smoke test: the numbers then say nothing).
Random weights let noise pass any threshold, so boxes per frame are capped at the phrase count
(one instance per phrase) unless ``max_boxes`` says otherwise.

When the segmenter runs in half precision, each frame's masks are compared with those of a
float32 copy of it on the same boxes (mean and minimum IoU), so a GPU run tells whether half
precision holds accuracy. Writes ``DIR/grounding.json`` with the effective backend options inside.
``sweep``: configurations of the GPU speed levers (``bench_levers``), each timed again.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Sequence
from importlib.metadata import version
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from navpatch.bench import machine
from navpatch.bench_levers import LEVERS, lever_figures, sweep_lines, sweep_names
from navpatch.services.grounding.gdino_sam2_config import GdinoSam2Options
from navpatch.shared.messages import Proposal, RgbImage

PAPER_MS = 131.1
"""The paper's GroundingDINO + SAM 2.1 time per frame (real robot, RTX 4090 Laptop GPU)."""
TARGET = {"phrases": 4, "total_median_ms": 40.0, "device": "H100"}
"""The issue's target: median detection + segmentation per 640 x 480 frame, 4 phrases, an H100."""

MORE_PHRASES = [
    Proposal(
        category="wet floor sign",
        phrase="yellow wet floor sign",
        action="EXTEND",
        confidence=0.9,
        mode="AROUND",
        extent="small",
    ),
    Proposal(category="glass door", phrase="glass door", action="ADD", confidence=0.8),
    Proposal(category="chair", phrase="office chair", action="ADD", confidence=0.8),
    Proposal(
        category="person",
        phrase="person",
        action="EXTEND",
        confidence=0.9,
        mode="AROUND",
        extent="medium",
    ),
]
"""Phrases 5 to 8, after the scenario's four (their words are in ``hf_tiny.WORDS``)."""


def bench_proposals(n: int) -> list[Proposal]:
    """The first ``n`` (1 to 8) benchmark proposals: the scenario's VLM answer, then more."""
    from navpatch.synthetic import SyntheticScenario

    answer = SyntheticScenario(seed=0).vlm_script()["answers"][0]["proposals"]
    proposals = [Proposal(**{k: a[k] for k in a if k in Proposal.model_fields}) for a in answer]
    proposals += MORE_PHRASES
    if not 1 <= n <= len(proposals):
        raise ValueError(f"phrase counts go from 1 to {len(proposals)}, not {n}")
    return proposals[:n]


def bench_frames(n: int, width: int, height: int) -> list[RgbImage]:
    """``n`` synthetic frames spread over the run, resized to ``width`` x ``height``."""
    from navpatch.synthetic import SyntheticScenario

    scenario = SyntheticScenario(seed=0)
    picks = np.linspace(12, scenario.n_frames - 1, min(n, scenario.n_frames - 12)).astype(int)
    frames = []
    for i, k in enumerate(np.resize(picks, n)):
        rgb = scenario.frame(int(k)).rgb
        h0, w0 = rgb.image.shape[:2]
        sx, sy = width / w0, height / h0
        k_ = rgb.intrinsics
        intrinsics = k_.model_copy(
            update={
                "fx": k_.fx * sx,
                "fy": k_.fy * sy,
                "cx": k_.cx * sx,
                "cy": k_.cy * sy,
                "width": width,
                "height": height,
            }
        )
        image = cv2.resize(rgb.image, (width, height), interpolation=cv2.INTER_LINEAR)
        frames.append(rgb.model_copy(update={"seq": i, "intrinsics": intrinsics, "image": image}))
    return frames


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {"median": 0.0, "p99": 0.0, "mean": 0.0, "max": 0.0}
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "mean": float(a.mean()),
        "max": float(a.max()),
    }


def _mask_iou(a: np.ndarray, b: np.ndarray) -> list[float]:
    inter = (a & b).reshape(len(a), -1).sum(1)
    union = (a | b).reshape(len(a), -1).sum(1)
    return [float(i / u) if u else 1.0 for i, u in zip(inter, union, strict=True)]


def run_grounding_bench(
    out: Path,
    model_dir: Path | None = None,
    device: str = "auto",
    frames: int = 50,
    phrase_counts: Sequence[int] = (1, 4, 8),
    tiny: bool = False,
    random_weights: bool = False,
    width: int = 640,
    height: int = 480,
    fixed_boxes: int = 4,
    max_boxes: int | None = None,
    sweep: str | Sequence[str] | None = None,
    **options: Any,
) -> dict[str, Any]:
    """Run the benchmark; ``options`` are further ``GdinoSam2Options`` fields, ``sweep`` the
    ``LEVERS`` configurations timed after the main run.

    ``max_boxes`` caps boxes per frame; None: the backend's cap for downloaded weights, the
    phrase count for random ones.
    """
    if sum((model_dir is not None, tiny, random_weights)) != 1:
        raise ValueError("give one of: a model folder (--model-dir), --random-weights, --tiny")
    most = 4 + len(MORE_PHRASES)
    if not phrase_counts or any(not 1 <= n <= most for n in phrase_counts):
        raise ValueError(f"phrase counts go from 1 to {most}, not {list(phrase_counts)}")
    names = sweep_names(sweep)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="navpatch-models-") as tmp:
        if tiny:
            from navpatch.services.grounding.hf_tiny import write_tiny_models

            model_dir = write_tiny_models(Path(tmp))
        elif random_weights:
            from navpatch.services.grounding.hf_random import write_random_models

            model_dir = write_random_models(Path(tmp))
        if max_boxes is None and not (tiny or random_weights):
            max_boxes = GdinoSam2Options(**options).max_boxes
        args = (model_dir, device, frames, phrase_counts, width, height, fixed_boxes, max_boxes)
        result = _measure(*args, options)
        if names:
            result["sweep"] = {
                name: lever_figures(
                    result if not LEVERS[name] else _measure(*args, options | LEVERS[name], False),
                    LEVERS[name],
                )
                for name in names
            }
    result["models"]["weights"] = "tiny" if tiny else "random" if random_weights else "pretrained"
    (out / "grounding.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _measure(
    model_dir, device, n_frames, counts, width, height, fixed_boxes, max_boxes, options, full=True
) -> dict[str, Any]:
    """Load the backend with ``options`` and time each phrase count; ``full``: also the
    segmenter on fixed boxes and half precision against float32 (the main run's extras)."""
    from navpatch.services.grounding.gdino_sam2 import GdinoSam2Backend

    t0 = time.perf_counter()
    backend = GdinoSam2Backend.from_options(
        model_dir=model_dir, device=device, warmup_image_hw=(height, width), **options
    )
    load_s = time.perf_counter() - t0
    images = bench_frames(n_frames, width, height)
    phrases = {}
    for n in counts:
        cap = n if max_boxes is None else max_boxes
        backend.options = backend.options.model_copy(update={"max_boxes": cap})
        phrases[str(n)] = _phrase_run(backend, images, bench_proposals(n))
    fixed = np.array(
        [[w0 * width, h0 * height, w1 * width, h1 * height] for w0, h0, w1, h1 in _fixed_boxes()]
    )[:fixed_boxes]
    reference = _float32_reference(backend) if full else None
    seg_fixed, ious = [], []
    for image in images if full else ():
        t = time.perf_counter()
        masks = backend.segment(image.image, fixed)
        seg_fixed.append((time.perf_counter() - t) * 1e3)
        if reference is not None:
            ref = reference.decode(reference.embed(image.image), fixed, height, width)
            ious.extend(_mask_iou(masks, ref))
    info, paths = backend.describe(), backend.options.model_paths()
    backend.close()
    return {
        "device": info["device"],
        "device_name": info["device_name"],
        "dtype": info["dtype"],
        "speed": info["speed"],
        "image": {"width": width, "height": height},
        "frames": len(images),
        "phrase_counts": [int(n) for n in counts],
        "phrases": phrases,
        "segmenter_fixed_boxes_ms": {"boxes": len(fixed), **_stats(seg_fixed)},
        "mask_iou_vs_float32": None if reference is None else _stats(ious) | {"min": min(ious)},
        "target": dict(TARGET),
        "paper_ms": PAPER_MS,
        "load_s": load_s,
        "models": dict(zip(("detector", "segmenter"), map(str, paths), strict=True)),
        "config": info["options"],
        "machine": _machine(),
    }


def _phrase_run(backend, images: list[RgbImage], proposals: list[Proposal]) -> dict[str, Any]:
    """Every frame once with these proposals (after one untimed frame): the timings' stats."""
    backend.detect(images[0], proposals)
    total, detector, segmenter, boxes, dets = [], [], [], [], []
    for image in images:
        t = time.perf_counter()
        found = backend.detect(image, proposals)
        total.append((time.perf_counter() - t) * 1e3)
        detector.append(backend.last_timings_ms["detector"])
        segmenter.append(backend.last_timings_ms["segmenter"])
        boxes.append(backend.last_boxes)
        dets.append(len(found))
    from navpatch.services.grounding.phrases import build_prompt

    prompt = build_prompt(backend.phrases(proposals)[0])[0]
    return {
        "prompt": prompt,
        "tokens": len(backend.detector.processor.tokenizer(prompt)["input_ids"]),
        "max_boxes": backend.options.max_boxes,
        "total_ms": _stats(total),
        "detector_ms": _stats(detector),
        "segmenter_ms": _stats(segmenter),
        "boxes_per_frame": _stats(boxes),
        "detections_per_frame": _stats(dets),
    }


def summary(result: dict[str, Any]) -> list[str]:
    """The result in a few lines: per phrase count, then the target and the paper."""
    lines = [f"{result['device_name']} {result['dtype']}, {result['models']['weights']} weights:"]
    for n, r in result["phrases"].items():
        total = r["total_ms"]
        lines.append(
            f"  {n} phrases: total {total['median']:.1f} ms median, {total['p99']:.1f} p99 "
            f"(detector {r['detector_ms']['median']:.1f}, segmenter "
            f"{r['segmenter_ms']['median']:.1f}); {r['boxes_per_frame']['median']:.0f} boxes"
        )
    lines += sweep_lines(result)
    target = result["target"]
    lines.append(
        f"target {target['total_median_ms']} ms median for {target['phrases']} phrases on an "
        f"{target['device']}; paper {result['paper_ms']} ms"
    )
    return lines


def _fixed_boxes() -> list[tuple[float, float, float, float]]:
    """Boxes as fractions of the image: four objects of different sizes and places."""
    return [(0.1, 0.5, 0.3, 0.9), (0.4, 0.2, 0.7, 0.8), (0.75, 0.6, 0.85, 0.95), (0.0, 0.0, 1, 0.4)]


def _float32_reference(backend):
    """A float32 copy of a half-precision segmenter (None when it already is float32)."""
    if backend.dtypes["segmenter"] == "float32":
        return None
    import torch

    from navpatch.services.grounding import hf_models

    path = backend.options.model_paths()[1]
    opts = backend.options
    return hf_models.Segmenter(path, backend.device, torch.float32, opts.mask_threshold)


def _machine() -> dict[str, Any]:
    import torch

    info = machine()
    info["packages"].update({p: version(p) for p in ("torch", "transformers")})
    info["cuda"] = torch.version.cuda if torch.cuda.is_available() else None
    info["torch_threads"] = torch.get_num_threads()
    return info
