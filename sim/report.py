"""The ablation report: our pooled metrics beside the paper's, as ``ablation.json`` and
``ablation.md``.

The JSON is the record (every rate with the counts it was pooled from, per configuration and
per layout, the runtime medians, the effective configuration and the error models of the
simulation); the markdown is rendered from that JSON alone, so it can be regenerated from a
stored result. Paper figures are kept as fractions, like ours; the markdown shows percentages.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .metrics import MATCH_TOLERANCE_M, TrialRecord, pool, runtime_medians, trial_counts

# SPEC "Evaluation": the paper's Table of layouts (navpatch only) and its ablation table.
PAPER_LAYOUTS: dict[str, dict[str, float]] = {
    "Mixed-A": {"trials": 10, "sr": 0.700, "fcr": 0.422, "mcr": 0.350, "pur": 0.081},
    "Mixed-B": {"trials": 10, "sr": 0.700, "fcr": 0.373, "mcr": 0.347, "pur": 0.085},
    "ADD-focused": {"trials": 10, "sr": 1.000, "fcr": 0.473, "mcr": 0.033, "pur": 0.078},
    "REMOVE-focused": {"trials": 10, "sr": 1.000, "fcr": 0.273, "mcr": 0.200, "pur": 0.017},
    "EXTEND-focused": {"trials": 10, "sr": 0.900, "fcr": 0.385, "mcr": 0.200, "pur": 0.054},
}
PAPER_CONFIGS: dict[str, dict[str, float]] = {
    "frame-wise": {"trials": 50, "sr": 0.700, "fcr": 0.684, "mcr": 0.224, "pur": 0.954},
    "quality-only": {"trials": 50, "sr": 0.660, "fcr": 0.646, "mcr": 0.241, "pur": 0.886},
    "temporal-only": {"trials": 50, "sr": 0.540, "fcr": 0.541, "mcr": 0.276, "pur": 0.059},
    "navpatch": {"trials": 50, "sr": 0.860, "fcr": 0.407, "mcr": 0.249, "pur": 0.069},
}
PAPER_RUNTIME_MS = {"vlm": 1801.0, "grounding": 131.1, "detection_to_commit": 101.9}
PAPER_LAYOUT_CONFIG = "navpatch"  # the configuration the paper's per-layout table reports
RATES = ("sr", "fcr", "mcr", "pur")
RATE_COUNTS = {  # rate -> (numerator, denominator) in Counts
    "sr": ("success", "trials"),
    "fcr": ("false_commits", "committed"),
    "mcr": ("missed", "visible"),
    "pur": ("changed", "routed"),
}


def layout_key(name: str) -> str:
    """Spelling-free layout name ("Mixed-A", "mixed_a" and "mixed-a" all give "mixeda")."""
    return re.sub(r"[^a-z0-9]", "", name.lower())


def paper_layout(name: str) -> dict[str, float] | None:
    """The paper's row for one of our layouts, matched by ``layout_key``."""
    return next((v for k, v in PAPER_LAYOUTS.items() if layout_key(k) == layout_key(name)), None)


def _ordered(names: Iterable[str], reference: Iterable[str]) -> list[str]:
    """Names in the paper's order first (matched by ``layout_key``), then the rest sorted."""
    names = sorted(set(names))
    order = {layout_key(r): i for i, r in enumerate(reference)}
    return sorted(names, key=lambda n: (order.get(layout_key(n), len(order)), n))


def _jsonable(x: Any) -> Any:
    """Plain JSON values from pydantic models, dataclasses, enums, numpy and paths."""
    if hasattr(x, "model_dump"):
        return x.model_dump(mode="json")
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return _jsonable(dataclasses.asdict(x))
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple | set):
        return [_jsonable(v) for v in x]
    if isinstance(x, enum.Enum):
        return x.value
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return x


def build_report(
    records: Sequence[TrialRecord],
    *,
    config: Any = None,
    error_models: Any = None,
    tol: float = MATCH_TOLERANCE_M,
    one_to_one: bool = True,
) -> dict[str, Any]:
    """The report as a JSON-ready dict; each record must carry its ``objects``."""
    counts = [trial_counts(r, tol=tol, one_to_one=one_to_one) for r in records]
    configs = _ordered((r.config for r in records), PAPER_CONFIGS)
    layouts = _ordered((r.layout for r in records), PAPER_LAYOUTS)

    def rates(keep) -> dict[str, Any]:
        return pool(c for r, c in zip(records, counts, strict=True) if keep(r)).as_dict()

    return {
        "configs": {n: rates(lambda r, n=n: r.config == n) for n in configs},
        "per_layout": {
            lay: {
                n: rates(lambda r, n=n, lay=lay: r.config == n and r.layout == lay)
                for n in configs
                if any(r.config == n and r.layout == lay for r in records)
            }
            for lay in layouts
        },
        "paper": {
            "configs": PAPER_CONFIGS,
            "per_layout": {"config": PAPER_LAYOUT_CONFIG, "layouts": PAPER_LAYOUTS},
            "runtime_ms": PAPER_RUNTIME_MS,
        },
        "runtime_ms": {n: runtime_medians(r for r in records if r.config == n) for n in configs},
        "metrics": {"match_tolerance_m": tol, "one_to_one": one_to_one, "pooled": True},
        "runs": [
            {"layout": r.layout, "config": r.config, "seed": r.seed, "failure": r.failure}
            | {"counts": c.as_dict()}
            for r, c in zip(records, counts, strict=True)
        ],
        "config": _jsonable(config) if config is not None else {},
        "error_models": _jsonable(error_models) if error_models is not None else {},
    }


