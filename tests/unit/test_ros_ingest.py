"""Robot sensor topics in: point clouds, images, depth, camera info, TF with static transforms,
odometry, turned into the pipeline's messages with frames resolved; bad input gives a reason."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from navpatch.services.bridge.config import RosIngestConfig, RosInputTopics
from navpatch.services.bridge.ros import build
from navpatch.services.bridge.ros.ingest import ROLES, IngestCore, IngestError, input_routes
from navpatch.services.bridge.ros.sensors import (
    SensorError,
    cloud_points,
    color_image,
    compressed_color_image,
    depth_image,
)
from navpatch.services.bridge.ros.tf import TfBuffer, TransformMissing
from navpatch.services.bridge.ros.types import build as make
from navpatch.services.bridge.ros.types import header, serialize
from navpatch.shared.messages import LidarScan, Pose, RgbImage
from navpatch.shared.schemas import Transform

REASONS = {"bad_cdr", "invalid", "bad_transform", "bad_cloud", "bad_image", "unknown_encoding"}
REASONS |= {"bad_camera_info", "no_camera_info", "no_transform", "size_mismatch"}


def cdr(role: str, msg) -> bytes:
    return serialize(msg, ROLES[role][0])


def _field(name, offset, datatype):
    return make("sensor_msgs/msg/PointField", name=name, offset=offset, datatype=datatype, count=1)


def test_cloud_with_float64_fields_padding_big_endian_and_nans():
    pts = np.array([[1, 2, 3], [np.nan, 0, 0], [4, 5, 6]], dtype=np.float64)
    rec = np.zeros(3, dtype=[("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("i", ">f4"), ("pad", "V4")])
    rec["x"], rec["y"], rec["z"] = pts.T
    row = np.frombuffer(rec.tobytes(), np.uint8)
    data = np.concatenate([row, np.zeros(8, np.uint8)])  # row padding after the points
    msg = make(
        "sensor_msgs/msg/PointCloud2",
        height=1,
        width=3,
        fields=[_field("x", 0, 8), _field("y", 8, 8), _field("z", 16, 8), _field("i", 24, 7)],
        is_bigendian=True,
        point_step=32,
        row_step=3 * 32 + 8,
        data=data,
    )
    out = cloud_points(msg)
    assert out.dtype == np.float32
    assert out.tolist() == [[1, 2, 3], [4, 5, 6]]  # the NaN point (a missing return) dropped


def test_bad_clouds():
    fields = [_field("x", 0, 7), _field("y", 4, 7)]
    msg = make("sensor_msgs/msg/PointCloud2", height=1, width=1, fields=fields, point_step=8,
               row_step=8, data=np.zeros(8, np.uint8))  # fmt: skip
    with pytest.raises(SensorError, match="lack x, y, z"):
        cloud_points(msg)
    xyz = [_field("x", 0, 7), _field("y", 4, 7), _field("z", 8, 7)]
    short = make("sensor_msgs/msg/PointCloud2", height=1, width=10, fields=xyz, point_step=12,
                 row_step=120, data=np.zeros(100, np.uint8))  # fmt: skip
    with pytest.raises(SensorError) as err:
        cloud_points(short)
    assert err.value.reason == "bad_cloud"


def _image(encoding: str, arr: np.ndarray, pad: int = 0, big: bool = False):
    h, w = arr.shape[:2]
    raw = np.ascontiguousarray(arr).view(np.uint8).reshape(h, -1)
    raw = np.concatenate([raw, np.zeros((h, pad), np.uint8)], axis=1)
    return make("sensor_msgs/msg/Image", height=h, width=w, encoding=encoding,
                is_bigendian=int(big), step=raw.shape[1], data=raw.reshape(-1))  # fmt: skip


def test_color_encodings_and_row_padding():
    rgb = np.random.default_rng(0).integers(0, 255, (4, 5, 3), dtype=np.uint8)
    assert np.array_equal(color_image(_image("rgb8", rgb, pad=3)), rgb)
    assert np.array_equal(color_image(_image("bgr8", rgb[:, :, ::-1])), rgb)
    rgba = np.concatenate([rgb, np.full((4, 5, 1), 7, np.uint8)], axis=2)
    assert np.array_equal(color_image(_image("rgba8", rgba)), rgb)
    assert np.array_equal(color_image(_image("bgra8", rgba[:, :, [2, 1, 0, 3]])), rgb)
    mono = rgb[:, :, 0]
    assert np.array_equal(color_image(_image("mono8", mono)), np.stack([mono] * 3, axis=2))
    with pytest.raises(SensorError) as err:
        color_image(_image("yuv422", rgb))
    assert err.value.reason == "unknown_encoding"
    truncated = _image("rgb8", rgb)
    truncated.data = truncated.data[:-1]
    with pytest.raises(SensorError, match="bytes"):
        color_image(truncated)


def test_depth_16uc1_millimetres_32fc1_metres_and_byte_order():
    mm = np.array([[0, 1000], [2500, 65535]], dtype="<u2")
    metres = [[0, 1.0], [2.5, 65.535]]
    assert np.allclose(depth_image(_image("16UC1", mm)), metres)
    big = _image("16UC1", mm.astype(">u2"), big=True)
    assert np.allclose(depth_image(big), metres)
    m = np.array([[0.5, np.nan], [np.inf, 3.25]], dtype="<f4")
    out = depth_image(_image("32FC1", m, pad=4))
    assert out.dtype == np.float32 and np.array_equal(out, m, equal_nan=True)
    with pytest.raises(SensorError) as err:
        depth_image(_image("8UC1", mm.astype(np.uint8)))
    assert err.value.reason == "unknown_encoding"


def test_compressed_images():
    rgb = np.zeros((8, 8, 3), np.uint8)
    rgb[:, :4] = (255, 0, 0)
    _, png = cv2.imencode(".png", rgb[:, :, ::-1])
    msg = make("sensor_msgs/msg/CompressedImage", format="png", data=png.reshape(-1))
    assert np.array_equal(compressed_color_image(msg), rgb)  # lossless, RGB order
    _, jpg = cv2.imencode(".jpg", rgb[:, :, ::-1])
    msg = make("sensor_msgs/msg/CompressedImage", format="rgb8; jpeg compressed bgr8",
               data=jpg.reshape(-1))  # fmt: skip
    lossy = compressed_color_image(msg).astype(int)
    assert lossy[:, :2, 0].min() > 200 and lossy[:, 6:].max() < 40  # red left, black right
    bad = make("sensor_msgs/msg/CompressedImage", format="jpeg", data=np.arange(50, dtype=np.uint8))
    with pytest.raises(SensorError) as err:
        compressed_color_image(bad)
    assert err.value.reason == "bad_image"
    depth = make("sensor_msgs/msg/CompressedImage", format="16UC1; compressedDepth png")
    with pytest.raises(SensorError) as err:
        compressed_color_image(depth)
    assert err.value.reason == "unknown_encoding"


def test_tf_buffer_static_timed_chains_and_gaps():
    tf = TfBuffer(buffer_s=10.0, tolerance_s=0.1)
    tf.set("base_link", "cam", 0.0, Transform(translation=(0.5, 0.0, 0.2)), static=True)
    tf.set("odom", "base_link", 1.0, Transform.from_xy_yaw(1.0, 0.0, 0.0), static=False)
    tf.set("odom", "base_link", 2.0, Transform.from_xy_yaw(2.0, 0.0, math.pi / 2), static=False)
    tf.set("map", "odom", 0.0, Transform(translation=(10.0, 0.0, 0.0)), static=True)
    mid = tf.lookup("odom", "base_link", 1.5)  # interpolated
    assert mid.translation == pytest.approx((1.5, 0.0, 0.0))
    assert mid.yaw == pytest.approx(math.pi / 4)
    exact = Transform.from_xy_yaw(2.0, 0.0, math.pi / 2)
    assert tf.lookup("odom", "base_link", 2.0) == exact  # one edge: returned as stored
    cam = tf.lookup("map", "cam", 2.0)  # map <- odom <- base_link <- cam
    assert cam.translation == pytest.approx((12.0, 0.5, 0.2))
    inverse = tf.lookup("cam", "map", 2.0)
    assert inverse.matrix() @ cam.matrix() == pytest.approx(np.eye(4))
    assert tf.lookup("odom", "base_link", 2.08).translation[0] == 2.0  # within tolerance
    with pytest.raises(TransformMissing, match="samples span"):
        tf.lookup("odom", "base_link", 2.5)
    with pytest.raises(TransformMissing, match="unknown frame"):
        tf.lookup("map", "lidar", 1.0)
    tf.set("world", "other", 0.0, Transform(), static=True)
    with pytest.raises(TransformMissing, match="not in one frame tree"):
        tf.lookup("map", "other", 1.0)
    for k in range(30):  # old samples fall out of the buffer
        tf.set("odom", "base_link", 3.0 + k, Transform(), static=False)
    with pytest.raises(TransformMissing):
        tf.lookup("odom", "base_link", 1.5)


@pytest.fixture()
def frames(synthetic):
    return synthetic[3][:3]


def _static_and_info(core: IngestCore, f) -> None:
    static = [("base_link", f.lidar.frame_id, 0.0, f.lidar.extrinsic),
              ("base_link", f.rgb.frame_id, 0.0, f.rgb.extrinsic)]  # fmt: skip
    core.handle("tf_static", cdr("tf_static", build.tf_message(static)))
    info = build.camera_info(f.rgb.intrinsics, f.stamp, f.rgb.frame_id)
    core.handle("camera_info", cdr("camera_info", info))


def test_synthetic_frames_round_trip_exactly(frames):
    core = IngestCore(RosIngestConfig())
    _static_and_info(core, frames[0])
    for f in frames:
        core.handle("tf", cdr("tf", build.tf_message([("map", "base_link", f.stamp, f.pose.pose)])))
        out = core.handle("pointcloud", cdr("pointcloud", build.pointcloud2(f.lidar)))
        out += core.handle("depth", cdr("depth", build.depth_image(f.depth)))
        out += core.handle("image", cdr("image", build.color_image(f.rgb)))
        pose, scan, depth, rgb = out  # pose once per stamp, first
        assert isinstance(pose, Pose) and pose.pose == f.pose.pose
        assert pose.stamp == pytest.approx(f.stamp, abs=1e-9)
        assert isinstance(scan, LidarScan) and scan.extrinsic == f.lidar.extrinsic
        assert np.array_equal(scan.points, f.lidar.points)
        assert depth.extrinsic == f.depth.extrinsic
        assert np.array_equal(depth.depth_m, f.depth.depth_m)
        assert isinstance(rgb, RgbImage) and rgb.seq == f.rgb.seq
        assert rgb.intrinsics == f.rgb.intrinsics and rgb.frame_id == f.rgb.frame_id
        assert np.array_equal(rgb.image, f.rgb.image)


def test_odometry_pose_moved_into_the_map_frame(frames):
    f = frames[1]
    core = IngestCore(RosIngestConfig(pose_source="odometry"))
    odom = build.odometry(Pose(stamp=f.stamp, frame_id="odom", pose=f.pose.pose))
    with pytest.raises(IngestError) as err:
        core.handle("odometry", cdr("odometry", odom))
    assert err.value.reason == "no_transform"  # map -> odom unknown
    shift = Transform(translation=(1.0, -2.0, 0.0))
    core.handle("tf_static", cdr("tf_static", build.tf_message([("map", "odom", 0.0, shift)])))
    (pose,) = core.handle("odometry", cdr("odometry", odom))
    x, y, _ = f.pose.pose.translation
    assert pose.frame_id == "map" and pose.pose.translation == pytest.approx((x + 1, y - 2, 0))
    assert core.handle("odometry", cdr("odometry", odom)) == []  # same stamp: no new pose
    _static_and_info(core, f)
    out = core.handle("image", cdr("image", build.color_image(f.rgb)))
    assert [type(m) for m in out] == [RgbImage]  # the pose comes from odometry only


def test_reasons_for_what_cannot_be_ingested(frames):
    f = frames[0]
    core = IngestCore(RosIngestConfig())
    image = cdr("image", build.color_image(f.rgb))

    def reason(role, payload):
        with pytest.raises(IngestError) as err:
            core.handle(role, payload)
        return err.value.reason

    assert reason("image", image) == "no_camera_info"
    info = build.camera_info(f.rgb.intrinsics, f.stamp, f.rgb.frame_id)
    core.handle("camera_info", cdr("camera_info", info))
    assert reason("image", image) == "no_transform"  # no TF for the camera frame yet
    assert reason("pointcloud", cdr("pointcloud", build.pointcloud2(f.lidar))) == "no_transform"
    _static_and_info(core, f)
    assert reason("image", image) == "no_transform"  # map -> base_link still unknown
    core.handle("tf", cdr("tf", build.tf_message([("map", "base_link", f.stamp, f.pose.pose)])))
    assert core.handle("image", image)[-1].seq == 0
    small = f.rgb.model_copy(update={"image": f.rgb.image[:100]})
    assert reason("image", cdr("image", build.color_image(small))) == "size_mismatch"
    assert reason("image", image[: len(image) // 2]) == "bad_cdr"  # truncated
    assert reason("depth", b"\x00\x01\x00\x00garbage!") == "bad_cdr"
    yuv = build.color_image(f.rgb)
    yuv.encoding = "yuv422"
    assert reason("image", cdr("image", yuv)) == "unknown_encoding"
    same = build.tf_message([("a", "a", 0.0, Transform())])
    assert reason("tf", cdr("tf", same)) == "bad_transform"
    nan = build.tf_message([("a", "b", 0.0, Transform())])
    nan.transforms[0].transform.rotation.w = float("nan")
    assert reason("tf", cdr("tf", nan)) == "bad_transform"
    assert core.rgb_seq == 1  # refused images take no sequence number
    rng = np.random.default_rng(5)
    for role in ROLES:  # garbage on every input: a reason, never another exception
        for n in (0, 5, 64, 4096):
            try:
                core.handle(role, rng.bytes(n))
            except IngestError as exc:
                assert exc.reason in REASONS


def test_input_routes():
    cfg = RosIngestConfig()
    routes = input_routes(cfg)
    assert routes["/points"] == "pointcloud" and "/odom" not in routes  # pose from TF
    assert "/odom" in input_routes(RosIngestConfig(pose_source="odometry"))
    clash = RosIngestConfig(topics=RosInputTopics(image="/cam", depth="/cam"))
    with pytest.raises(ValueError, match="both"):
        input_routes(clash)
    assert header(1.0, "x").frame_id == "x"
