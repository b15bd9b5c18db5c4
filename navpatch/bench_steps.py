"""``detection_to_commit_steps_ms``: where detection to commit goes across the three processes.

A traced peer-mode run of ``bench latency`` (``shared.trace`` on in both services) gives, per
committing frame, the bench's put of the ``Detections`` (``t0``), the first ``COMMIT`` event the
bench received for the frame, and each service's records of the frame's messages, matched by
their stamp (every frame of the benchmark has a stamp of its own). The steps telescope, so per
frame they add up exactly to ``total``, the first commit's detection-to-commit time:

* ``to_geometry``: the bench's put to geometry's Zenoh callback (transport, wake-up);
* ``geometry_handover``: the callback to the handler's start (the hand-over into the event loop);
* ``geometry_decode``: the handler's decoding and validation of the ``Detections``;
* ``geometry_compute``: the rest of the handler up to its ``ObservationSet``'s put (sync,
  ``observe``, building the message);
* ``to_patches``: that put (encoding first) to the patch service's callback;
* ``patches_handover``: the callback to the handler's start;
* ``patches_decode``: the handler's decoding and validation of the ``ObservationSet``;
* ``patches_compute``: the rest of the handler up to the frame's first ``COMMIT`` put (the
  update, which builds the events and the patch set);
* ``to_bench``: that put (encoding first) to the bench's receipt of the event (its own hand-over
  and decode included).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from itertools import pairwise
from pathlib import Path
from typing import Any

from navpatch.bench_fusion import stats_ms

STEPS = ("to_geometry", "geometry_handover", "geometry_decode", "geometry_compute", "to_patches",
         "patches_handover", "patches_decode", "patches_compute", "to_bench")  # fmt: skip


def fresh_trace_dir(directory: Path) -> Path:
    """``directory`` with no ``trace-*.json`` left from an earlier run into the same ``--out``:
    the benchmark's stamps repeat from run to run, so a stale record would match a frame."""
    for path in Path(directory).glob("trace-*.json"):
        path.unlink()
    return Path(directory)


def load_traces(directory: Path) -> list[list]:
    """Every record of every ``trace-*.json`` in ``directory`` (one per traced process)."""
    out: list[list] = []
    for path in sorted(Path(directory).glob("trace-*.json")):
        out += json.loads(path.read_text())["records"]
    return out


def frame_steps(
    frames: Iterable[tuple[float, float, float]], records: list[list], keys: dict[str, str]
) -> dict[str, list[float]]:
    """Per step, the seconds of each frame that has every record (``STEPS`` and ``total``).

    ``frames``: (stamp, t0, first commit received) per committing frame; ``keys``: the
    ``detections``, ``observations`` and ``patch_events`` key expressions of the run."""
    handled: dict[tuple[str, float], list] = {}
    first_put: dict[tuple[str, float], float] = {}
    for r in records:
        if r[0] == "handle":
            handled.setdefault((r[1], r[2]), r)
        elif r[0] == "put" and (r[1] != keys["patch_events"] or r[5] == "COMMIT"):
            k = (r[1], r[2])
            first_put[k] = min(first_put.get(k, r[3]), r[3])
    out: dict[str, list[float]] = {s: [] for s in (*STEPS, "total")}
    for stamp, t0, committed in frames:
        geo = handled.get((keys["detections"], stamp))
        pat = handled.get((keys["observations"], stamp))
        obs_put = first_put.get((keys["observations"], stamp))
        commit_put = first_put.get((keys["patch_events"], stamp))
        if geo is None or pat is None or obs_put is None or commit_put is None:
            continue
        times = (t0, *geo[3:6], obs_put, *pat[3:6], commit_put, committed)
        for name, (a, b) in zip(STEPS, pairwise(times), strict=True):
            out[name].append(b - a)
        out["total"].append(committed - t0)
    return out


def steps_ms(
    frames: list[tuple[float, float, float]], records: list[list], keys: dict[str, str]
) -> dict[str, Any]:
    """``{step: {median, p99, n}}`` in ms, and the frames that had every record."""
    steps = frame_steps(frames, records, keys)
    if not steps["total"]:
        raise RuntimeError(f"traced run: none of {len(frames)} committing frames was traced")
    result: dict[str, Any] = {k: stats_ms([s * 1e3 for s in v]) for k, v in steps.items()}
    result["frames"] = {"committing": len(frames), "traced": len(steps["total"])}
    return result