# markdown ---------------------------------------------------------------------------------


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{100.0 * v:.1f} %"


def _ours(entry: Mapping[str, Any], rate: str) -> str:
    """ "72.0 % (36/50)": our rate and the pooled counts it comes from."""
    num, den = RATE_COUNTS[rate]
    c = entry["counts"]
    return f"{_pct(entry[rate])} ({c[num]}/{c[den]})"


def _table(
    label: str, rows: list[tuple[str, Mapping[str, Any], Mapping[str, Any] | None]]
) -> list[str]:
    """Rows of (label, our entry, paper entry or None): ours and the paper's side by side."""
    head = [label, "trials"] + [f"{r.upper()} {w}" for r in RATES for w in ("ours", "paper")]
    out = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for label, ours, paper in rows:
        cells = [
            label,
            f"{ours['trials']} ({paper['trials']:.0f})" if paper else f"{ours['trials']}",
        ]
        for r in RATES:
            cells += [_ours(ours, r), _pct(paper[r]) if paper else "-"]
        out.append("| " + " | ".join(cells) + " |")
    return out


def render_markdown(report: Mapping[str, Any]) -> str:
    """``ablation.md`` from the report dict: ablation, per layout, runtime."""
    paper = report["paper"]
    lines = [
        "# NavPatch ablation: simulation beside the paper",
        "",
        "Ours: rate (numerator/denominator) from counts pooled over runs; paper: SPEC's tables. "
        "Trials: ours (paper). SR = successes/trials, FCR = false commits/committed, "
        "MCR = missed/visible objects, PUR = changed/routed observations. "
        f"Matching tolerance {report['metrics']['match_tolerance_m']} m, "
        f"one to one: {report['metrics']['one_to_one']}.",
        "",
        "## Configurations (all layouts pooled)",
        "",
    ]
    rows = [(n, e, paper["configs"].get(n)) for n, e in report["configs"].items()]
    lines += _table("configuration", rows)
    lines += ["", f"## Per layout, {PAPER_LAYOUT_CONFIG} (the paper's layout table)", ""]
    rows = [
        (lay, by_cfg[PAPER_LAYOUT_CONFIG], paper_layout(lay))
        for lay, by_cfg in report["per_layout"].items()
        if PAPER_LAYOUT_CONFIG in by_cfg
    ]
    if PAPER_LAYOUT_CONFIG in report["configs"]:
        rows.append(
            ("overall", report["configs"][PAPER_LAYOUT_CONFIG], PAPER_CONFIGS[PAPER_LAYOUT_CONFIG])
        )
    lines += _table("layout", rows)
    lines += ["", "## Per layout and configuration", ""]
    rows = []
    for lay, by_cfg in report["per_layout"].items():
        for n, e in by_cfg.items():
            ref = paper_layout(lay) if n == PAPER_LAYOUT_CONFIG else None
            rows.append((f"{lay} / {n}", e, ref))
    lines += _table("layout / configuration", rows)
    lines += ["", "## Runtime (ms: median per run, then median across runs)", ""]
    configs = list(report["runtime_ms"])
    stages = sorted(
        {s for v in report["runtime_ms"].values() for s in v} | set(paper["runtime_ms"])
    )
    lines += ["| stage | " + " | ".join([*configs, "paper"]) + " |"]
    lines += ["|" + " --- |" * (len(configs) + 2)]
    for s in stages:
        vals = [report["runtime_ms"][n].get(s) for n in configs] + [paper["runtime_ms"].get(s)]
        lines.append(
            f"| {s} | " + " | ".join("-" if v is None else f"{v:.1f}" for v in vals) + " |"
        )
    lines += ["", "Effective configuration and error models: see `ablation.json`.", ""]
    return "\n".join(lines)


def write_report(
    out_dir: str | Path,
    records: Sequence[TrialRecord],
    *,
    config: Any = None,
    error_models: Any = None,
    tol: float = MATCH_TOLERANCE_M,
    one_to_one: bool = True,
) -> tuple[Path, Path]:
    """Write ``ablation.json`` and ``ablation.md`` into ``out_dir``; return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = build_report(
        records, config=config, error_models=error_models, tol=tol, one_to_one=one_to_one
    )
    json_path, md_path = out / "ablation.json", out / "ablation.md"
    json_path.write_text(json.dumps(report, indent=2) + "\n")
    md_path.write_text(render_markdown(report))
    return json_path, md_path
