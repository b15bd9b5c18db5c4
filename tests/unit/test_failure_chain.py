"""The failure chain's rules by hand: patch labels, an object's patch state at a contact, and
the blocking-patch search on a small hand-made grid."""

from types import SimpleNamespace

import numpy as np
import pytest

from navpatch.shared.grid import GridSpec
from navpatch.shared.messages import Costmap
from navpatch.shared.schemas import Action, PatchEventKind
from navpatch.sim.failure_chain import (
    VlmContext,
    contact_state,
    describe,
    find_blocking,
    label_patch,
    summarise,
)
from navpatch.sim.metrics import GroundTruthObject
from navpatch.sim.planner import GlobalPlanner
from navpatch.sim.trial_log import object_name


def square(cx, cy, half=0.2):
    return np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * half + (cx, cy)


# footprints: cone x 1.8..2.2, curtain x 4.8..5.2, cable x 7.8..8.2 (all y -0.2..0.2)
CONE = GroundTruthObject(0, "traffic cone", Action.EXTEND, square(2.0, 0.0))
CURTAIN = GroundTruthObject(1, "curtain", Action.REMOVE, square(5.0, 0.0))
CABLE = GroundTruthObject(2, "floor cable", Action.ADD, square(8.0, 0.0))
OBJECTS = [CONE, CURTAIN, CABLE]
# answers: triggered at 0 s (in force 1.8 s) and 5 s (in force 6.8 s); camera yaw per frame
VLM = VlmContext(
    answers=((0.0, 1.8), (5.0, 6.8)), frames=((0.0, 0.0), (5.0, 0.0), (6.0, 0.3), (10.0, 0.8))
)


def patch(iid, category, action, x, y=0.0, committed_at=3.0):
    return SimpleNamespace(
        instance_id=iid,
        category=category,
        action=Action(action),
        anchor_xy=(x, y),
        committed_at=committed_at,
    )


def event(kind, p, stamp, reason=""):
    return SimpleNamespace(kind=PatchEventKind(kind), patch=p, stamp=stamp, reason=reason)


@pytest.mark.parametrize(
    ("p", "label"),
    [
        (patch(1, "traffic cone", "EXTEND", 2.3), "true"),  # 0.1 m from the cone, same action
        (patch(2, "foam board", "ADD", 5.0), "confusion"),  # inside the curtain, another action
        (patch(3, "curtain", "ADD", 2.1), "confusion"),  # on the cone: other category and action
        (patch(4, "traffic cone", "EXTEND", 2.9), "mislocalised"),  # 0.7 m off its own category
        (patch(5, "floor cable", "ADD", 9.1), "mislocalised"),  # 0.9 m: within 1.0 m
        # committed at 10 s: the answer in force came from the 5 s image (yaw 0), the camera
        # has turned to 0.8 rad since: 0.8 > 0.5, stale
        (patch(6, "box", "ADD", 12.0, committed_at=10.0), "stale"),
        # committed at 6 s: the 0 s answer is still in force (the next from 6.8 s), yaw 0.3
        (patch(7, "box", "ADD", 12.0, committed_at=6.0), "background"),
        (patch(8, "box", "ADD", 12.0, committed_at=1.0), "background"),  # before any answer
        # a true patch is true even when committed while stale
        (patch(9, "floor cable", "ADD", 8.1, committed_at=10.0), "true"),
    ],
)
def test_patch_labels(p, label):
    assert label_patch(p, OBJECTS, VLM) == label


def test_labels_read_dict_patches_too():
    d = {"instance_id": 1, "category": "x", "action": "ADD", "anchor_xy": [8.0, 0.3]}
    assert label_patch(d | {"committed_at": 3.0}, OBJECTS, VLM) == "true"  # 0.1 m off the edge


def test_contact_state_of_the_touched_object():
    true = patch(4, "traffic cone", "EXTEND", 2.1)
    off = patch(5, "traffic cone", "EXTEND", 2.9)  # 0.7 m beyond the cone's edge
    assert contact_state(CONE, [true, off], [], OBJECTS, VLM)["state"] == "active"
    mis = contact_state(CONE, [off], [], OBJECTS, VLM)
    assert mis["state"] == "mislocalised" and mis["distance_m"] == pytest.approx(0.7)
    assert mis["patch"]["label"] == "mislocalised" and mis["patch"]["instance_id"] == 5
    # committed at 3 s, lapsed at 23 s (the patch service revokes at the end of a lifetime)
    events = [event("COMMIT", true, 3.0), event("REVOKE", true, 23.0, "lifetime_expired")]
    lapsed = contact_state(CONE, [], events, OBJECTS, VLM)
    assert lapsed["state"] == "revoked" and lapsed["revoked_at"] == 23.0
    assert lapsed["reason"] == "lifetime_expired" and lapsed["patch"]["label"] == "true"
    assert contact_state(CONE, [], [], OBJECTS, VLM) == {"state": "never_committed"}
    # a patch of another category next to the cone does not count for it
    other = patch(6, "floor cable", "EXTEND", 2.5)
    assert contact_state(CONE, [other], [], OBJECTS, VLM)["state"] == "never_committed"


def test_contact_ids_name_their_object():
    assert object_name("object/cable/0") == "cable"
    assert object_name("cone_a/0") == "cone_a"
    assert object_name("wall/north") is None and object_name("obstacle/pillar") is None


# blocking search ---------------------------------------------------------------------------

RES = 0.05
# patches as (row0, row1, col0, col1) of LETHAL cells on a 5 x 5 m map with a wall across rows
# 48..51 (y 2.40..2.60 m): gap 1 at cols 20..40 (x 1.0..2.0 m), gap 2 at cols 60..80
GAP1, GAP2, ASIDE = (46, 54, 18, 42), (46, 54, 58, 82), (10, 20, 10, 20)


