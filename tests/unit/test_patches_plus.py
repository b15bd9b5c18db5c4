"""navpatch-plus through ``PatchCore`` on scripted observation sequences, beside navpatch.

Every expected stamp is worked by hand from the defaults: window 1.5 s, spacing 0.20 s,
E_min 1.0; plus: stale weight 0.34 beyond 0.6 rad or 1.5 m, full weight from 600 mask px and
within 3 m (floors 0.25), critical evidence 2 x E_min and lifetime 10 s, conflicts over 5 s with
a 1.5 x margin. Frames come every 0.2 s; ``R`` is a 0.5 m block of 0.05 m cells.
"""

from __future__ import annotations

import numpy as np
import pytest

from navpatch.services.patches.config import PatchConfig
from navpatch.services.patches.core import PatchCore
from navpatch.services.patches.passage import StaticBlocked, closes_passage
from navpatch.shared.grid import GridSpec, Region
from navpatch.shared.messages import (
    InstanceObservation,
    ModalityObservation,
    ObservationSet,
    RegionMsg,
    ViewChange,
)
from navpatch.shared.schemas import Action, PatchEventKind

RES = 0.05
COMMIT, REVOKE = PatchEventKind.COMMIT, PatchEventKind.REVOKE


def box(i0: int, j0: int, w: int = 10, h: int = 10) -> Region:
    ii, jj = np.meshgrid(np.arange(i0, i0 + w), np.arange(j0, j0 + h), indexing="ij")
    return Region.from_cells(np.stack([ii.ravel(), jj.ravel()], axis=1), RES)


R = box(20, 20)  # centre (1.25, 1.25)


def obs(region=R, q=0.6, mask_px=2000, category="cone", action=Action.ADD):
    centre = tuple(float(v) for v in region.centroid)
    modality = ModalityObservation(
        modality="depth", n_tot_px=mask_px, n_int_px=mask_px, n_cand=50, n_clu=50,
        q_bnd=1.0, q_pts=1.0, q_clu=1.0, q=q, passed=True, region=RegionMsg.from_region(region),
    )  # fmt: skip
    return InstanceObservation(
        detection_index=0, category=category, phrase=category, action=action, score=0.9,
        modalities=[modality], admitted=True, region=RegionMsg.from_region(region),
        candidate_region=RegionMsg.from_region(region), weight=q, anchor_xy=centre,
    )  # fmt: skip


def frame(stamp, *observations, robot=(0.0, 0.0), turned=0.0):
    change = ViewChange(heading_rad=turned, distance_m=0.0)
    return ObservationSet(
        stamp=stamp, frame_id="map", image_seq=0, robot_xy=robot,
        observations=list(observations), view_change=change,
    )  # fmt: skip


def commit_stamps(core, frames):
    stamps = []
    for f in frames:
        events, _ = core.update(f)
        stamps += [round(e.stamp, 3) for e in events if e.kind is COMMIT]
    return stamps


def core(strategy="navpatch-plus", static=None, **plus):
    return PatchCore(PatchConfig(strategy=strategy, plus=plus), static)


def test_a_stale_phrase_after_a_turn_needs_three_times_the_evidence():
    turned = [frame(0.2 * k, obs(), turned=1.0) for k in range(8)]
    assert commit_stamps(core("navpatch"), turned) == [0.2]  # 0.6 + 0.6 >= 1
    # plus: 0.6 * 0.34 = 0.204 a frame; the fifth frame (0.8 s) brings E to 1.02
    assert commit_stamps(core(), turned) == [0.8]
    facing = [frame(0.2 * k, obs(), turned=0.5) for k in range(8)]  # within 0.6 rad
    assert commit_stamps(core(), facing) == [0.2]
    assert commit_stamps(core(view_trust=False), turned) == [0.2]


