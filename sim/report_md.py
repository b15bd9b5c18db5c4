"""``ablation.md``, rendered from the report dict alone (``navpatch.sim.report``), so that it
can be regenerated from a stored ``ablation.json``.

Tables: the configurations beside the paper (SR strict and FCR per event are the paper's
columns; SR physical, FCR per patch and keep-out intrusions are ours only), the per-layout
table, the failure chains per configuration (kinds, no-path causes, labels of blocking and
involved patches), the VLM's calls per minute against the paper's 0.2 Hz budget, and the
runtime medians with the simulated models' drawn latencies labelled "(drawn)". The first lines
name the commit and the command that produced the file.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .failure_chain import LABELS
from .paper import DRAWN_STAGES, PAPER_CONFIGS, PAPER_LAYOUT_CONFIG, RATE_COUNTS, paper_layout

COLUMNS = (  # (rate, header, the paper has it)
    ("sr", "SR strict", True),
    ("sr_physical", "SR physical", False),
    ("fcr", "FCR/event", True),
    ("fcr_patch", "FCR/patch", False),
    ("mcr", "MCR", True),
    ("pur", "PUR", True),
)


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{100.0 * v:.1f} %"


def _ours(entry: Mapping[str, Any], rate: str) -> str:
    """ "72.0 % (36/50)": our rate and the pooled counts it comes from."""
    num, den = RATE_COUNTS[rate]
    c = entry["counts"]
    if num not in c:  # a report written before this rate existed
        return "-"
    return f"{_pct(entry.get(rate))} ({c[num]}/{c[den]})"


def _table(
    label: str, rows: list[tuple[str, Mapping[str, Any], Mapping[str, Any] | None]]
) -> list[str]:
    """Rows of (label, our entry, paper entry or None): ours and the paper's side by side."""
    head = [label, "trials"]
    for _, name, in_paper in COLUMNS:
        head += [f"{name} ours", f"{name} paper"] if in_paper else [f"{name} ours"]
    head.append("intrusions (trials)")
    out = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for label, ours, paper in rows:
        cells = [
            label,
            f"{ours['trials']} ({paper['trials']:.0f})" if paper else f"{ours['trials']}",
        ]
        for rate, _, in_paper in COLUMNS:
            cells.append(_ours(ours, rate))
            if in_paper:
                cells.append(_pct(paper[rate]) if paper else "-")
        c = ours["counts"]
        cells.append(f"{c.get('intrusions', '-')} ({c.get('intruded', '-')})")
        out.append("| " + " | ".join(cells) + " |")
    return out


def _chains(report: Mapping[str, Any]) -> list[str]:
    chains = report.get("failure_chains") or {}
    if not chains:
        return []
    kinds = ("collision", "no_path", "intrusion", "other")
    causes = ("patch", "patch_set", "geometric", "path_exists")
    head = ["configuration", "failed", *kinds, *(f"no path: {c}" for c in causes)]
    head += [f"blocking {lab}" for lab in LABELS] + [f"involved {lab}" for lab in LABELS]
    lines = [
        "## Failure chains (failed trials, SR strict; rules in `sim/failure_chain.py`)",
        "",
        "A failed trial counts once, under the first kind that applies (collision, no path, "
        "intrusion, other). Blocking: patches whose removal opens a path (a blocking set counts "
        "each member); involved: the touched object's patch at a contact.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + " --- |" * len(head),
    ]
    for name, s in chains.items():
        cells = [name, str(s["failed"])] + [str(s["kinds"].get(k, 0)) for k in kinds]
        cells += [str(s["no_path_causes"].get(c, 0)) for c in causes]
        cells += [str(s["blocking_labels"].get(lab, 0)) for lab in LABELS]
        cells += [str(s["involved_labels"].get(lab, 0)) for lab in LABELS]
        lines.append("| " + " | ".join(cells) + " |")
    return [*lines, ""]


def _vlm_calls(report: Mapping[str, Any]) -> list[str]:
    calls = report.get("vlm_calls") or {}
    if not calls:  # a report written before calls were counted
        return []
    lines = [
        "## VLM calls (requests per minute of sensor time; the paper's 0.2 Hz is 12 a minute)",
        "",
        "| configuration | trials | requests | early | sensor min | calls/min | max trial |",
        "|" + " --- |" * 7,
    ]
    for name, c in calls.items():
        rate, top = c.get("calls_per_min"), c.get("trial_max_calls_per_min")
        cells = [name, str(c["trials"]), str(c["requests"]), str(c["early_requests"])]
        cells.append(f"{c['sensor_min']:.1f}")
        cells += ["-" if v is None else f"{v:.2f}" for v in (rate, top)]
        lines.append("| " + " | ".join(cells) + " |")
    return [*lines, ""]


def _runtime(report: Mapping[str, Any]) -> list[str]:
    paper = report["paper"]
    drawn = set(report.get("runtime_drawn", DRAWN_STAGES))
    configs = list(report["runtime_ms"])
    stages = sorted(
        {s for v in report["runtime_ms"].values() for s in v} | set(paper["runtime_ms"])
    )
    lines = ["## Runtime (ms: median per run, then median across runs)", ""]
    lines += ["| stage | " + " | ".join([*configs, "paper"]) + " |"]
    lines += ["|" + " --- |" * (len(configs) + 2)]
    for s in stages:
        vals = [report["runtime_ms"][n].get(s) for n in configs] + [paper["runtime_ms"].get(s)]
        name = f"{s} (drawn)" if s in drawn else s
        lines.append(
            f"| {name} | " + " | ".join("-" if v is None else f"{v:.1f}" for v in vals) + " |"
        )
    return [
        *lines,
        "",
        "(drawn): the simulated models' latencies, drawn by the error model, not measured.",
        "",
    ]


def render_markdown(report: Mapping[str, Any]) -> str:
    """``ablation.md`` from the report dict: ablation, per layout, failure chains, runtime."""
    paper = report["paper"]
    prov = report.get("provenance") or {}
    lines = ["# NavPatch ablation: simulation beside the paper", ""]
    if prov:
        lines += [f"Commit `{prov.get('git_commit')}`, command `{prov.get('command')}`.", ""]
    lines += [
        "Ours: rate (numerator/denominator) from counts pooled over runs; paper: SPEC's tables. "
        "Trials: ours (paper). SR strict = successes/trials (every contact fails, keep-out "
        "zones included), SR physical = the same with only solid contact failing, "
        "FCR/event = false commits/committed events, FCR/patch = false patches/patches, "
        "MCR = missed/visible objects, PUR = changed/routed observations; intrusions = "
        "keep-out entries (trials with one). "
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
    lines += ["", *_chains(report), *_vlm_calls(report), *_runtime(report)]
    lines += ["Effective configuration and error models: see `ablation.json`.", ""]
    return "\n".join(lines)
