"""Synchronisation to the detection stamp: interpolation, tolerances, readiness, expiry, order."""

import itertools
import math
from collections import Counter

import numpy as np
import pytest

from navpatch.services.geometry.config import GeometryConfig
from navpatch.services.geometry.sync import FrameSync, StampedBuffer
from navpatch.shared.messages import (
    DepthImage,
    Detection,
    Detections,
    LidarScan,
    Mask,
    Pose,
)
from navpatch.shared.schemas import Action, Intrinsics, Transform
from navpatch.shared.timeline import interpolate_pose, slerp

K = Intrinsics(fx=10.0, fy=10.0, cx=2.0, cy=2.0, width=4, height=4)


def pose(t, x=0.0, y=0.0, yaw=0.0):
    return Pose(stamp=t, frame_id="map", pose=Transform.from_xy_yaw(x, y, yaw))


def lidar(t):
    return LidarScan(stamp=t, frame_id="lidar", extrinsic=Transform(), points=np.zeros((1, 3)))


def depth(t):
    return DepthImage(
        stamp=t, frame_id="cam", intrinsics=K, extrinsic=Transform(), depth_m=np.ones((4, 4))
    )


def dets(t, n=1, seq=0):
    d = Detection(
        box=(0, 0, 1, 1),
        mask=Mask.from_array(np.ones((4, 4), bool)),
        phrase="box",
        category="box",
        action=Action.ADD,
        score=0.9,
    )
    return Detections(
        stamp=t,
        frame_id="cam",
        image_seq=seq,
        image_width=4,
        image_height=4,
        intrinsics=K,
        camera_extrinsic=Transform(),
        proposal_seq=0,
        detections=[d] * n,
    )


def push(sync: FrameSync, msg, discarded: Counter[str] | None = None):
    """Push any message to its stream, then return the frames that became due (frames dropped
    on the way counted in ``discarded``)."""
    pushers = {
        Pose: sync.push_pose,
        LidarScan: sync.push_lidar,
        DepthImage: sync.push_depth,
        Detections: sync.push_detections,
    }
    assert pushers[type(msg)](msg) is None
    return sync.pop_due(discarded)


def test_pose_interpolated_halfway():
    # (0, 0, yaw 0) at t = 0 and (2, 0, yaw 90 deg) at t = 1 -> (1, 0, yaw 45 deg) at t = 0.5
    p = interpolate_pose(0.5, 0.0, pose(0).pose, 1.0, pose(1, 2.0, 0.0, math.pi / 2).pose)
    assert p.translation == pytest.approx((1.0, 0.0, 0.0))
    assert p.yaw == pytest.approx(math.pi / 4)
    s = FrameSync(GeometryConfig())
    s.push_pose(pose(0.0))
    s.push_pose(pose(1.0, 2.0, 0.0, math.pi / 2))
    assert s.pose_at(0.25).translation == pytest.approx((0.5, 0.0, 0.0))
    assert s.pose_at(0.25).yaw == pytest.approx(math.pi / 8)


def test_slerp_takes_the_short_arc():
    # yaw 170 deg to yaw -170 deg (= 190 deg): halfway is 180 deg, not 0 deg
    q0 = np.array([0, 0, math.sin(math.radians(85)), math.cos(math.radians(85))])
    q1 = np.array([0, 0, math.sin(math.radians(-85)), math.cos(math.radians(-85))])
    q = slerp(q0, q1, 0.5)
    assert abs(Transform(rotation=tuple(q)).yaw) == pytest.approx(math.pi)


def test_pose_nearest_within_tolerance_without_a_bracket():
    s = FrameSync(GeometryConfig())
    s.push_pose(pose(1.0, 3.0))
    assert s.pose_at(1.04).translation[0] == 3.0  # 40 ms after the only pose
    assert s.pose_at(1.06) is None  # 60 ms > 50 ms
    s = FrameSync(GeometryConfig(pose_max_gap_s=0.5))
    s.push_pose(pose(0.0, 1.0))
    s.push_pose(pose(1.0, 2.0))
    assert s.pose_at(0.5) is None  # bracket 1 s apart > 0.5 s and no pose within 50 ms
    assert s.pose_at(0.97).translation[0] == 2.0  # nearest instead of interpolation


def test_sensor_tolerance_boundaries():
    b: StampedBuffer[str] = StampedBuffer("lidar", 2.0)
    b.push(1.0, "a")
    b.push(1.2, "b")
    assert b.nearest(1.049, 0.05)[1] == "a"
    assert b.nearest(1.051, 0.05) is None
    # 1.2 - 1.15 is 0.05000000000000004 in floating point: the 1 ns slack keeps it inside
    assert b.nearest(1.15, 0.05)[1] == "b"
    assert b.nearest(1.0625, 0.0625)[1] == "a"  # exactly one tolerance away: inside (<=)
    assert b.nearest(1.0626, 0.0625) is None
    tie: StampedBuffer[str] = StampedBuffer("depth", 2.0)
    tie.push(1.0, "early")
    tie.push(1.25, "late")
    assert tie.nearest(1.125, 0.125)[1] == "early"  # equally near (exact binary): the earlier


