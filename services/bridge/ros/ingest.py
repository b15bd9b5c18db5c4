"""The robot's ROS 2 sensor topics turned into the pipeline's messages, frames resolved.

``IngestCore.handle(role, cdr)`` takes one CDR payload of a configured topic and returns the
NavPatch messages it yields, in the order the pipeline's driver publishes a frame (pose first):

* ``pointcloud`` (PointCloud2) -> ``LidarScan`` in the cloud's frame with its extrinsic in
  ``base_frame``; ``image`` / ``compressed_image`` -> ``RgbImage`` (a sequence number of its own,
  intrinsics from ``camera_info``); ``depth`` -> ``DepthImage`` (16UC1 or 32FC1, aligned to the
  colour image unless ``depth_camera_info`` is configured);
* with ``pose_source: tf`` each of them is preceded by the robot's ``Pose`` (``map_frame`` ->
  ``base_frame`` looked up at the sensor stamp), once per new stamp; with ``odometry`` the
  ``Odometry`` topic gives the pose, moved into ``map_frame`` through TF when its frame differs;
* ``tf`` / ``tf_static`` and the camera infos only update the core's state.

Anything wrong raises ``IngestError`` with a reason the shell counts: ``bad_cdr``,
``too_large``, ``bad_cloud``, ``bad_image``, ``unknown_encoding``, ``bad_camera_info``,
``bad_transform``, ``no_transform``, ``no_camera_info``, ``size_mismatch``, ``invalid``.
"""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from navpatch.services.bridge.config import RosIngestConfig
from navpatch.shared.messages import DepthImage, LidarScan, Pose, RgbImage
from navpatch.shared.schemas import Intrinsics, Message, Transform

from . import sensors
from .rmw import SENSOR_QOS, TF_QOS, TF_STATIC_QOS, Qos
from .tf import TfBuffer, TransformMissing
from .types import CdrError, deserialize, from_time

ROLES: dict[str, tuple[str, Qos]] = {
    "pointcloud": ("sensor_msgs/msg/PointCloud2", SENSOR_QOS),
    "image": ("sensor_msgs/msg/Image", SENSOR_QOS),
    "compressed_image": ("sensor_msgs/msg/CompressedImage", SENSOR_QOS),
    "depth": ("sensor_msgs/msg/Image", SENSOR_QOS),
    "camera_info": ("sensor_msgs/msg/CameraInfo", SENSOR_QOS),
    "depth_camera_info": ("sensor_msgs/msg/CameraInfo", SENSOR_QOS),
    "tf": ("tf2_msgs/msg/TFMessage", TF_QOS),
    "tf_static": ("tf2_msgs/msg/TFMessage", TF_STATIC_QOS),
    "odometry": ("nav_msgs/msg/Odometry", SENSOR_QOS),
}
"""Every input role: its ROS type and the QoS NavPatch subscribes with."""


class IngestError(ValueError):
    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def input_routes(cfg: RosIngestConfig) -> dict[str, str]:
    """Topic -> role of every configured input (odometry only when it gives the pose)."""
    routes: dict[str, str] = {}
    for role, topic in cfg.topics.model_dump().items():
        if topic is None or (role == "odometry" and cfg.pose_source != "odometry"):
            continue
        if topic in routes:
            raise ValueError(f"topic {topic} is configured for both {routes[topic]} and {role}")
        routes[topic] = role
    return routes


def frame_name(frame_id: str) -> str:
    """tf2's frame names carry no leading slash."""
    return frame_id.lstrip("/")


def transform_of(t: Any) -> Transform:
    """``geometry_msgs/Transform`` or ``Pose`` fields as a ``Transform``."""
    tr = getattr(t, "translation", None) or t.position
    q = getattr(t, "rotation", None) or t.orientation
    try:
        return Transform(translation=(tr.x, tr.y, tr.z), rotation=(q.x, q.y, q.z, q.w))
    except ValidationError as exc:
        raise IngestError("bad_transform", exc.errors()[0].get("msg", "")) from None


