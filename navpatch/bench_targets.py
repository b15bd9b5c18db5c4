"""``targets`` of ``latency.json``: each of issue 15's targets beside the figure it is set on.

The issue states its latency targets for a quiet 2-core machine, and a shared VM's speed moves
by two times from hour to hour. So the verdict comes with the run's own measure of the machine:
its bare zenoh-python 2 kB hop (``hop_ms.bare.2kB.median``, measured in the same run), beside
the two levels it is read against:

* ``protocol_ms`` (0.25): the level the written protocol for the figures of record takes a run
  at (docs/design.md, "Measured"): the quietest hours of the shared VM these figures come from;
* ``issue_quiet_ms`` (0.04): the bare hop the issue measured on a quiet machine.

A target is ``met`` or not on the figure of this run alone; whether the run was on a quiet
enough machine for that to settle the target is the reader's call, with both levels in sight.
A figure the result does not hold is an error: the table names the keys ``run_latency_bench``
writes, and a renamed key must not turn a target silently into a pass.
"""

from __future__ import annotations

from typing import Any, NamedTuple


class Target(NamedTuple):
    """A figure of ``latency.json`` (dotted path) and the largest value that meets it."""

    path: str
    at_most: float
    unit: str


TARGETS = (
    Target("detection_to_commit_ms.zenoh.median", 5.0, "ms"),
    Target("detection_to_commit_ms.zenoh.p99", 15.0, "ms"),
    Target("hop_ms.bus_over_bare.2kB", 2.0, "x bare"),
    Target("hop_ms.bus_over_bare.240kB", 2.0, "x bare"),
    Target("stage_ms.geometry.median", 2.5, "ms"),
    Target("fusion_ms.tick_2000.median", 10.0, "ms"),
    Target("fusion_ms.tick_2000.p99", 20.0, "ms"),
)
"""Issue 15's targets (the ablation's 30 minutes is ``bench ablation``'s, not this run's)."""

QUIET_HOP = "hop_ms.bare.2kB.median"
PROTOCOL_QUIET_MS = 0.25
ISSUE_QUIET_MS = 0.04


def figure(result: dict[str, Any], path: str) -> float:
    """The number at dotted ``path`` of ``result``; ``KeyError`` naming the path if absent."""
    node: Any = result
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(f"latency result has no {path!r}")
        node = node[part]
    if isinstance(node, bool) or not isinstance(node, int | float):
        raise KeyError(f"latency result's {path!r} is not a number: {node!r}")
    return float(node)


def verdict(result: dict[str, Any]) -> dict[str, Any]:
    """``{"machine": {...}, "figures": {path: {value, at_most, unit, met}}, "met": [...],
    "not_met": [...]}`` for a ``run_latency_bench`` result."""
    bare = figure(result, QUIET_HOP)
    figures = {}
    for t in TARGETS:
        value = figure(result, t.path)
        figures[t.path] = {"value": value, "at_most": t.at_most, "unit": t.unit,
                           "met": value <= t.at_most}  # fmt: skip
    return {
        "machine": {
            "bare_hop_2kB_ms": bare,
            "protocol_ms": PROTOCOL_QUIET_MS,
            "issue_quiet_ms": ISSUE_QUIET_MS,
            "within_protocol": bare <= PROTOCOL_QUIET_MS,
        },
        "figures": figures,
        "met": [p for p, f in figures.items() if f["met"]],
        "not_met": [p for p, f in figures.items() if not f["met"]],
    }
