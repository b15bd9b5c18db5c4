"""The paper's figures (SPEC "Evaluation") and the names the report and its markdown share."""

from __future__ import annotations

import re
from collections.abc import Iterable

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
DRAWN_STAGES = ("grounding", "vlm")
"""Runtime stages whose samples the simulated models draw from their error model (not measured):
every table labels them "(drawn)"."""
PAPER_LAYOUT_CONFIG = "navpatch"  # the configuration the paper's per-layout table reports
RATES = ("sr", "fcr", "mcr", "pur")
RATE_COUNTS = {  # rate -> (numerator, denominator) in Counts
    "sr": ("success", "trials"),
    "sr_physical": ("success_physical", "trials"),
    "fcr": ("false_commits", "committed"),
    "fcr_patch": ("false_patches", "patches"),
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
