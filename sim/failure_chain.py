"""The failure chain of a failed trial: what caused it, in terms of patches and objects.

Rules (all ours; the paper reports its failure modes in prose only):

* No path (the trial ended by give-up or timeout while the planner had none): plan from the
  robot to the goal on the final costmap; then, for each active ADD or EXTEND patch, on that
  costmap composed without it (``find_blocking``). A patch whose removal alone opens a path is
  *blocking*. When none does alone, all ADD and EXTEND patches are removed together: if that
  opens a path they are a *blocking set*; if not, the cause is the *geometric* map itself (for
  a curtain route: whether a REMOVE patch was active on the must-pass object is recorded).
* Contact (a hard collision, or a keep-out intrusion): the object touched and its patch state
  at that moment (``contact_state``): ``active`` (an active patch matches it), ``mislocalised``
  (an active patch of its category lies within ``NEAR_M`` of it but does not match),
  ``revoked`` (a patch matched it earlier and was revoked, with when and why: the patch
  service revokes only at the end of a lifetime, so this is a lapse), or ``never_committed``.
* Every blocking or involved patch gets one label (``label_patch``), the first that applies:
  ``true`` (same action as a ground-truth object, anchor within 0.25 m of its footprint),
  ``confusion`` (anchor within 0.25 m of an annotated object of another category or action),
  ``mislocalised`` (an object of its own category within 1.0 m of the anchor, not matching),
  ``stale`` (its COMMIT came while the camera yaw had turned more than 0.5 rad from the yaw at
  the image of the VLM answer in force then: the detection phrase had gone stale), else
  ``background``.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from navpatch.shared.schemas import Action, PatchEventKind

from .metrics import MATCH_TOLERANCE_M, GroundTruthObject, point_polygon_distance
from .robot import wrap_angle

NEAR_M = 1.0
"""m; an object of the patch's own category this close to its anchor makes it mislocalised."""
STALE_YAW_RAD = 0.5
"""rad the camera yaw may have turned since the VLM answer's image before a commit is stale."""
LABELS = ("true", "confusion", "mislocalised", "stale", "background")
BLOCKING = (Action.ADD, Action.EXTEND)


@dataclass(frozen=True)
class VlmContext:
    """What a trial knows of its VLM answers: (image stamp, valid_from) of every answer in order
    of arrival, and the camera's yaw at each frame stamp (``frames``: (stamp, yaw), sorted)."""

    answers: Sequence[tuple[float, float]] = ()
    frames: Sequence[tuple[float, float]] = ()

    def yaw_at(self, t: float) -> float | None:
        """The yaw of the newest frame at or before ``t`` (None before the first)."""
        i = bisect.bisect_right([s for s, _ in self.frames], t + 1e-9) - 1
        return self.frames[i][1] if i >= 0 else None

    def answer_at(self, t: float) -> tuple[float, float] | None:
        """The answer in force at ``t``: the newest whose valid_from is at or before ``t``."""
        live = [a for a in self.answers if a[1] <= t + 1e-9]
        return max(live, key=lambda a: a[1]) if live else None

    def yaw_turn(self, t: float) -> float | None:
        """|yaw at t - yaw at the image of the answer in force at t| (rad), None if unknown."""
        answer = self.answer_at(t)
        if answer is None:
            return None
        now, then = self.yaw_at(t), self.yaw_at(answer[0])
        return None if now is None or then is None else abs(wrap_angle(now - then))


def _patch_fields(patch: Any) -> tuple[Action, str, tuple[float, float], float]:
    """(action, category, anchor, committed_at) of a ``Patch`` message or its dict form."""
    get = patch.get if isinstance(patch, dict) else lambda k: getattr(patch, k)
    x, y = get("anchor_xy")
    return Action(get("action")), str(get("category")), (float(x), float(y)), get("committed_at")


def label_patch(patch: Any, objects: Sequence[GroundTruthObject], vlm: VlmContext) -> str:
    """One of ``LABELS`` for a patch (a ``Patch`` message or a dict with its fields)."""
    action, category, anchor, committed_at = _patch_fields(patch)
    dist = [(point_polygon_distance(anchor, o.footprint), o) for o in objects]
    if any(d <= MATCH_TOLERANCE_M and o.action is action for d, o in dist):
        return "true"
    if any(d <= MATCH_TOLERANCE_M for d, o in dist):
        return "confusion"
    if any(d <= NEAR_M and o.category.lower() == category.lower() for d, o in dist):
        return "mislocalised"
    turn = vlm.yaw_turn(float(committed_at))
    return "stale" if turn is not None and turn > STALE_YAW_RAD else "background"


def patch_summary(patch: Any, objects, vlm: VlmContext) -> dict[str, Any]:
    """A patch as the chain reports it: id, category, action, anchor, commit time, label."""
    action, category, anchor, committed_at = _patch_fields(patch)
    iid = patch["instance_id"] if isinstance(patch, dict) else patch.instance_id
    return {
        "instance_id": int(iid),
        "category": category,
        "action": action.value,
        "anchor_xy": [round(anchor[0], 3), round(anchor[1], 3)],
        "committed_at": float(committed_at),
        "label": label_patch(patch, objects, vlm),
    }


