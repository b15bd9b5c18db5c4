"""The codec round-trips every message schema (hypothesis builds the messages)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from pydantic import BaseModel

from navpatch.shared.codec import decode, encode
from navpatch.shared.grid import GridSpec, Region
from navpatch.shared.messages import (
    MESSAGE_TYPES,
    Costmap,
    DepthImage,
    Detection,
    Detections,
    Heartbeat,
    InstanceObservation,
    LidarScan,
    Mask,
    ModalityObservation,
    ObservationSet,
    OccupancyGrid,
    Patch,
    PatchEvent,
    PatchSet,
    Pose,
    Proposal,
    ProposalSet,
    RegionMsg,
    RgbImage,
)
from navpatch.shared.schemas import Intrinsics, Transform
from navpatch.shared.sim_messages import SimTruth, TruthObject, TruthShape

stamps = st.floats(0, 1e6, allow_nan=False)
unit = st.floats(0, 1, allow_nan=False)
coord = st.floats(-1e3, 1e3, allow_nan=False)
names = st.text("abcdefghij ", min_size=1, max_size=12)


@st.composite
def transforms(draw):
    q = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
    if np.linalg.norm(q) < 0.1:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    return Transform(
        translation=tuple(draw(st.tuples(coord, coord, coord))),
        rotation=tuple(q / np.linalg.norm(q)),
    )


@st.composite
def intrinsics(draw, w, h):
    return Intrinsics(
        fx=draw(st.floats(1, 1e3)),
        fy=draw(st.floats(1, 1e3)),
        cx=draw(coord),
        cy=draw(coord),
        width=w,
        height=h,
    )


@st.composite
def regions(draw):
    cells = draw(
        hnp.arrays(
            np.int32, st.tuples(st.integers(0, 30), st.just(2)), elements=st.integers(-200, 200)
        )
    )
    return RegionMsg.from_region(Region.from_cells(cells, 0.05))


@st.composite
def proposals(draw):
    action = draw(st.sampled_from(["ADD", "REMOVE", "EXTEND"]))
    extra = {}
    if action == "EXTEND":
        extra = {
            "mode": draw(st.sampled_from(["AROUND", "ACROSS", "BEHIND"])),
            "extent": draw(st.sampled_from(["small", "medium", "large"])),
        }
    return Proposal(
        category=draw(names), phrase=draw(names), action=action, confidence=draw(unit), **extra
    )


@st.composite
def patches(draw):
    return Patch(
        instance_id=draw(st.integers(0, 10**6)),
        category=draw(names),
        action=draw(st.sampled_from(["ADD", "REMOVE"])),
        region=draw(regions()),
        anchor_xy=(draw(coord), draw(coord)),
        committed_at=draw(stamps),
        updated_at=draw(stamps),
        expires_at=draw(stamps),
    )


@st.composite
def truth_shapes(draw):
    if draw(st.booleans()):
        return TruthShape(center_m=(draw(coord), draw(coord)), radius_m=draw(st.floats(0.01, 10)))
    n = draw(st.integers(3, 8))
    return TruthShape(polygon_m=draw(hnp.arrays(np.float64, (n, 2), elements=coord)))


@st.composite
def truth_objects(draw):
    return TruthObject(
        name=draw(names),
        category=draw(names),
        action=draw(st.none() | st.sampled_from(["ADD", "REMOVE", "EXTEND"])),
        footprint=draw(truth_shapes()),
        keepout=draw(st.lists(truth_shapes(), max_size=2)),
    )


@st.composite
def messages(draw):
    kind = draw(st.sampled_from(sorted(MESSAGE_TYPES)))
    stamp, frame = draw(stamps), draw(names)
    w, h = draw(st.integers(1, 12)), draw(st.integers(1, 9))
    base = {"stamp": stamp, "frame_id": frame}
    if kind == RgbImage.SCHEMA:
        img = draw(hnp.arrays(np.uint8, (h, w, 3)))
        return RgbImage(
            **base,
            seq=draw(st.integers(0, 10**9)),
            intrinsics=draw(intrinsics(w, h)),
            extrinsic=draw(transforms()),
            image=img,
        )
    if kind == DepthImage.SCHEMA:
        d = draw(hnp.arrays(np.float32, (h, w), elements=st.floats(0, 10, width=32)))
        return DepthImage(
            **base, intrinsics=draw(intrinsics(w, h)), extrinsic=draw(transforms()), depth_m=d
        )
    if kind == LidarScan.SCHEMA:
        pts = draw(
            hnp.arrays(
                np.float32,
                st.tuples(st.integers(0, 50), st.just(3)),
                elements=st.floats(-100, 100, width=32),
            )
        )
        return LidarScan(**base, extrinsic=draw(transforms()), points=pts)
    if kind == Pose.SCHEMA:
        return Pose(**base, pose=draw(transforms()))
    if kind == ProposalSet.SCHEMA:
        props = {p.category: p for p in draw(st.lists(proposals(), max_size=5))}
        return ProposalSet(
            **base,
            seq=draw(st.integers(0, 99)),
            valid_from=draw(stamps),
            proposals=list(props.values()),
        )
    if kind == Detections.SCHEMA:
        dets = [
            Detection(
                box=(0, 0, w, h),
                mask=Mask.from_array(draw(hnp.arrays(bool, (h, w)))),
                phrase=p.phrase,
                category=p.category,
                action=p.action,
                mode=p.mode,
                extent=p.extent,
                score=draw(unit),
            )
            for p in draw(st.lists(proposals(), max_size=3))
        ]
        return Detections(
            **base,
            image_seq=0,
            image_width=w,
            image_height=h,
            intrinsics=draw(intrinsics(w, h)),
            camera_extrinsic=draw(transforms()),
            proposal_seq=-1,
            detections=dets,
        )
    if kind == ObservationSet.SCHEMA:
        mods = [
            ModalityObservation(
                modality="lidar",
                n_tot_px=3,
                n_int_px=2,
                n_cand=5,
                n_clu=4,
                q_bnd=0.5,
                q_pts=0.3,
                q_clu=0.8,
                q=0.12,
                passed=False,
                region=draw(st.none() | regions()),
            )
        ]
        obs = [
            InstanceObservation(
                detection_index=0,
                category="c",
                phrase="c",
                action="ADD",
                score=draw(unit),
                modalities=mods,
                admitted=draw(st.booleans()),
                region=draw(st.none() | regions()),
                weight=draw(unit),
            )
        ]
        return ObservationSet(
            **base,
            image_seq=1,
            robot_xy=(draw(coord), draw(coord)),
            observations=draw(st.sampled_from([[], obs])),
        )
    if kind == PatchEvent.SCHEMA:
        return PatchEvent(
            **base,
            kind=draw(st.sampled_from(["COMMIT", "REPLACE", "REVOKE"])),
            patch=draw(patches()),
        )
    if kind == PatchSet.SCHEMA:
        return PatchSet(
            **base, seq=3, strategy="navpatch", patches=draw(st.lists(patches(), max_size=3))
        )
    grid = GridSpec(frame, 0.05, draw(coord), draw(coord), w, h)
    if kind == Costmap.SCHEMA:
        return Costmap(**base, seq=1, grid=grid, data=draw(hnp.arrays(np.uint8, (h, w))))
    if kind == OccupancyGrid.SCHEMA:
        return OccupancyGrid(**base, seq=1, grid=grid, data=draw(hnp.arrays(np.int8, (h, w))))
    if kind == SimTruth.SCHEMA:
        return SimTruth(
            **base, layout=draw(names), objects=draw(st.lists(truth_objects(), max_size=3))
        )
    assert kind == Heartbeat.SCHEMA
    return Heartbeat(
        **base,
        service="geometry",
        uptime_s=draw(stamps),
        counters=draw(st.dictionaries(names, st.integers(0, 10**12), max_size=4)),
    )


def same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, BaseModel):
        return type(a) is type(b) and all(
            same(getattr(a, f), getattr(b, f)) for f in type(a).model_fields
        )
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


@settings(max_examples=300, deadline=None)
@given(messages())
def test_every_message_round_trips(msg):
    assert same(decode(encode(msg), type(msg)), msg)
