"""Camera views on the ground plane, and how far two of them lie apart (ours, navpatch-plus).

A detection phrase the VLM chose for one image goes stale once the camera looks elsewhere
(SPEC's limitations). To know when, the VLM stage stamps each proposal set with the view of the
image it saw, and geometry compares each detection frame's view with it. A view is the camera's
optical centre in the map (x, y) and the heading of its optical axis projected on the ground:
the optical frame has z forward, x right and y down (ROS REP 103 ``_optical``), so the heading
is ``atan2`` of the map-frame z axis's y and x components. A camera looking straight down has no
such heading; then the image's up direction (optical -y) is used.
"""

from __future__ import annotations

import math

import numpy as np

from .messages import CameraView, ViewChange
from .schemas import Transform

VERTICAL_EPS = 1e-6
"""Horizontal length (of a unit axis) below which the optical axis counts as vertical."""


def wrap_angle(a: float) -> float:
    """``a`` wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def view_of(T_map_cam: np.ndarray) -> CameraView:
    """The view of a camera whose optical frame has the pose ``T_map_cam`` (4x4) in the map."""
    T = np.asarray(T_map_cam, dtype=np.float64)
    axis = T[:3, 2]  # optical z (forward) in the map
    if math.hypot(axis[0], axis[1]) < VERTICAL_EPS:
        axis = -T[:3, 1]  # looking straight down or up: the image's up direction
    return CameraView(x_m=float(T[0, 3]), y_m=float(T[1, 3]), yaw_rad=math.atan2(axis[1], axis[0]))


def camera_view(pose_map_base: Transform, extrinsic: Transform) -> CameraView:
    """The view of a camera mounted at ``extrinsic`` (optical frame in base_link) on a robot
    whose base_link has the pose ``pose_map_base`` in the map."""
    return view_of(pose_map_base.matrix() @ extrinsic.matrix())


def view_change(now: CameraView, then: CameraView) -> ViewChange:
    """How far ``now`` lies from ``then``: absolute wrapped heading difference (rad, 0..pi) and
    the distance between the optical centres (m)."""
    heading = min(abs(wrap_angle(now.yaw_rad - then.yaw_rad)), math.pi)
    distance = math.hypot(now.x_m - then.x_m, now.y_m - then.y_m)
    return ViewChange(heading_rad=heading, distance_m=distance)
