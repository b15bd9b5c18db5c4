"""``navpatch-plus`` (ours, beyond the paper): NavPatch with four mechanisms against its own failure
modes, each switchable in ``PatchConfig.plus`` so its share can be measured.

* **view trust** (``view_trust``): a phrase the VLM chose for one image goes stale when the
  camera turns or moves away from that image before the next answer, and then fires on unrelated
  regions (the paper's failure mode). A frame whose ``ObservationSet.view_change`` exceeds
  ``view_heading_rad`` or ``view_distance_m`` weighs its detections by ``stale_weight``. The VLM
  side (asking again early when the view changed) is ``vlm.view_trigger``.
* **distance weighting** (``distance_weight``): far objects are small in the image and give more
  false detections; an observation's weight is multiplied by ``min(1, mask_px /
  full_weight_mask_px)`` and ``min(1, full_weight_range_m / range)``, each floored at
  ``min_distance_factor``.
* **route-critical evidence** (``route_critical``): a region that closes a passage (``passage``)
  needs ``critical_evidence_factor`` x E_min of agreeing evidence to be committed or to replace a
  patch, and such a patch lives ``critical_lifetime_s`` after its last update instead of 20 s.
  Needs the static map (the node passes it); without one nothing is critical.
* **conflicts** (``conflicts``): an ADD/EXTEND patch and a REMOVE patch that keep landing on the
  same cells (a "traffic cone" phrase firing on the curtain) are resolved by their evidence over
  ``conflict_window_s``: the side with ``conflict_margin`` x the other's evidence wins and the
  other is revoked; otherwise both stay and fusion's ADD/EXTEND-over-REMOVE rule applies.
  Static-map cells stay untouchable in fusion as before.

Everything else is NavPatch's: the quality filter, the q weight, the evidence window, hold and
replace. The conflict evidence is in memory only (a restarted service rebuilds it in 5 s).
"""

from __future__ import annotations

import math
from collections import deque

from navpatch.shared.messages import InstanceObservation, ObservationSet
from navpatch.shared.schemas import Action

from .config import PatchConfig
from .evidence import Sample
from .passage import StaticBlocked, closes_passage
from .strategies import Intake, IntakeKind, NavPatch
from .track import Track


class NavPatchPlus(NavPatch):
    name = "navpatch-plus"

    def __init__(self, config: PatchConfig, static: StaticBlocked | None = None):
        super().__init__(config)
        self.plus = config.plus
        self.static = static
        self._strict = config.model_copy(
            update={"commit_evidence": config.commit_evidence * self.plus.critical_evidence_factor}
        )
        self._frame: ObservationSet | None = None
        self._critical: dict[int, bool] = {}
        self._history: dict[int, deque[tuple[float, float]]] = {}

    # intake ----------------------------------------------------------------------------------

    def begin_frame(self, obs_set: ObservationSet) -> None:
        self._frame = obs_set

    def intake(self, obs: InstanceObservation) -> Intake:
        intake = super().intake(obs)
        if intake.kind is not IntakeKind.ACCEPTED:
            return intake
        factor = self.view_factor() * self.distance_factor(obs)
        return Intake(intake.kind, intake.region, intake.weight * factor)

    def view_factor(self) -> float:
        """``stale_weight`` when this frame's view left the VLM image's view, else 1."""
        change = None if self._frame is None else self._frame.view_change
        if not self.plus.view_trust or change is None:
            return 1.0
        stale = (
            change.heading_rad > self.plus.view_heading_rad
            or change.distance_m > self.plus.view_distance_m
        )
        return self.plus.stale_weight if stale else 1.0

    def distance_factor(self, obs: InstanceObservation) -> float:
        """The mask-size and range factors (module doc); 1 when switched off."""
        p = self.plus
        if not p.distance_weight:
            return 1.0
        mask_px = max((m.n_tot_px for m in obs.modalities), default=0)
        size = max(p.min_distance_factor, min(1.0, mask_px / p.full_weight_mask_px))
        rng = 1.0
        if self._frame is not None and obs.anchor_xy is not None:
            d = math.dist(obs.anchor_xy, self._frame.robot_xy)
            if d > p.full_weight_range_m:
                rng = max(p.min_distance_factor, p.full_weight_range_m / d)
        return size * rng

    # maintenance -----------------------------------------------------------------------------

    def advance(self, track: Track, sample: Sample):
        history = self._history.setdefault(track.instance_id, deque())
        history.append((sample.stamp, sample.q))
        self._critical[track.instance_id] = self.is_critical(sample)
        return super().advance(track, sample)

    def confirm_numbers(self, track: Track) -> PatchConfig:
        """2 x E_min for a track whose newest sample closes a passage."""
        return self._strict if self._critical.get(track.instance_id, False) else self.config

    def is_critical(self, sample: Sample) -> bool:
        if not self.plus.route_critical or self.static is None:
            return False
        return closes_passage(
            sample.region, self.static, self.plus.robot_radius_m, self.plus.passage_margin_m
        )

    def lifetime_s(self, track: Track) -> float:
        if self.plus.route_critical and self._critical.get(track.instance_id, False):
            return self.plus.critical_lifetime_s
        return self.config.lifetime_s

    def settle(self, tracks: dict[int, Track], stamp: float) -> list[tuple[int, str]]:
        """The committed instances to revoke after this frame: the losers of conflicts."""
        for iid in [i for i in self._history if i not in tracks]:
            del self._history[iid], self._critical[iid]
        if not self.plus.conflicts:
            return []
        committed = [t for t in tracks.values() if t.patch is not None]
        removes = [t for t in committed if t.patch.action is Action.REMOVE]
        blocks = [t for t in committed if t.patch.action is not Action.REMOVE]
        losers: dict[int, str] = {}
        for a in blocks:
            for b in removes:
                if a.instance_id in losers or b.instance_id in losers:
                    continue
                ra, rb = a.patch.region, b.patch.region
                shared = len(ra.intersection(rb))
                if shared < self.plus.conflict_overlap * min(len(ra), len(rb)):
                    continue
                ea, eb = self.evidence(a.instance_id, stamp), self.evidence(b.instance_id, stamp)
                if eb >= self.plus.conflict_margin * ea:
                    losers[a.instance_id] = "conflict_lost_to_remove"
                elif ea >= self.plus.conflict_margin * eb:
                    losers[b.instance_id] = "conflict_lost_to_block"
        return sorted(losers.items())

    def evidence(self, instance_id: int, stamp: float) -> float:
        """The instance's summed sample weights over the last ``conflict_window_s``."""
        history = self._history.get(instance_id, deque())
        while history and history[0][0] < stamp - self.plus.conflict_window_s:
            history.popleft()
        return float(sum(q for _, q in history))