@pytest.mark.parametrize("order", list(itertools.permutations(range(4))))
def test_ready_exactly_when_the_last_piece_arrives(order):
    # everything shares the stamp 1.0 (pose bracketed by 0.9 and 1.0): whatever the arrival
    # order, the frame comes out once, at the last of the four messages, with every sensor
    msgs = [dets(1.0), lidar(1.0), depth(1.0), pose(1.0, 1.0)]
    s = FrameSync(GeometryConfig())
    s.push_pose(pose(0.9))
    outs = [push(s, msgs[k]) for k in order]
    assert [len(o) for o in outs] == [0, 0, 0, 1]
    f = outs[-1][0]
    assert f.lidar is not None and f.depth is not None and not f.expired
    assert f.pose.translation[0] == pytest.approx(1.0)


def test_stream_past_tolerance_means_the_sample_will_not_come():
    s = FrameSync(GeometryConfig())
    for m in (pose(0.9), pose(1.1), depth(1.0), dets(1.0)):
        assert push(s, m) == []
    assert push(s, lidar(0.94)) == []  # 60 ms early: a scan within 50 ms may still come
    out = push(s, lidar(1.06))  # the stream passed 1.05: nothing within 50 ms will arrive
    assert len(out) == 1 and out[0].lidar is None and out[0].depth is not None
    s = FrameSync(GeometryConfig())
    for m in (pose(0.9), pose(1.1), depth(1.0), dets(1.0)):
        push(s, m)
    out = push(s, lidar(1.05))  # a scan exactly 50 ms away is within tolerance: ready
    assert len(out) == 1 and out[0].lidar.stamp == 1.05


def test_expiry_processes_with_what_exists():
    s = FrameSync(GeometryConfig())
    for m in (pose(0.9), pose(1.1), dets(1.0)):
        push(s, m)
    assert push(s, pose(1.5)) == []  # 1.5 is not > 1.0 + 0.5
    out = push(s, pose(1.51))
    assert len(out) == 1 and out[0].expired and out[0].lidar is None and out[0].depth is None


def test_expired_without_pose_is_dropped_and_counted():
    s = FrameSync(GeometryConfig())
    dropped: Counter[str] = Counter()
    push(s, dets(1.0))
    assert push(s, lidar(1.0), dropped) == [] and push(s, depth(1.0), dropped) == []
    assert dropped == {}
    assert push(s, lidar(1.6), dropped) == []  # expired, but no pose: dropped
    assert dropped == {"no_pose": 1} and not s.pending


def test_missing_pose_is_dropped_at_once():
    s = FrameSync(GeometryConfig(pose_max_gap_s=0.1))
    dropped: Counter[str] = Counter()
    push(s, pose(0.0))
    push(s, dets(1.0, n=0))
    assert push(s, pose(2.0), dropped) == []  # gap 2 s > 0.1 s and no pose within 50 ms of 1.0
    assert dropped == {"no_pose": 1} and not s.pending


def test_empty_detections_need_only_the_pose():
    s = FrameSync(GeometryConfig())
    push(s, pose(0.9))
    out = push(s, dets(1.0, n=0))
    assert out == []
    out = push(s, pose(1.1))
    assert len(out) == 1 and out[0].lidar is None


def test_frames_leave_in_stamp_order():
    # an empty frame at 1.02 needs only the pose and is ready first, but it waits behind the
    # frame at 1.0 that still waits for its sensors
    s = FrameSync(GeometryConfig())
    for m in (pose(0.9), dets(1.0, seq=1), dets(1.02, n=0, seq=2)):
        assert push(s, m) == []
    assert push(s, pose(1.2)) == []
    out = push(s, lidar(1.0)) + push(s, depth(1.0))
    assert [f.detections.image_seq for f in out] == [1, 2]


def test_stale_stamps_are_rejected_late_ones_inserted():
    s = FrameSync(GeometryConfig())
    assert s.push_lidar(lidar(10.0)) is None
    assert s.push_lidar(lidar(9.0)) is None  # 1 s late: within the 2 s buffer, inserted in order
    assert s.lidar.stamps == [9.0, 10.0]
    assert s.push_lidar(lidar(7.9)) == "stale_stamp_lidar"  # 2.1 s older than the newest
    assert s.lidar.stamps == [9.0, 10.0]
    assert s.push_detections(dets(5.0)) is None
    assert s.push_detections(dets(2.9)) == "stale_stamp_detections"
    assert len(s.pending) == 1


def test_buffer_is_trimmed_to_buffer_s():
    b: StampedBuffer[int] = StampedBuffer("pose", 2.0)
    for k, t in enumerate([0.0, 0.5, 1.0, 2.4]):
        b.push(t, k)
    assert b.stamps == [0.5, 1.0, 2.4]  # 0.0 < 2.4 - 2.0
    b.push(2.4, 9)  # a repeated stamp replaces the sample
    assert b.items == [1, 2, 9]


def test_flush_emits_what_waits():
    s = FrameSync(GeometryConfig())
    push(s, pose(0.98))
    push(s, dets(1.0))
    out = s.flush()
    assert len(out) == 1 and out[0].expired and not s.pending