class IngestCore:
    """State of the sensor side: TF tree, camera intrinsics, the RGB sequence, the last pose."""

    def __init__(self, cfg: RosIngestConfig):
        self.cfg = cfg
        self.tf = TfBuffer(cfg.tf_buffer_s, cfg.tf_tolerance_s)
        self.camera: Intrinsics | None = None
        self.depth_camera: Intrinsics | None = None
        self.rgb_seq = 0
        self.last_pose_stamp: float | None = None

    def handle(self, role: str, cdr: bytes | memoryview) -> list[Message]:
        """The pipeline messages of one payload of ``role`` (see the module doc)."""
        if role not in ROLES:
            raise ValueError(f"unknown input role {role!r}; known: {', '.join(ROLES)}")
        try:
            msg = deserialize(cdr, ROLES[role][0])
            return getattr(self, f"_{role}")(msg)
        except CdrError as exc:
            raise IngestError(exc.reason, str(exc)) from None
        except sensors.SensorError as exc:
            raise IngestError(exc.reason, str(exc)) from None
        except TransformMissing as exc:
            raise IngestError("no_transform", str(exc)) from None
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first.get("loc", ()))
            raise IngestError("invalid", f"{where}: {first.get('msg', '')}"[:200]) from None

    # state -----------------------------------------------------------------------------------

    def _tf(self, msg: Any, static: bool = False) -> list[Message]:
        for t in msg.transforms:
            parent, child = frame_name(t.header.frame_id), frame_name(t.child_frame_id)
            if not parent or not child or parent == child:
                raise IngestError("bad_transform", f"frames {parent!r} -> {child!r}")
            stamp = from_time(t.header.stamp)
            self.tf.set(parent, child, stamp, transform_of(t.transform), static)
        return []

    def _tf_static(self, msg: Any) -> list[Message]:
        return self._tf(msg, static=True)

    def _camera_info(self, msg: Any) -> list[Message]:
        self.camera = sensors.intrinsics(msg)
        return []

    def _depth_camera_info(self, msg: Any) -> list[Message]:
        self.depth_camera = sensors.intrinsics(msg)
        return []

    # sensors ---------------------------------------------------------------------------------

    def _pose_at(self, stamp: float) -> list[Message]:
        if self.cfg.pose_source != "tf" or (
            self.last_pose_stamp is not None and stamp <= self.last_pose_stamp
        ):
            return []
        pose = self.tf.lookup(self.cfg.map_frame, self.cfg.base_frame, stamp)
        return [
            Pose(
                stamp=stamp,
                frame_id=self.cfg.map_frame,
                child_frame_id=self.cfg.base_frame,
                pose=pose,
            )
        ]

    def _emit(self, pose: list[Message], msg: Message) -> list[Message]:
        """The pose (if due) then the sensor message; the pose counts as sent from here on."""
        if pose:
            self.last_pose_stamp = pose[0].stamp
        return [*pose, msg]

    def _sensor_frame(self, msg: Any) -> tuple[float, str, Transform]:
        """Stamp, frame and extrinsic (the frame's pose in ``base_frame``) of a sensor header."""
        stamp, frame = from_time(msg.header.stamp), frame_name(msg.header.frame_id)
        if not frame:
            raise IngestError("bad_transform", "sensor message without a frame id")
        return stamp, frame, self.tf.lookup(self.cfg.base_frame, frame, stamp)

    def _pointcloud(self, msg: Any) -> list[Message]:
        points = sensors.cloud_points(msg)
        stamp, frame, extrinsic = self._sensor_frame(msg)
        pose = self._pose_at(stamp)
        scan = LidarScan(stamp=stamp, frame_id=frame, extrinsic=extrinsic, points=points)
        return self._emit(pose, scan)

    def _rgb(self, msg: Any, image) -> list[Message]:
        if self.camera is None:
            raise IngestError("no_camera_info", "no CameraInfo received yet")
        h, w = image.shape[:2]
        if (w, h) != (self.camera.width, self.camera.height):
            raise IngestError("size_mismatch", f"image {w}x{h}, camera info {self.camera.width}"
                              f"x{self.camera.height}")  # fmt: skip
        stamp, frame, extrinsic = self._sensor_frame(msg)
        pose = self._pose_at(stamp)  # may refuse the frame: before it takes a sequence number
        rgb = RgbImage(
            stamp=stamp,
            frame_id=frame,
            seq=self.rgb_seq,
            intrinsics=self.camera,
            extrinsic=extrinsic,
            image=image,
        )
        self.rgb_seq += 1
        return self._emit(pose, rgb)

    def _image(self, msg: Any) -> list[Message]:
        return self._rgb(msg, sensors.color_image(msg))

    def _compressed_image(self, msg: Any) -> list[Message]:
        return self._rgb(msg, sensors.compressed_color_image(msg))

    def _depth(self, msg: Any) -> list[Message]:
        camera = self.depth_camera if self.cfg.topics.depth_camera_info else self.camera
        if camera is None:
            raise IngestError("no_camera_info", "no CameraInfo for the depth image yet")
        depth = sensors.depth_image(msg, self.cfg.depth_unit_m)
        h, w = depth.shape
        if (w, h) != (camera.width, camera.height):
            raise IngestError("size_mismatch", f"depth {w}x{h}, camera {camera.width}x"
                              f"{camera.height}")  # fmt: skip
        stamp, frame, extrinsic = self._sensor_frame(msg)
        pose = self._pose_at(stamp)
        image = DepthImage(
            stamp=stamp, frame_id=frame, intrinsics=camera, extrinsic=extrinsic, depth_m=depth
        )
        return self._emit(pose, image)

    def _odometry(self, msg: Any) -> list[Message]:
        stamp = from_time(msg.header.stamp)
        frame, child = frame_name(msg.header.frame_id), frame_name(msg.child_frame_id)
        pose = transform_of(msg.pose.pose)
        if child and child != self.cfg.base_frame:  # e.g. odometry of base_footprint
            offset = self.tf.lookup(child, self.cfg.base_frame, stamp)
            pose = Transform.from_matrix(pose.matrix() @ offset.matrix())
        if frame != self.cfg.map_frame:
            to_map = self.tf.lookup(self.cfg.map_frame, frame, stamp)
            pose = Transform.from_matrix(to_map.matrix() @ pose.matrix())
        if self.last_pose_stamp is not None and stamp <= self.last_pose_stamp:
            return []
        self.last_pose_stamp = stamp
        out = Pose(
            stamp=stamp, frame_id=self.cfg.map_frame, child_frame_id=self.cfg.base_frame, pose=pose
        )
        return [out]
