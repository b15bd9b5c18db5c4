"""ROS 2 messages of the pipeline's sensor messages: the inverse of ``sensors`` and ``ingest``.

Used to write bags from the synthetic scenario or the simulator (tests, demos) and by anything
that hands NavPatch's sensor streams to ROS tools: ``LidarScan`` -> PointCloud2 (x, y, z
float32, dense), ``RgbImage`` -> Image rgb8, ``DepthImage`` -> Image 32FC1 (metres) or 16UC1
(millimetres), ``Intrinsics`` -> CameraInfo (plumb bob, no distortion), transforms ->
TFMessage, ``Pose`` -> Odometry.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from navpatch.shared.messages import DepthImage, LidarScan, Pose, RgbImage
from navpatch.shared.schemas import Intrinsics, Transform

from .types import build, header

FLOAT32 = 7


def pointcloud2(scan: LidarScan) -> Any:
    pts = np.ascontiguousarray(scan.points, dtype="<f4")
    fields = [
        build("sensor_msgs/msg/PointField", name=n, offset=4 * i, datatype=FLOAT32, count=1)
        for i, n in enumerate("xyz")
    ]
    return build(
        "sensor_msgs/msg/PointCloud2",
        header=header(scan.stamp, scan.frame_id),
        height=1,
        width=len(pts),
        fields=fields,
        is_bigendian=False,
        point_step=12,
        row_step=12 * len(pts),
        data=pts.reshape(-1).view(np.uint8),
        is_dense=True,
    )


def color_image(rgb: RgbImage) -> Any:
    h, w = rgb.image.shape[:2]
    return build(
        "sensor_msgs/msg/Image",
        header=header(rgb.stamp, rgb.frame_id),
        height=h,
        width=w,
        encoding="rgb8",
        is_bigendian=0,
        step=3 * w,
        data=np.ascontiguousarray(rgb.image, dtype=np.uint8).reshape(-1),
    )


def depth_image(depth: DepthImage, encoding: str = "32FC1") -> Any:
    """Depth as 32FC1 metres or 16UC1 millimetres (invalid pixels 0)."""
    d = np.asarray(depth.depth_m, dtype=np.float32)
    if encoding == "32FC1":
        data, item = np.ascontiguousarray(d, dtype="<f4"), 4
    elif encoding == "16UC1":
        mm = np.where(np.isfinite(d) & (d > 0), np.rint(d * 1000.0), 0)
        data, item = np.clip(mm, 0, 65535).astype("<u2"), 2
    else:
        raise ValueError(f"depth encoding {encoding!r}: use 32FC1 or 16UC1")
    h, w = d.shape
    return build(
        "sensor_msgs/msg/Image",
        header=header(depth.stamp, depth.frame_id),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=item * w,
        data=data.reshape(-1).view(np.uint8),
    )


def camera_info(intr: Intrinsics, stamp: float, frame_id: str) -> Any:
    k = np.array([intr.fx, 0, intr.cx, 0, intr.fy, intr.cy, 0, 0, 1], dtype=np.float64)
    p = np.array([intr.fx, 0, intr.cx, 0, 0, intr.fy, intr.cy, 0, 0, 0, 1, 0], dtype=np.float64)
    return build(
        "sensor_msgs/msg/CameraInfo",
        header=header(stamp, frame_id),
        height=intr.height,
        width=intr.width,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=k,
        r=np.eye(3).reshape(-1),
        p=p,
    )


def _transform(t: Transform) -> Any:
    x, y, z = t.translation
    qx, qy, qz, qw = t.rotation
    return build(
        "geometry_msgs/msg/Transform",
        translation=build("geometry_msgs/msg/Vector3", x=x, y=y, z=z),
        rotation=build("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw),
    )


def tf_message(transforms: Iterable[tuple[str, str, float, Transform]]) -> Any:
    """TFMessage of ``(parent, child, stamp, pose of child in parent)`` tuples."""
    return build(
        "tf2_msgs/msg/TFMessage",
        transforms=[
            build(
                "geometry_msgs/msg/TransformStamped",
                header=header(stamp, parent),
                child_frame_id=child,
                transform=_transform(t),
            )
            for parent, child, stamp, t in transforms
        ],
    )


def odometry(pose: Pose) -> Any:
    x, y, z = pose.pose.translation
    qx, qy, qz, qw = pose.pose.rotation
    p = build(
        "geometry_msgs/msg/Pose",
        position=build("geometry_msgs/msg/Point", x=x, y=y, z=z),
        orientation=build("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw),
    )
    return build(
        "nav_msgs/msg/Odometry",
        header=header(pose.stamp, pose.frame_id),
        child_frame_id=pose.child_frame_id,
        pose=build("geometry_msgs/msg/PoseWithCovariance", pose=p, covariance=np.zeros(36)),
    )
