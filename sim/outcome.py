"""What a trial records of its run: the ground truth, the patch events, and how it ended.

``TrialRecord`` is the plain record a trial hands to the metrics (``navpatch.sim.metrics``) and
back through the worker pool; ``GroundTruthObject`` and ``EventView`` are what the metrics read
of the world and of a patch event.

SPEC's collision rule, split two ways (the paper says only "without collision"):

* a hard collision (the footprint touches a hard obstacle or an ADD object) ends the trial;
* a keep-out intrusion (the footprint enters the ground-truth keep-out zone of an EXTEND
  object) is recorded (time, object) and the trial goes on (ours), so that SR strict (every
  contact fails) and SR physical (only solid contact fails) come from the same run. One
  intrusion is one entry: the footprint touching a zone it did not touch at the step before.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from navpatch.shared.schemas import Action, PatchEventKind

FAILURE_KINDS = ("collision", "no_path", "intrusion", "other")
"""A failed trial's kind, the first that applies in this order (ours): a hard collision; the
trial ended (give-up or timeout) with no path; a keep-out intrusion; anything else (a timeout
while a path existed, the curtain avoided)."""


@dataclass(frozen=True)
class GroundTruthObject:
    """One annotated object of a run: its action, its footprint (N, 2) in the map frame, and
    whether it was inside the camera's field of view for at least one frame of that run."""

    index: int
    category: str
    action: Action
    footprint: np.ndarray
    visible: bool = True

    def __post_init__(self) -> None:
        poly = np.asarray(self.footprint, dtype=np.float64).reshape(-1, 2)
        if poly.shape[0] == 0 or not np.isfinite(poly).all():
            raise ValueError(f"object {self.index}: footprint needs finite (N, 2) vertices")
        object.__setattr__(self, "footprint", poly)
        object.__setattr__(self, "action", Action(self.action))


@dataclass(frozen=True)
class EventView:
    """What the metrics read of a patch event, from a ``PatchEvent`` or its plain dict form."""

    kind: PatchEventKind
    action: Action
    instance_id: int
    anchor_xy: tuple[float, float]
    stamp: float

    @classmethod
    def of(cls, event: Any) -> EventView:
        if isinstance(event, EventView):
            return event
        if isinstance(event, Mapping):
            d = event
        else:  # a PatchEvent message
            p = event.patch
            d = {"kind": event.kind, "stamp": event.stamp, "action": p.action}
            d |= {"instance_id": p.instance_id, "anchor_xy": p.anchor_xy}
        x, y = d["anchor_xy"]
        return cls(
            kind=PatchEventKind(d["kind"]),
            action=Action(d["action"]),
            instance_id=int(d["instance_id"]),
            anchor_xy=(float(x), float(y)),
            stamp=float(d.get("stamp", 0.0)),
        )


@dataclass(frozen=True)
class TrialRecord:
    """What the trial runner records of one closed-loop run.

    ``collided``/``collision_with``: a hard collision (it ended the run). ``intrusions``: one
    plain dict per keep-out entry, at least ``t`` (s) and ``object`` (the zone's id).
    ``no_path``: the run ended (give-up or timeout) while the planner had no path.
    ``ended_by``: "goal", "collision", "give_up", "timeout" or "interrupted" (Ctrl-C: neither a
    timeout nor a success; "" when not recorded).
    ``chain``: the failure chain of a failed run (``navpatch.sim.failure_chain``), plain data.
    ``curtain_ok`` is None when the layout's route holds no curtain to pass; ``objects`` may carry
    the run's ground truth (with its per-run visibility) so a list of records is self-contained.
    ``stage_ms`` maps a stage name to that run's per-call durations in milliseconds.
    ``vlm_requests`` / ``vlm_early_requests``: images sent to the VLM (those the view change
    brought early), over ``sensor_time_s`` of sensor time (0: not recorded).
    """

    layout: str
    config: str
    seed: int
    reached_goal: bool
    collided: bool = False
    collision_with: str | None = None
    curtain_ok: bool | None = None
    timed_out: bool = False
    events: Sequence[Any] = ()
    observations_routed: int = 0
    observations_changed: int = 0
    stage_ms: Mapping[str, Sequence[float]] = field(default_factory=dict)
    objects: Sequence[GroundTruthObject] = ()
    intrusions: Sequence[Mapping[str, Any]] = ()
    no_path: bool = False
    ended_by: str = ""
    chain: Mapping[str, Any] | None = None
    vlm_requests: int = 0
    vlm_early_requests: int = 0
    sensor_time_s: float = 0.0

    @property
    def vlm_calls_per_min(self) -> float | None:
        """VLM requests per minute of sensor time (None when the time was not recorded)."""
        return 60.0 * self.vlm_requests / self.sensor_time_s if self.sensor_time_s > 0 else None

    def _failure(self, strict: bool) -> str | None:
        if self.collided:
            return f"collision: {self.collision_with}" if self.collision_with else "collision"
        if strict and self.intrusions:
            names = sorted({str(i["object"]) for i in self.intrusions})
            return f"keep-out intrusion: {', '.join(names)} ({len(self.intrusions)} entries)"
        if self.timed_out:
            return "timeout (no path)" if self.no_path else "timeout"
        if not self.reached_goal:
            return "interrupted" if self.ended_by == "interrupted" else "goal not reached"
        if self.curtain_ok is False:
            return "curtain avoided"
        return None

    @property
    def failure(self) -> str | None:
        """Why the run is not a success by SR strict (SPEC: every contact fails, keep-out zones
        included), first reason in this order: hard collision, keep-out intrusion, timeout, goal
        not reached, curtain avoided; None when it is a success."""
        return self._failure(strict=True)

    @property
    def failure_physical(self) -> str | None:
        """The same without the keep-out rule (SR physical: only solid contact fails)."""
        return self._failure(strict=False)

    @property
    def success(self) -> bool:
        return self.failure is None

    @property
    def success_physical(self) -> bool:
        return self.failure_physical is None

    @property
    def failure_kind(self) -> str | None:
        """One of ``FAILURE_KINDS`` for a run that fails SR strict, None for a success."""
        if self.success:
            return None
        if self.collided:
            return "collision"
        if self.no_path and not self.reached_goal:
            return "no_path"
        return "intrusion" if self.intrusions else "other"
