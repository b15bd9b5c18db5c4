"""What the closed loop keeps of a trial for its failure chain, and how it builds the chain.

``TrialLog`` records, as the trial runs: the camera's yaw at every frame and the VLM answers
(for the ``stale`` label), the scans and poses of the obstacle decay window (for the no-path
replay, ``navpatch.sim.chain_map``), keep-out entries (one per object the footprint starts to
touch) and every contact with the patch state of the touched object at that moment. ``chain``
then assembles the failure chain of a failed trial (``navpatch.sim.failure_chain``); it runs
once per failed trial, after the loop.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from .chain_map import SPARE_S, ScanLog, no_path_chain
from .failure_chain import VlmContext, contact_state
from .metrics import GroundTruthObject, TrialRecord


def object_name(hit_id: str) -> str | None:
    """The layout object's name in a contact id ("object/<name>/<k>" hard, "<name>/<k>"
    keep-out); None for a wall or a room obstacle."""
    parts = str(hit_id).split("/")
    if parts[0] in ("wall", "obstacle"):
        return None
    return parts[1] if parts[0] == "object" and len(parts) > 2 else parts[0]


class TrialLog:
    """See the module docstring; ``objects`` are the layout's objects as ground truth."""

    def __init__(self, objects: Sequence[GroundTruthObject], names: Sequence[str], decay_s: float):
        self.objects = list(objects)
        self.index = {n: i for i, n in enumerate(names)}
        self.frames: list[tuple[float, float]] = []  # (stamp, true camera yaw)
        self.scans = ScanLog(decay_s + SPARE_S)
        self.contacts: list[dict[str, Any]] = []
        self.intrusions: list[dict[str, Any]] = []
        self._inside: set[str] = set()  # objects whose keep-out zone the footprint touches

    def vlm(self, answers: Sequence[tuple[float, float]]) -> VlmContext:
        return VlmContext(tuple(answers), tuple(self.frames))

    def _contact(self, kind: str, t: float, hit_id: str, patch_set, events, answers) -> dict:
        name = object_name(hit_id)
        out: dict[str, Any] = {"type": kind, "t": round(t, 3), "object": str(hit_id)}
        if name is None or name not in self.index:
            return out | {"index": None, "state": "structure"}
        obj = self.objects[self.index[name]]
        active = [] if patch_set is None else patch_set.patches
        state = contact_state(obj, active, list(events), self.objects, self.vlm(answers))
        return out | {"index": obj.index, "category": obj.category} | state

    def contact(self, t: float, hit: dict[str, Any], patch_set, events, answers) -> None:
        """Record this step's contacts (called every step): every hard hit, and the keep-out
        zones newly entered (an object whose zone the footprint did not touch a step before)."""
        if not (hit["hard_hits"] or hit["keepout_hits"] or self._inside):
            return
        for h in hit["hard_hits"]:
            self.contacts.append(self._contact("collision", t, h, patch_set, events, answers))
        now = {object_name(k) or str(k): str(k) for k in hit["keepout_hits"]}
        for name in sorted(set(now) - self._inside):
            entry = self._contact("intrusion", t, now[name], patch_set, events, answers)
            self.contacts.append(entry)
            self.intrusions.append({"t": entry["t"], "object": name, "state": entry["state"]})
        self._inside = set(now)

    def chain(
        self,
        record: TrialRecord,
        *,
        fusion,
        costmap,
        patch_sets,
        start_xy,
        goal_xy,
        must_pass: Sequence[str],
        answers,
    ) -> dict[str, Any] | None:
        """The failure chain of ``record`` (None for a success)."""
        if record.success:
            return None
        t0 = time.perf_counter()
        out: dict[str, Any] = {"kind": record.failure_kind, "failure": record.failure}
        out["contacts"] = list(self.contacts)
        out["no_path"] = None
        if record.no_path and not record.reached_goal and costmap is not None:
            used = [ps for ps in patch_sets if ps.stamp <= costmap.stamp + 1e-6]
            patches = used[-1].patches if used else []
            gates = [self.objects[self.index[n]] for n in must_pass if n in self.index]
            out["no_path"] = no_path_chain(
                fusion,
                self.scans,
                costmap,
                patches,
                start_xy,
                goal_xy,
                self.objects,
                gates,
                self.vlm(answers),
            )
        out["ms"] = round((time.perf_counter() - t0) * 1e3, 1)
        return out