def _matches(patch: Any, obj: GroundTruthObject) -> bool:
    action, _, anchor, _ = _patch_fields(patch)
    return action is obj.action and point_polygon_distance(anchor, obj.footprint) <= (
        MATCH_TOLERANCE_M
    )


def contact_state(
    obj: GroundTruthObject,
    active: Sequence[Any],
    events: Sequence[Any],
    objects: Sequence[GroundTruthObject],
    vlm: VlmContext,
) -> dict[str, Any]:
    """The patch state of ``obj`` at a contact: ``active`` are the patches in force then (the
    controller's patch set), ``events`` every ``PatchEvent`` up to then."""
    hit = next((p for p in active if _matches(p, obj)), None)
    if hit is not None:
        return {"state": "active", "patch": patch_summary(hit, objects, vlm)}
    near = [
        (point_polygon_distance(_patch_fields(p)[2], obj.footprint), p)
        for p in active
        if _patch_fields(p)[1].lower() == obj.category.lower()
    ]
    near = [(d, p) for d, p in near if d <= NEAR_M]
    if near:
        d, p = min(near, key=lambda dp: dp[0])
        out = {"state": "mislocalised", "distance_m": round(d, 3)}
        return out | {"patch": patch_summary(p, objects, vlm)}
    matched = [e for e in events if e.kind is not PatchEventKind.REVOKE and _matches(e.patch, obj)]
    if matched:
        last = matched[-1]
        iid = last.patch.instance_id
        revoke = next(
            (e for e in events if e.kind is PatchEventKind.REVOKE and e.patch.instance_id == iid),
            None,
        )
        out = {"state": "revoked", "patch": patch_summary(last.patch, objects, vlm)}
        if revoke is not None:
            out |= {"revoked_at": float(revoke.stamp), "reason": revoke.reason}
        else:  # still active but moved off the object (its newest version is not in ``near``)
            out["state"] = "mislocalised"
        return out
    return {"state": "never_committed"}


def find_blocking(
    has_path: Callable[[Sequence[int]], bool], candidates: Sequence[int]
) -> dict[str, Any]:
    """Which candidate patches block the path. ``has_path(left_out)`` plans on the costmap
    composed without the patches ``left_out`` (indices); ``candidates`` are the ADD/EXTEND ones.

    Returns ``cause``: "path_exists" (the full map has a path), "patch" (``blocking``: each
    candidate whose removal alone opens a path), "patch_set" (only all of them together do) or
    "geometric" (not even that), with ``plans``, the number of plans it took.
    """
    plans = 1
    if has_path(()):
        return {"cause": "path_exists", "blocking": [], "plans": plans}
    blocking = []
    for i in candidates:
        plans += 1
        if has_path((i,)):
            blocking.append(i)
    if blocking:
        return {"cause": "patch", "blocking": blocking, "plans": plans}
    if len(candidates) > 1:
        plans += 1
        if has_path(tuple(candidates)):
            return {"cause": "patch_set", "blocking": list(candidates), "plans": plans}
    return {"cause": "geometric", "blocking": [], "plans": plans}


def summarise(chains: Sequence[dict[str, Any] | None]) -> dict[str, Any]:
    """Counts over failed trials' chains: failure kinds, no-path causes, contact states, and the
    labels of blocking and involved patches (a patch counted once per chain it appears in)."""
    kinds = dict.fromkeys(("collision", "no_path", "intrusion", "other"), 0)
    causes: dict[str, int] = {}
    states: dict[str, int] = {}
    blocking = dict.fromkeys(LABELS, 0)
    involved = dict.fromkeys(LABELS, 0)
    for chain in chains:
        if not chain:
            continue
        kinds[chain["kind"]] = kinds.get(chain["kind"], 0) + 1
        np_ = chain.get("no_path")
        if np_:
            causes[np_["cause"]] = causes.get(np_["cause"], 0) + 1
            for p in np_.get("blocking", []):
                blocking[p["label"]] += 1
        for c in chain.get("contacts", []):
            states[c["state"]] = states.get(c["state"], 0) + 1
            if "patch" in c:
                involved[c["patch"]["label"]] += 1
    return {
        "failed": sum(kinds.values()),
        "kinds": kinds,
        "no_path_causes": dict(sorted(causes.items())),
        "contact_states": dict(sorted(states.items())),
        "blocking_labels": blocking,
        "involved_labels": involved,
    }


def describe(chain: dict[str, Any] | None) -> list[str]:
    """Short lines for a picture's legend (``map.png``)."""
    if not chain:
        return []
    lines = [f"failure: {chain['kind']}"]
    np_ = chain.get("no_path")
    if np_:
        lines.append(f"no path: {np_['cause']}")
        lines += [
            f"  blocking #{p['instance_id']} {p['category']} {p['action']} ({p['label']})"
            for p in np_.get("blocking", [])[:4]
        ]
        for m in np_.get("must_pass", []):
            lines.append(f"  {m['object']}: REMOVE active {m['remove_active']}")
    for c in chain.get("contacts", [])[:3]:
        head = f"{c['type']} {c['object']} at {c['t']:.1f} s: {c['state']}"
        if "revoked_at" in c:
            head += f" ({c['revoked_at']:.1f} s)"
        lines.append(head if "patch" not in c else f"{head}, {c['patch']['label']}")
    return lines