def test_far_specks_never_commit_while_near_objects_do():
    # 150 px at 6 m: 0.25 (size floor) * 0.5 (3 m / 6 m) = 0.125; q 0.8 -> 0.1 a frame, and a
    # 1.5 s window holds at most 8 samples 0.2 s apart: E <= 0.8 < 1, never a commit
    far = box(120, 0)  # centre (6.25, 0.25): 6.25 m from the robot
    specks = [frame(0.2 * k, obs(far, q=0.8, mask_px=150)) for k in range(15)]
    assert commit_stamps(core("navpatch"), specks) == [0.2]
    assert commit_stamps(core(), specks) == []
    assert commit_stamps(core(distance_weight=False), specks) == [0.2]
    # 300 px within 3 m: 0.5 * 1 -> 0.4 a frame at q 0.8: E 1.2 at the third frame (0.4 s)
    near = [frame(0.2 * k, obs(q=0.8, mask_px=300)) for k in range(5)]
    assert commit_stamps(core(), near) == [0.4]


def test_a_cone_phrase_on_the_curtain_loses_to_the_curtains_remove():
    curtain = box(20, 20, w=20, h=4)
    remove = obs(curtain, q=0.8, category="curtain", action=Action.REMOVE)
    cone = obs(box(22, 20, w=8, h=4), q=0.8, category="traffic cone", action=Action.EXTEND)
    frames = [frame(0.2 * k, remove) for k in range(10)]  # 10 REMOVE samples: E 8 in 5 s
    frames += [frame(2.0 + 0.2 * k, remove, cone) for k in range(2)]  # cone: 1.6 by 2.2 s
    events = []
    plus, paper = core(), core("navpatch")
    for f in frames:
        events += plus.update(f)[0]
        paper.update(f)
    revoked = [(e.patch.category, e.reason) for e in events if e.kind is REVOKE]
    assert revoked == [("traffic cone", "conflict_lost_to_remove")]
    assert {p.category for p in plus.active_patches()} == {"curtain"}
    assert {p.category for p in paper.active_patches()} == {"curtain", "traffic cone"}
    assert core(conflicts=False).update(frames[0])  # switchable (checked below too)
    off = core(conflicts=False)
    for f in frames:
        off.update(f)
    assert {p.category for p in off.active_patches()} == {"curtain", "traffic cone"}


def corridor() -> StaticBlocked:
    """A 4 m x 3 m room split by a wall at x = 2 m with a 0.8 m doorway at y 1.1 to 1.9 m."""
    grid = GridSpec("map", RES, 0.0, 0.0, width=80, height=60)
    blocked = np.zeros(grid.shape, dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    blocked[:, 39:41] = True
    blocked[22:38, 39:41] = False  # the doorway: rows 22..37 are y 1.10..1.90 m
    return StaticBlocked(grid, blocked)


def test_passage_test_on_a_doorway():
    static = corridor()
    across = box(36, 22, w=8, h=16)  # fills the doorway
    assert closes_passage(across, static, 0.25, 1.0)
    open_floor = box(16, 26, w=6, h=6)  # 0.3 m object in the middle of the left room
    assert not closes_passage(open_floor, static, 0.25, 1.0)
    by_wall = box(2, 2, w=6, h=6)  # in a corner
    assert not closes_passage(by_wall, static, 0.25, 1.0)


def test_a_patch_that_closes_the_doorway_needs_twice_the_evidence_and_lives_10_s():
    static = corridor()
    door = box(36, 22, w=8, h=16)
    frames = [frame(0.2 * k, obs(door), robot=(1.0, 1.5)) for k in range(6)]
    assert commit_stamps(core("navpatch"), frames) == [0.2]
    plus = core(static=static)
    assert commit_stamps(plus, frames) == [0.6]  # 4 x 0.6 = 2.4 >= 2 (3 x 0.6 = 1.8 is not)
    (patch,) = plus.active_patches()
    assert patch.expires_at == pytest.approx(1.0 + 10.0)  # last update at 1.0 s
    assert commit_stamps(core(static=static, route_critical=False), frames) == [0.2]
    aside = [frame(0.2 * k, obs(box(16, 26, w=6, h=6)), robot=(1.0, 1.5)) for k in range(3)]
    assert commit_stamps(core(static=static), aside) == [0.2]
