"""The grounding benchmark's speed-lever sweep: named configurations of ``GdinoSam2Options``.

``navpatch bench grounding --sweep levers`` (or a comma-separated list of names) times each
configuration after the main run and writes each one's figures into ``grounding.json`` under
``sweep``; ``deploy/gpu_check.sh`` runs it on a GPU. ``services/grounding/hf_speed.py`` says what
each lever does; on cpu TF32 is a no-op and the concurrent encoder a worker thread, which
``speed`` in each entry records.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

_ALL = {"detector_tf32": True, "detector_preprocess": "torch", "segmenter_concurrent": True}
LEVERS: dict[str, dict[str, Any]] = {
    "default": {},
    "tf32": {"detector_tf32": True},
    "detector_bf16": {"detector_dtype": "bfloat16"},
    "torch_preprocess": {"detector_preprocess": "torch"},
    "edge_600": {"detector_shortest_edge": 600},
    "edge_480": {"detector_shortest_edge": 480},
    "concurrent": {"segmenter_concurrent": True},
    "compile": {"compile": True},
    "all_800": {**_ALL, "compile": True},
    "all_600": {**_ALL, "compile": True, "detector_shortest_edge": 600},
    "all_600_eager": {**_ALL, "detector_shortest_edge": 600},
}
"""Configurations a sweep can time: GdinoSam2Options fields on top of the run's. ``all_*``
combine the levers; ``all_600_eager`` is ``all_600`` without torch.compile."""


def sweep_names(spec: str | Sequence[str] | None) -> list[str]:
    """``levers`` (every configuration), or the names given, checked."""
    if not spec:
        return []
    names = spec.split(",") if isinstance(spec, str) else list(spec)
    names = [n.strip() for n in names if n.strip()]
    if names == ["levers"]:
        return list(LEVERS)
    unknown = [n for n in names if n not in LEVERS]
    if unknown:
        raise ValueError(f"unknown sweep configuration(s) {unknown}; known: levers, {list(LEVERS)}")
    return names


def lever_figures(result: dict[str, Any], levers: dict[str, Any]) -> dict[str, Any]:
    """One sweep configuration's entry: its options, what they did, each phrase count's times."""
    keys = ("total_ms", "detector_ms", "segmenter_ms", "boxes_per_frame")
    return {
        "options": dict(levers),
        "speed": result["speed"],
        "dtype": result["dtype"],
        "load_s": result["load_s"],
        "phrases": {n: {k: r[k] for k in keys} for n, r in result["phrases"].items()},
    }


def sweep_lines(result: dict[str, Any]) -> list[str]:
    """One summary line per sweep configuration: the median per phrase count."""
    lines = []
    for name, r in result.get("sweep", {}).items():
        times = ", ".join(
            f"{n} phrases {p['total_ms']['median']:.1f} (detector {p['detector_ms']['median']:.1f})"
            for n, p in r["phrases"].items()
        )
        lines.append(f"  sweep {name}: median ms {times}")
    return lines
