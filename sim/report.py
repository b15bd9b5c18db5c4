"""The ablation report: our pooled metrics beside the paper's, as ``ablation.json`` and
``ablation.md``.

The JSON is the record (every rate with the counts it was pooled from, per configuration and
per layout, the VLM's calls per minute, the runtime medians, the effective configuration and
the error models of the simulation); the markdown is rendered from that JSON alone, so it can
be regenerated from a stored result. Paper figures are kept as fractions, like ours; the
markdown shows percentages.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .failure_chain import summarise
from .metrics import MATCH_TOLERANCE_M, TrialRecord, pool, runtime_medians, trial_counts
from .paper import (  # noqa: F401 - re-exported: the report's public names live here too
    DRAWN_STAGES,
    PAPER_CONFIGS,
    PAPER_LAYOUT_CONFIG,
    PAPER_LAYOUTS,
    PAPER_RUNTIME_MS,
    RATE_COUNTS,
    RATES,
    _ordered,
    layout_key,
    paper_layout,
)
from .report_md import render_markdown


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


def provenance(cwd: str | Path | None = None) -> dict[str, Any]:
    """What produced a results file: ``git_commit`` (``git rev-parse --short HEAD``, with
    "-dirty" when tracked files differ from it; None without git) and ``command`` (the command
    line, ``sys.argv`` joined)."""
    where = Path(cwd) if cwd is not None else Path(__file__).resolve().parent
    commit = None
    try:
        run = {"cwd": where, "capture_output": True, "text": True, "timeout": 10}
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], check=True, **run)
        commit = head.stdout.strip() or None
        if commit and subprocess.run(["git", "diff", "--quiet", "HEAD"], **run).returncode:
            commit += "-dirty"
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"git_commit": commit, "command": " ".join(sys.argv)}


def _chains(records: Sequence[TrialRecord]) -> dict[str, Any]:
    """``failure_chain.summarise`` over the failed records, and how many failed without a chain
    (a crashed trial, or a record from before chains)."""
    failed = [r for r in records if not r.success]
    missing = sum(1 for r in failed if not r.chain)
    return summarise([r.chain for r in failed]) | {"failed_without_chain": missing}


def vlm_calls(records: Sequence[TrialRecord]) -> dict[str, Any]:
    """The VLM's request rate pooled over ``records`` (those that recorded their sensor time):
    requests (early ones among them) per minute of sensor time, and the highest trial's rate;
    the paper's budget is one request per 5 s, 12 a minute."""
    timed = [r for r in records if r.sensor_time_s > 0]
    minutes = sum(r.sensor_time_s for r in timed) / 60.0
    requests = sum(r.vlm_requests for r in timed)
    return {
        "trials": len(timed),
        "requests": requests,
        "early_requests": sum(r.vlm_early_requests for r in timed),
        "sensor_min": minutes,
        "calls_per_min": requests / minutes if minutes > 0 else None,
        "trial_max_calls_per_min": max((r.vlm_calls_per_min for r in timed), default=None),
    }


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
        "runtime_drawn": list(DRAWN_STAGES),
        "vlm_calls": {n: vlm_calls([r for r in records if r.config == n]) for n in configs},
        "metrics": {"match_tolerance_m": tol, "one_to_one": one_to_one, "pooled": True},
        "failure_chains": {
            n: summarise([r.chain for r in records if r.config == n and not r.success])
            | {
                "failed_without_chain": sum(
                    1 for r in records if r.config == n and not r.success and not r.chain
                )
            }
            for n in configs
        },
        "runs": [
            {"layout": r.layout, "config": r.config, "seed": r.seed, "failure": r.failure}
            | {"failure_physical": r.failure_physical, "failure_kind": r.failure_kind}
            | {"intrusions": _jsonable(list(r.intrusions)), "chain": _jsonable(r.chain)}
            | {"counts": c.as_dict(), "vlm_calls_per_min": r.vlm_calls_per_min}
            | {"vlm_requests": r.vlm_requests, "vlm_early_requests": r.vlm_early_requests}
            | {"sensor_time_s": r.sensor_time_s}
            for r, c in zip(records, counts, strict=True)
        ],
        "config": _jsonable(config) if config is not None else {},
        "error_models": _jsonable(error_models) if error_models is not None else {},
    }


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
    report["provenance"] = provenance()
    json_path, md_path = out / "ablation.json", out / "ablation.md"
    json_path.write_text(json.dumps(report, indent=2) + "\n")
    md_path.write_text(render_markdown(report))
    return json_path, md_path
