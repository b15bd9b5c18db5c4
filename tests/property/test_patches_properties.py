"""Invariants of the patch core under random observation sequences (hypothesis).

Stamps are multiples of 0.01 s, so "at least lifetime_s after the last valid update" is never
decided by floating-point noise.
"""

from __future__ import annotations

import numpy as np
from hypothesis import event, given, settings
from hypothesis import strategies as st

from navpatch.services.patches.config import STRATEGY_NAMES, PatchConfig
from navpatch.services.patches.core import PatchCore
from navpatch.shared.grid import Region
from navpatch.shared.messages import (
    InstanceObservation,
    ModalityObservation,
    ObservationSet,
    RegionMsg,
)
from navpatch.shared.schemas import Action, Modality, PatchEventKind

RES = 0.05
QUALITY_FILTERED = {"quality-only", "navpatch"}


def box(i0: int, j0: int, w: int = 6, h: int = 6) -> Region:
    ii, jj = np.meshgrid(np.arange(i0, i0 + w), np.arange(j0, j0 + h), indexing="ij")
    return Region.from_cells(np.stack([ii.ravel(), jj.ravel()], axis=1), RES)


def obs(
    region: Region,
    q: float,
    admitted: bool,
    category: str = "cone",
    action: Action = Action.ADD,
    truncated: bool = False,
) -> InstanceObservation:
    msg = RegionMsg.from_region(region)
    border = ModalityObservation(
        modality=Modality.DEPTH,
        n_tot_px=50,
        n_int_px=40,
        n_cand=16,
        n_clu=16,
        q_bnd=0.8,
        q_pts=1.0,
        q_clu=1.0,
        q=q,
        passed=admitted,
    )
    return InstanceObservation(
        detection_index=0,
        category=category,
        phrase=category,
        action=action,
        score=0.9,
        modalities=[border] if truncated else [],
        admitted=admitted,
        region=msg if admitted else None,
        candidate_region=msg,
        weight=q if admitted else 0.0,
    )


def frame(stamp: float, observations: list[InstanceObservation]) -> ObservationSet:
    return ObservationSet(
        stamp=stamp, frame_id="map", image_seq=0, robot_xy=(0.0, 0.0), observations=observations
    )


# one object seen with jitter: a 6 x 6 block shifted by up to 2 cells always holds the cells
# (2..3, 2..3), which every sample and every patch share, so every observation overlaps the
# one live instance and routes to it.
single_step = st.tuples(
    st.one_of(st.integers(1, 60), st.integers(60, 2500)),  # stamp increment, centiseconds
    st.sampled_from(["accepted", "rejected", "none", "tick"]),
    st.integers(-2, 2),
    st.integers(-2, 2),
    st.floats(0.4, 1.0),
)


@settings(deadline=None, max_examples=100)
@given(st.sampled_from(STRATEGY_NAMES), st.lists(single_step, min_size=1, max_size=40))
def test_patch_lives_exactly_lifetime_after_last_valid_update(strategy, steps):
    core = PatchCore(PatchConfig(strategy=strategy))
    lifetime = core.config.lifetime_s
    filtered = strategy in QUALITY_FILTERED
    t_cs, last_valid, before = 0, None, {}
    for dt, kind, di, dj, q in steps:
        t_cs += dt
        stamp = t_cs / 100
        if kind == "tick":
            core.tick(stamp)
        else:
            observations = [] if kind == "none" else [obs(box(di, dj), q, kind == "accepted")]
            core.update(frame(stamp, observations))
            valid = kind == "accepted" or (kind == "rejected" and not filtered)
            if valid:
                last_valid = stamp
        patches = core.active_patches()
        assert len(patches) <= 1
        if last_valid is None or stamp >= last_valid + lifetime - 1e-6:
            assert patches == []
        for p in patches:
            assert p.updated_at == last_valid
            assert p.expires_at == last_valid + lifetime
            assert stamp < p.expires_at
            if kind == "rejected" and filtered:  # a quality-rejected observation never refreshes
                assert before.get(p.instance_id) == p.expires_at
        before = {p.instance_id: p.expires_at for p in patches}
        event("a patch was active" if patches else "no patch")