def has_path_on(gaps, patches):
    data = np.zeros((100, 100), np.uint8)
    data[48:52, :] = 254
    for c0, c1 in gaps:
        data[48:52, c0:c1] = 0
    planner = GlobalPlanner()
    grid = GridSpec("map", RES, 0.0, 0.0, 100, 100)

    def has_path(left_out):
        d = data.copy()
        for i, (r0, r1, c0, c1) in enumerate(patches):
            if i not in left_out:
                d[r0:r1, c0:c1] = 254
        cm = Costmap(stamp=0.0, frame_id="map", seq=0, grid=grid, data=d)
        return planner.plan(cm, (2.5, 1.0), (2.5, 4.0)) is not None

    return has_path


def test_one_patch_closing_the_only_gap_is_blocking():
    found = find_blocking(has_path_on([(20, 40)], [GAP1, ASIDE]), [0, 1])
    assert (found["cause"], found["blocking"], found["plans"]) == ("patch", [0], 3)


def test_each_patch_closing_one_of_two_gaps_is_blocking():
    found = find_blocking(has_path_on([(20, 40), (60, 80)], [GAP1, GAP2, ASIDE]), [0, 1, 2])
    assert (found["cause"], found["blocking"]) == ("patch", [0, 1])


def test_two_patches_on_the_same_gap_are_a_blocking_set():
    # either alone still closes gap 1; only both removed open it: 1 + 2 + 1 plans
    found = find_blocking(has_path_on([(20, 40)], [GAP1, GAP1]), [0, 1])
    assert (found["cause"], found["blocking"], found["plans"]) == ("patch_set", [0, 1], 4)


def test_a_closed_wall_is_the_geometric_map_and_an_open_one_has_a_path():
    assert find_blocking(has_path_on([], [GAP1, ASIDE]), [0, 1])["cause"] == "geometric"
    assert find_blocking(has_path_on([], []), [])["cause"] == "geometric"
    assert find_blocking(has_path_on([(20, 40)], [ASIDE]), [0])["cause"] == "path_exists"


def test_summary_counts_kinds_causes_and_labels():
    p = {"instance_id": 1, "label": "confusion", "category": "x", "action": "ADD"}
    chains = [
        {"kind": "no_path", "no_path": {"cause": "patch", "blocking": [p, p | {"label": "true"}]}},
        {"kind": "intrusion", "contacts": [{"state": "revoked", "patch": p | {"label": "true"}}]},
        {"kind": "collision", "contacts": [{"state": "never_committed"}]},
        None,  # a crashed trial's
    ]
    s = summarise(chains)
    assert s["failed"] == 3
    assert s["kinds"] == {"collision": 1, "no_path": 1, "intrusion": 1, "other": 0}
    assert s["no_path_causes"] == {"patch": 1}
    assert s["contact_states"] == {"never_committed": 1, "revoked": 1}
    assert (s["blocking_labels"]["confusion"], s["blocking_labels"]["true"]) == (1, 1)
    assert s["involved_labels"]["true"] == 1 and sum(s["involved_labels"].values()) == 1
    lines = describe(chains[0] | {"contacts": []})
    assert lines[:2] == ["failure: no_path", "no path: patch"]


def test_no_path_chain_replays_fusion_and_finds_the_blocking_patch(tmp_path):
    # the static map: the 5 x 5 m wall with gap 1 (x 1.0..2.0 m); an ADD patch over the gap
    # (cells x 0.9..2.1, y 2.3..2.7 m) closes it; no scans, so the replay is the static map
    # plus the patch, cell for cell the costmap fusion would publish
    from navpatch.services.fusion.config import FusionConfig
    from navpatch.services.fusion.static_map import write_map
    from navpatch.shared.grid import Region
    from navpatch.shared.messages import Patch, RegionMsg
    from navpatch.sim.chain_map import ScanLog, ShadowFusion, no_path_chain

    static = np.zeros((100, 100), np.uint8)
    static[48:52, :] = 254
    static[48:52, 20:40] = 0
    grid = GridSpec("map", RES, 0.0, 0.0, 100, 100)
    config = FusionConfig(map_yaml=str(write_map(tmp_path / "m.yaml", grid, static)))
    ix, iy = np.meshgrid(np.arange(18, 42), np.arange(46, 54))
    region = Region.from_cells(np.stack([ix.ravel(), iy.ravel()], axis=1), RES)
    times = {"committed_at": 3.0, "updated_at": 3.0, "expires_at": 23.0}
    blocker = Patch(
        instance_id=7,
        category="foam board",
        action=Action.ADD,
        region=RegionMsg.from_region(region),
        anchor_xy=(1.5, 2.5),
        **times,
    )
    log = ScanLog(6.0)
    final = ShadowFusion(config, log, 10.0).compose([blocker])
    assert (final.data[48:52, 20:40] == 254).all()  # the gap is closed
    chain = no_path_chain(config, log, final, [blocker], (2.5, 1.0), (2.5, 4.0), OBJECTS, [], VLM)
    assert chain["replay_exact"] and chain["cause"] == "patch" and chain["candidates"] == 1
    assert [p["instance_id"] for p in chain["blocking"]] == [7]
    assert chain["blocking"][0]["label"] == "background"  # nothing annotated near (1.5, 2.5)
    # with fusion's patches off (geometric-only) nothing can block: the map itself is the cause
    off = config.model_copy(update={"apply_patches": False})
    plain = ShadowFusion(off, log, 10.0).compose([])
    chain = no_path_chain(off, log, plain, [blocker], (2.5, 1.0), (2.5, 4.0), OBJECTS, [], VLM)
    assert chain["cause"] == "path_exists" and chain["patches_applied"] is False
