"""Camera views (``shared.view``) on hand-worked poses, and how they travel: the VLM image's view
through grounding (``Detections.proposal_view``) to geometry's ``ObservationSet.view_change``.

Mount used throughout: the camera optical frame 0.2 m ahead of base_link and 0.5 m up, optical
z = base x, optical x = -base y, optical y = -base z (the ROS optical convention), i.e. the
quaternion (-0.5, 0.5, -0.5, 0.5).
"""

import math

import numpy as np
import pytest

from navpatch.services.geometry.config import GeometryConfig
from navpatch.services.geometry.core import GeometryCore, observe
from navpatch.services.grounding.config import GroundingConfig
from navpatch.services.grounding.core import GroundingCore
from navpatch.shared.messages import CameraView, Detections, Pose, ProposalSet, RgbImage
from navpatch.shared.schemas import Intrinsics, Transform
from navpatch.shared.view import camera_view, view_change, view_of, wrap_angle

MOUNT = Transform(translation=(0.2, 0.0, 0.5), rotation=(-0.5, 0.5, -0.5, 0.5))
K = Intrinsics(fx=40.0, fy=40.0, cx=4.0, cy=3.0, width=8, height=6)


def test_mount_quaternion_is_the_optical_convention():
    r = MOUNT.matrix()[:3, :3]
    assert r[:, 2] == pytest.approx([1, 0, 0], abs=1e-12)  # optical z = base x
    assert r[:, 0] == pytest.approx([0, -1, 0], abs=1e-12)  # optical x = -base y
    assert r[:, 1] == pytest.approx([0, 0, -1], abs=1e-12)  # optical y = -base z


def test_view_of_a_robot_facing_north():
    # robot at (1, 2) facing +y: the lens 0.2 m ahead is at (1, 2.2), looking along +y
    v = camera_view(Transform.from_xy_yaw(1.0, 2.0, math.pi / 2), MOUNT)
    assert (v.x_m, v.y_m, v.yaw_rad) == pytest.approx((1.0, 2.2, math.pi / 2), abs=1e-12)


def test_a_panned_and_tilted_camera():
    # the camera panned 30 deg left and tilted 20 deg down on a robot at the origin facing +x:
    # its optical axis in the map is (cos20 cos30, cos20 sin30, -sin20): heading 30 deg
    pan, tilt = math.radians(30), math.radians(20)
    z_axis = [math.cos(tilt) * math.cos(pan), math.cos(tilt) * math.sin(pan), -math.sin(tilt)]
    x_axis = [math.sin(pan), -math.cos(pan), 0.0]
    m = np.eye(4)
    m[:3, 2], m[:3, 0] = z_axis, x_axis
    m[:3, 1] = np.cross(z_axis, x_axis)
    m[:3, 3] = (0.3, 0.1, 0.5)
    v = view_of(m)
    assert (v.x_m, v.y_m, v.yaw_rad) == pytest.approx((0.3, 0.1, pan), abs=1e-12)


def test_a_camera_looking_straight_down_takes_the_image_up_direction():
    # optical z = -map z; optical y (image down) = -map y, so the image's up points +y
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = (1, 0, 0), (0, -1, 0), (0, 0, -1)
    assert view_of(m).yaw_rad == pytest.approx(math.pi / 2)


def test_view_change_wraps_the_heading_and_measures_the_move():
    then = CameraView(x_m=1.0, y_m=2.2, yaw_rad=-3.0)
    now = CameraView(x_m=4.0, y_m=6.2, yaw_rad=3.0)
    change = view_change(now, then)
    # 3 - (-3) = 6 rad, i.e. 2 pi - 6 = 0.28319 rad the short way; (3, 4) apart: 5 m
    assert change.heading_rad == pytest.approx(2 * math.pi - 6.0)
    assert change.distance_m == pytest.approx(5.0)
    assert view_change(then, now).heading_rad == pytest.approx(2 * math.pi - 6.0)
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)


def _image(stamp=2.0) -> RgbImage:
    return RgbImage(
        stamp=stamp,
        frame_id="cam",
        seq=3,
        intrinsics=K,
        extrinsic=MOUNT,
        image=np.zeros((6, 8, 3), np.uint8),
    )


def _proposals(view) -> ProposalSet:
    return ProposalSet(stamp=0.0, frame_id="cam", seq=4, valid_from=1.8, proposals=[], view=view)


def test_grounding_passes_the_proposal_view_along():
    core = GroundingCore(GroundingConfig())
    seen = CameraView(x_m=1.0, y_m=2.2, yaw_rad=0.5)
    assert core.build(_image(), _proposals(seen), []).proposal_view == seen
    assert core.build(_image(), _proposals(None), []).proposal_view is None
    assert core.build(_image(), None, []).proposal_view is None


def _detections(proposal_view, stamp=2.0) -> Detections:
    return Detections(
        stamp=stamp,
        frame_id="cam",
        image_seq=3,
        image_width=8,
        image_height=6,
        intrinsics=K,
        camera_extrinsic=MOUNT,
        proposal_seq=4,
        proposal_view=proposal_view,
        detections=[],
    )


def test_geometry_compares_the_frame_view_with_the_proposal_view():
    # the VLM saw the scene from the lens at (1, 2.2) facing +y; the robot has since driven to
    # (4, 6) and turned to face -x: its lens is at (3.8, 6) looking along pi. Heading change
    # pi - pi/2 = pi/2; distance hypot(2.8, 3.8) = 4.72017 m
    then = CameraView(x_m=1.0, y_m=2.2, yaw_rad=math.pi / 2)
    robot = Transform.from_xy_yaw(4.0, 6.0, math.pi)
    out = observe(_detections(then), None, None, robot, GeometryConfig())
    assert out.view_change.heading_rad == pytest.approx(math.pi / 2)
    assert out.view_change.distance_m == pytest.approx(4.720169)
    assert observe(_detections(None), None, None, robot, GeometryConfig()).view_change is None


def test_geometry_core_takes_the_pose_synced_at_the_frame_stamp():
    # poses at t = 1.5 (robot at (0, 0) facing +x) and 2.5 (at (2, 0) facing +y); the frame at
    # t = 2 takes the pose half way: (1, 0), yaw pi/4, so the lens is at
    # (1 + 0.2 cos 45, 0.2 sin 45) = (1.141421, 0.141421) looking along pi/4
    core = GeometryCore(GeometryConfig())
    then = CameraView(x_m=1.141421, y_m=-2.858579, yaw_rad=-math.pi / 4)  # 3 m to its -y side
    core.push_pose(Pose(stamp=1.5, frame_id="map", pose=Transform.from_xy_yaw(0, 0, 0)))
    assert core.push_detections(_detections(then)).observations == []
    out = core.push_pose(
        Pose(stamp=2.5, frame_id="map", pose=Transform.from_xy_yaw(2, 0, math.pi / 2))
    ).observations
    assert len(out) == 1
    assert out[0].view_change.heading_rad == pytest.approx(math.pi / 2)
    assert out[0].view_change.distance_m == pytest.approx(3.0, abs=1e-6)