multi_obs = st.tuples(
    st.sampled_from(["cone", "cable"]),
    st.integers(0, 40),
    st.integers(0, 6),
    st.floats(0.3, 1.0),
    st.booleans(),
)
multi_step = st.tuples(st.integers(1, 300), st.lists(multi_obs, max_size=4))


@settings(deadline=None, max_examples=100)
@given(st.sampled_from(STRATEGY_NAMES), st.lists(multi_step, min_size=1, max_size=30))
def test_instance_ids_are_stable_and_pur_counters_consistent(strategy, steps):
    core = PatchCore(PatchConfig(strategy=strategy))
    t_cs, seen = 0, 0
    live: dict[int, tuple[str, int]] = {}  # instance id -> (category, revision)
    revoked: set[int] = set()
    for dt, observations in steps:
        t_cs += dt
        os_ = [obs(box(i, j, 5, 4), q, adm, cat) for cat, i, j, q, adm in observations]
        seen += len(os_)
        events, patch_set = core.update(frame(t_cs / 100, os_))
        for e in events:
            p = e.patch
            if e.kind is PatchEventKind.COMMIT:
                assert p.instance_id not in live and p.instance_id not in revoked
                assert p.revision == 0
                live[p.instance_id] = (p.category, 0)
            elif e.kind is PatchEventKind.REPLACE:
                category, revision = live[p.instance_id]  # same id as its COMMIT
                assert (p.category, p.revision) == (category, revision + 1)
                live[p.instance_id] = (category, p.revision)
            else:
                assert live.pop(p.instance_id)[1] == p.revision
                revoked.add(p.instance_id)
        assert {p.instance_id for p in patch_set.patches} == set(live)
        c = core.counters
        assert c.observations_changed <= c.observations_routed
        assert c.observations_changed == c.commits + c.replaces
        rejected = c.quality_rejected_associated + c.quality_rejected_unmatched
        assert c.observations_routed + c.observations_ignored + rejected == seen


# one object seen with jitter and varying size: a block of 3..8 cells a side shifted by up to
# 2 cells always holds the cell (2, 2), so every observation overlaps the live instance.
sized_step = st.tuples(
    st.integers(20, 60),  # stamp increment, centiseconds
    st.integers(-2, 0),
    st.integers(-2, 0),
    st.integers(5, 8),
    st.integers(5, 8),
    st.floats(0.4, 1.0),
    st.booleans(),  # truncated
)


def _replacements(strategy: str, action: Action, steps, all_truncated: bool):
    """(previous patch, new patch) regions of every REPLACE of one random sequence."""
    core = PatchCore(PatchConfig(strategy=strategy))
    t_cs, out = 0, []
    for dt, i, j, w, h, q, trunc in steps:
        t_cs += dt
        before = {p.instance_id: p.region.to_region() for p in core.active_patches()}
        o = obs(box(i, j, w, h), q, True, action=action, truncated=all_truncated or trunc)
        events, _ = core.update(frame(t_cs / 100, [o]))
        for e in events:
            if e.kind is PatchEventKind.REPLACE:
                out.append((before[e.patch.instance_id], e.patch.region.to_region()))
    return out


@settings(deadline=None, max_examples=60)
@given(st.sampled_from(["temporal-only", "navpatch"]), st.lists(sized_step, max_size=40))
def test_truncated_views_never_shrink_a_patch(strategy, steps):
    replaced = _replacements(strategy, Action.ADD, steps, all_truncated=True)
    for old, new in replaced:
        assert old.intersection(new).same_cells(old) and len(new) > len(old)
    event("grown" if replaced else "never replaced")


@settings(deadline=None, max_examples=60)
@given(st.sampled_from(["temporal-only", "navpatch"]), st.lists(sized_step, max_size=40))
def test_remove_patch_keeps_its_cells_or_moves_away(strategy, steps):
    for old, new in _replacements(strategy, Action.REMOVE, steps, all_truncated=False):
        kept = old.intersection(new).same_cells(old)
        assert (kept and len(new) > len(old)) or old.intersection(new).is_empty
        event("grown" if kept else "moved")
