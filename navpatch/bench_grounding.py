"""``navpatch bench grounding``: per-frame latency of GroundingDINO + SAM 2.1, split by model.

The frames are the synthetic scenario's RGB frames, resized to the benchmark's image size (640 x
480 by default, the paper's RealSense colour stream), and the prompt holds the scenario's four
VLM phrases. Each frame runs the ``gdino_sam2`` backend's ``detect`` once; the sample is its wall
time, split into detector (prompt, forward pass, box mapping) and segmenter (image embedding, one
batched decode, masks at full size). Because how many boxes the detector returns depends on the
weights and the image, the segmenter is also timed on a fixed number of boxes per frame.

When the segmenter runs in half precision, each frame's masks are compared with those of a
float32 copy of it on the same boxes (mean and minimum IoU), so a GPU run tells whether half
precision holds accuracy. ``tiny`` builds random tiny models in a temporary folder, so the command
runs anywhere (the numbers then say nothing about the real models).

Writes ``DIR/grounding.json`` with the effective backend options inside.
"""

from __future__ import annotations

import json
import tempfile
import time
from importlib.metadata import version
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from navpatch.bench import machine
from navpatch.shared.messages import Proposal, RgbImage

PAPER_MS = 131.1
"""The paper's GroundingDINO + SAM 2.1 time per frame (real robot, its GPU)."""


def bench_frames(n: int, width: int, height: int) -> tuple[list[RgbImage], list[Proposal]]:
    """``n`` synthetic frames spread over the run, resized to ``width`` x ``height``."""
    from navpatch.synthetic import SyntheticScenario

    scenario = SyntheticScenario(seed=0)
    proposals = [
        Proposal(**{k: a[k] for k in a if k in Proposal.model_fields})
        for a in scenario.vlm_script()["answers"][0]["proposals"]
    ]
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
    return frames, proposals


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
    tiny: bool = False,
    width: int = 640,
    height: int = 480,
    fixed_boxes: int = 4,
    **options: Any,
) -> dict[str, Any]:
    """Run the benchmark; ``options`` are further ``GdinoSam2Options`` fields."""
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="navpatch-tiny-") as tmp:
        if tiny:
            from navpatch.services.grounding.hf_tiny import write_tiny_models

            model_dir = write_tiny_models(Path(tmp))
        if model_dir is None:
            raise ValueError("give a model folder (--model-dir) or --tiny")
        result = _measure(model_dir, device, frames, width, height, fixed_boxes, options)
    result["models"]["tiny"] = tiny
    (out / "grounding.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _measure(model_dir, device, n_frames, width, height, fixed_boxes, options) -> dict[str, Any]:
    from navpatch.services.grounding.gdino_sam2 import GdinoSam2Backend

    t0 = time.perf_counter()
    backend = GdinoSam2Backend.from_options(
        model_dir=model_dir, device=device, warmup_image_hw=(height, width), **options
    )
    load_s = time.perf_counter() - t0
    reference = _float32_reference(backend)
    images, proposals = bench_frames(n_frames, width, height)
    fixed = np.array(
        [[w0 * width, h0 * height, w1 * width, h1 * height] for w0, h0, w1, h1 in _fixed_boxes()]
    )[:fixed_boxes]
    total, detector, segmenter, seg_fixed, boxes, dets, ious = [], [], [], [], [], [], []
    for image in images:
        t = time.perf_counter()
        found = backend.detect(image, proposals)
        total.append((time.perf_counter() - t) * 1e3)
        detector.append(backend.last_timings_ms["detector"])
        segmenter.append(backend.last_timings_ms["segmenter"])
        dets.append(len(found))
        boxes.append(backend.last_boxes)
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
        "image": {"width": width, "height": height},
        "frames": len(images),
        "phrases": len(backend.phrases(proposals)[0]),
        "boxes_per_frame": _stats(boxes),
        "detections_per_frame": _stats(dets),
        "latency_ms": {
            "total": _stats(total),
            "detector": _stats(detector),
            "segmenter": _stats(segmenter),
        },
        "segmenter_fixed_boxes_ms": {"boxes": len(fixed), **_stats(seg_fixed)},
        "mask_iou_vs_float32": None if reference is None else _stats(ious) | {"min": min(ious)},
        "paper_ms": PAPER_MS,
        "load_s": load_s,
        "models": dict(zip(("detector", "segmenter"), map(str, paths), strict=True)),
        "config": info["options"],
        "machine": _machine(),
    }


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
