"""The paper's closed-loop metrics and runtime medians, as pure functions: SR (strict and
physical), FCR (per event and per patch), MCR, PUR.

SPEC "Evaluation" fixes what each rate counts; this module decides the rest (our choices, each a
parameter where it could reasonably go another way):

* Matching: a patch matches a ground-truth object when their actions agree and the patch's
  anchor lies within ``tol`` (0.25 m) of the object's footprint polygon (0 inside it). Category
  is not compared: the paper's matching is by action and position only.
* One to one, over time: committed patch events (each COMMIT and each REPLACE) are judged one by
  one in stamp order, each on its own geometry. An instance that holds a correct patch binds its
  object; while bound (until that instance is revoked or its patch moves elsewhere) no *other*
  instance may match the same object, so a duplicate patch of an already covered object is a
  false commit. An instance's own REPLACE may keep its object. ``one_to_one=False`` drops the
  binding and judges every event against every object of its action.
* FCR per event = false committed events / committed events. A REPLACE that drifted off its
  object is a false commit even when the instance's COMMIT was correct.
* FCR per patch = false patches / patches. A patch is one instance's correction from its COMMIT
  to its REVOKE (a new COMMIT of the same instance, after a REVOKE or not, starts a new patch; a
  REPLACE of an instance without a COMMIT in the record starts one too); it is false when none
  of its committed versions (judged one by one as above, with the same binding) matched.
* MCR: a visible object is covered when any committed event matched it at any time of the run;
  objects never inside the camera's field of view are left out of numerator and denominator.
* PUR = observations_changed / observations_routed, the patch service's own counters.
* SR strict (SPEC): the goal reached, no hard collision, no keep-out intrusion, no timeout, and
  the curtain passed through where the layout's route has one (``curtain_ok`` False means the
  robot went around it). SR physical: the same without the intrusion condition. Intrusions are
  also counted on their own: entries into keep-out zones, and trials with at least one.
* Pooling: rates are ratios of counts summed over runs, never means of per-run rates. A rate
  whose denominator is zero is ``None`` (undefined), not 0.
* Runtime: per stage, the median of a run's samples, then the median of those run medians.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from navpatch.shared.schemas import PatchEventKind

from .outcome import (  # noqa: F401 - re-exported: the metrics' public names live here too
    FAILURE_KINDS,
    EventView,
    GroundTruthObject,
    TrialRecord,
)

MATCH_TOLERANCE_M = 0.25
COMMITTED_KINDS = (PatchEventKind.COMMIT, PatchEventKind.REPLACE)


@dataclass(frozen=True)
class Counts:
    """The pooled counts behind every rate; ``+`` pools two of them."""

    trials: int = 0
    success: int = 0
    success_physical: int = 0
    intrusions: int = 0  # keep-out entries
    intruded: int = 0  # trials with at least one keep-out entry
    committed: int = 0
    false_commits: int = 0
    patches: int = 0
    false_patches: int = 0
    visible: int = 0
    missed: int = 0
    routed: int = 0
    changed: int = 0

    def __add__(self, other: Counts) -> Counts:
        return Counts(*(getattr(self, f.name) + getattr(other, f.name) for f in fields(self)))

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Rates:
    """SR, FCR, MCR, PUR as fractions in [0, 1] (None when the denominator is zero); ``sr`` is
    SR strict and ``fcr`` FCR per event, beside ``sr_physical`` and ``fcr_patch``."""

    sr: float | None
    fcr: float | None
    mcr: float | None
    pur: float | None
    counts: Counts
    sr_physical: float | None = None
    fcr_patch: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "sr": self.sr,
            "sr_physical": self.sr_physical,
            "fcr": self.fcr,
            "fcr_patch": self.fcr_patch,
            "mcr": self.mcr,
            "pur": self.pur,
            "trials": self.counts.trials,
            "counts": self.counts.as_dict(),
        }


def point_polygon_distance(point: Sequence[float], polygon: np.ndarray) -> float:
    """Distance from a point to a polygon's area: 0 inside or on it, else to the nearest edge.

    One vertex is a point and two a segment; three or more close into a polygon (even-odd rule).
    """
    p = np.asarray(point, dtype=np.float64).reshape(2)
    a = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    b = np.roll(a, -1, axis=0)
    if len(a) >= 3:
        crosses = (a[:, 1] > p[1]) != (b[:, 1] > p[1])
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = a[:, 0] + (p[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        if np.count_nonzero(crosses & (p[0] < x_at)) % 2 == 1:
            return 0.0
    ab = b - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    t = np.divide(np.einsum("ij,ij->i", p - a, ab), len2, out=np.zeros(len(a)), where=len2 > 0)
    nearest = a + np.clip(t, 0.0, 1.0)[:, None] * ab
    return float(np.sqrt(((nearest - p) ** 2).sum(axis=1)).min())


def match_event(
    event: Any,
    objects: Sequence[GroundTruthObject],
    tol: float = MATCH_TOLERANCE_M,
    exclude: Iterable[int] = (),
) -> int | None:
    """``index`` of the nearest object of the event's action within ``tol`` of its anchor (ties:
    lowest index), skipping the indices in ``exclude``; None when no object qualifies."""
    ev = EventView.of(event)
    skip = set(exclude)
    best: tuple[float, int] | None = None
    for obj in objects:
        if obj.action is not ev.action or obj.index in skip:
            continue
        d = point_polygon_distance(ev.anchor_xy, obj.footprint)
        if d <= tol and (best is None or (d, obj.index) < best):
            best = (d, obj.index)
    return None if best is None else best[1]


def trial_counts(
    record: TrialRecord,
    objects: Sequence[GroundTruthObject] | None = None,
    tol: float = MATCH_TOLERANCE_M,
    one_to_one: bool = True,
) -> Counts:
    """One run's counts (see the module docstring for the matching rules over time).

    ``objects`` defaults to ``record.objects``.
    """
    objs = list(record.objects if objects is None else objects)
    events = sorted((EventView.of(e) for e in record.events), key=lambda e: e.stamp)
    holder: dict[int, int] = {}  # object index -> instance holding a correct patch of it
    bound: dict[int, int] = {}  # instance id -> object index
    covered: set[int] = set()
    committed = false_commits = 0
    patch_of: dict[int, int] = {}  # instance id -> its current patch's number
    n_patches, true_patches = 0, set()
    for ev in events:
        # release the instance's own object first: a REPLACE may keep it, a REVOKE frees it
        if ev.instance_id in bound:
            holder.pop(bound.pop(ev.instance_id), None)
        if ev.kind not in COMMITTED_KINDS:
            patch_of.pop(ev.instance_id, None)  # a REVOKE ends the patch
            continue
        if ev.kind is PatchEventKind.COMMIT or ev.instance_id not in patch_of:
            patch_of[ev.instance_id], n_patches = n_patches, n_patches + 1
        committed += 1
        idx = match_event(ev, objs, tol, exclude=holder if one_to_one else ())
        if idx is None:
            false_commits += 1
            continue
        covered.add(idx)
        true_patches.add(patch_of[ev.instance_id])
        holder[idx], bound[ev.instance_id] = ev.instance_id, idx
    visible = [o.index for o in objs if o.visible]
    return Counts(
        trials=1,
        success=int(record.success),
        success_physical=int(record.success_physical),
        intrusions=len(record.intrusions),
        intruded=int(bool(record.intrusions)),
        committed=committed,
        false_commits=false_commits,
        patches=n_patches,
        false_patches=n_patches - len(true_patches),
        visible=len(visible),
        missed=sum(1 for i in visible if i not in covered),
        routed=int(record.observations_routed),
        changed=int(record.observations_changed),
    )


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def pool(counts: Iterable[Counts]) -> Rates:
    """Pooled rates: each a ratio of counts summed over the runs (SPEC: not a mean of rates)."""
    total = sum(counts, Counts())
    return Rates(
        sr=_ratio(total.success, total.trials),
        fcr=_ratio(total.false_commits, total.committed),
        mcr=_ratio(total.missed, total.visible),
        pur=_ratio(total.changed, total.routed),
        counts=total,
        sr_physical=_ratio(total.success_physical, total.trials),
        fcr_patch=_ratio(total.false_patches, total.patches),
    )


def run_medians(stage_ms: Mapping[str, Sequence[float]]) -> dict[str, float]:
    """Median per stage within one run; stages without samples are left out."""
    return {s: float(np.median(v)) for s, v in stage_ms.items() if len(v)}


def runtime_medians(
    runs: Iterable[TrialRecord | Mapping[str, Sequence[float]]],
) -> dict[str, float]:
    """Per stage, the median across runs of each run's median (runs lacking the stage skipped)."""
    per_stage: dict[str, list[float]] = {}
    for run in runs:
        stage_ms = run.stage_ms if isinstance(run, TrialRecord) else run
        for stage, med in run_medians(stage_ms).items():
            per_stage.setdefault(stage, []).append(med)
    return {s: float(np.median(v)) for s, v in sorted(per_stage.items())}
