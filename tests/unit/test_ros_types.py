"""ROS 2 types: hashes equal rosidl's, every message type round-trips through rosbags' own
deserializer, and garbage or truncated CDR is refused with a reason, never another error."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from navpatch.services.bridge.ros import build, grids, markers
from navpatch.services.bridge.ros.types import (
    EXTRA_TYPES,
    CdrError,
    deserialize,
    from_time,
    header,
    serialize,
    to_time,
)
from navpatch.services.bridge.ros.types import build as make
from navpatch.shared.grid import GridSpec, Region
from navpatch.shared.messages import (
    DepthImage,
    Detection,
    Detections,
    LidarScan,
    Mask,
    Patch,
    PatchSet,
    Pose,
    RegionMsg,
    RgbImage,
)
from navpatch.shared.schemas import Intrinsics, Transform

# The hashes rosidl generates into <pkg>/msg/detail/<type>__description.c (get_type_hash):
# independent of rosbags, so they pin our definitions of the types rosbags does not ship.
ROSIDL_HASHES = {
    "nav_msgs/msg/OccupancyGrid": (
        "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7"
    ),
    "map_msgs/msg/OccupancyGridUpdate": (
        "RIHS01_c4095b0be2e4363f8978a1570e0293ee093436f1e1c61d99b48502ac317025e8"
    ),
    "nav2_msgs/msg/CostmapFilterInfo": (
        "RIHS01_61ce391bf7690f76a331c01c9d5ce8ca71e6c99273b9fb75e48380f05c6dfdc8"
    ),
    "vision_msgs/msg/Detection2DArray": (
        "RIHS01_214274120007f4a683866481336b70310268cfa107aebe9d594a6acf75bda968"
    ),
    "std_msgs/msg/String": (
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    ),
}


@pytest.fixture(scope="module")
def reference():
    """rosbags' own Jazzy store, with the extra types registered from their .msg text."""
    store = get_typestore(Stores.ROS2_JAZZY)
    extra = {}
    for name, text in EXTRA_TYPES.items():
        extra.update(get_types_from_msg(text, name))
    store.register(extra)
    return store


@pytest.mark.parametrize("typename", sorted(ROSIDL_HASHES))
def test_type_hashes_equal_rosidl(typename, reference):
    from navpatch.services.bridge.ros.types import type_hash

    assert type_hash(typename) == ROSIDL_HASHES[typename]
    assert reference.hash_rihs01(typename) == ROSIDL_HASHES[typename]


def test_time_conversion():
    t = to_time(12.25)
    assert (t.sec, t.nanosec) == (12, 250_000_000)
    assert from_time(to_time(1 / 6)) == 0.166666667  # nanoseconds, correctly rounded


def _messages():
    """One message of every type NavPatch sends or receives (typename, message)."""
    grid = GridSpec("map", 0.05, -1.0, 2.0, 6, 4)
    occ = np.arange(24, dtype=np.int8).reshape(4, 6) - 1
    intr = Intrinsics(fx=200.0, fy=210.0, cx=8.0, cy=6.0, width=16, height=12)
    cam = Transform(translation=(0.3, 0.0, 0.5), rotation=(-0.5, 0.5, -0.5, 0.5))
    rng = np.random.default_rng(1)
    rgb = RgbImage(
        stamp=1.5,
        frame_id="cam",
        seq=3,
        intrinsics=intr,
        extrinsic=cam,
        image=rng.integers(0, 255, (12, 16, 3), dtype=np.uint8),
    )
    depth = DepthImage(
        stamp=1.5,
        frame_id="cam",
        intrinsics=intr,
        extrinsic=cam,
        depth_m=rng.uniform(0.2, 5, (12, 16)).astype(np.float32),
    )
    scan = LidarScan(
        stamp=1.5,
        frame_id="lidar",
        extrinsic=Transform(),
        points=rng.normal(size=(50, 3)).astype(np.float32),
    )
    pose = Pose(stamp=1.5, frame_id="map", pose=Transform.from_xy_yaw(1.0, 2.0, 0.3))
    region = RegionMsg.from_region(Region.from_cells(np.array([[1, 2], [2, 2]]), 0.05, "map"))
    patch = Patch(
        instance_id=4,
        category="cable",
        action="ADD",
        region=region,
        anchor_xy=(0.1, 0.12),
        committed_at=1.0,
        updated_at=1.5,
        expires_at=21.5,
    )
    mask = Mask.from_array(np.ones((12, 16), bool))
    det = Detection(
        box=(1, 2, 9, 10),
        mask=mask,
        phrase="floor cable",
        category="cable",
        action="ADD",
        score=0.9,
    )
    dets = Detections(
        stamp=1.5,
        frame_id="cam",
        image_seq=3,
        image_width=16,
        image_height=12,
        intrinsics=intr,
        camera_extrinsic=cam,
        proposal_seq=0,
        detections=[det],
    )
    _, jpeg = cv2.imencode(".jpg", rgb.image)

    return [
        ("nav_msgs/msg/OccupancyGrid", grids.occupancy_grid(grid, occ, 1.5, "map")),
        ("map_msgs/msg/OccupancyGridUpdate", grids.grid_update(occ, (1, 1, 3, 2), 1.5, "map")),
        ("nav2_msgs/msg/CostmapFilterInfo", grids.filter_info("/mask", 1.5, "map")),
        ("sensor_msgs/msg/PointCloud2", build.pointcloud2(scan)),
        ("sensor_msgs/msg/Image", build.color_image(rgb)),
        ("sensor_msgs/msg/Image", build.depth_image(depth, "32FC1")),
        ("sensor_msgs/msg/Image", build.depth_image(depth, "16UC1")),
        (
            "sensor_msgs/msg/CompressedImage",
            make(
                "sensor_msgs/msg/CompressedImage",
                header=header(1.5, "cam"),
                format="jpeg",
                data=jpeg.reshape(-1),
            ),
        ),
        ("sensor_msgs/msg/CameraInfo", build.camera_info(intr, 1.5, "cam")),
        ("tf2_msgs/msg/TFMessage", build.tf_message([("base_link", "cam", 0.0, cam)])),
        ("nav_msgs/msg/Odometry", build.odometry(pose)),
        (
            "visualization_msgs/msg/MarkerArray",
            markers.patch_markers(
                PatchSet(stamp=1.5, frame_id="map", seq=0, strategy="navpatch", patches=[patch])
            ),
        ),
        ("vision_msgs/msg/Detection2DArray", markers.detections(dets)),
        ("std_msgs/msg/String", markers.patch_event({"kind": "COMMIT"})),
    ]


def _equal(a, b) -> bool:
    if hasattr(a, "__dataclass_fields__"):
        return type(a).__name__ == type(b).__name__ and all(
            _equal(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__
        )
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, list):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return np.float32(a) == np.float32(b) or a == b
    return a == b


MESSAGES = _messages()


IDS = [f"{i}-{t.split('/')[-1]}" for i, (t, _) in enumerate(MESSAGES)]


@pytest.mark.parametrize(("typename", "msg"), MESSAGES, ids=IDS)
def test_round_trip_through_rosbags_own_deserializer(typename, msg, reference):
    raw = serialize(msg, typename)
    assert raw[:4] == b"\x00\x01\x00\x00"  # CDR little-endian header, options 0
    back = reference.deserialize_cdr(raw, typename)
    assert _equal(msg, back)
    assert reference.serialize_cdr(back, typename).tobytes() == raw


@pytest.mark.parametrize(("typename", "msg"), MESSAGES, ids=IDS)
def test_truncated_and_garbage_cdr_is_refused_with_a_reason(typename, msg):
    raw = serialize(msg, typename)
    for cut in range(len(raw)):  # every truncation, header included
        with pytest.raises(CdrError) as err:
            deserialize(raw[:cut], typename)
        assert err.value.reason == "bad_cdr"
    rng = np.random.default_rng(7)
    for n in (0, 3, 4, 9, 100, 5000):
        garbage = bytes([0, 1, 0, 0]) + rng.bytes(n) if n > 4 else rng.bytes(n)
        try:
            deserialize(garbage, typename)
        except CdrError as exc:
            assert exc.reason == "bad_cdr"
    with pytest.raises(CdrError, match="unknown CDR representation"):
        deserialize(b"\x00\x07\x00\x00" + raw[4:], typename)  # XCDR2 is not plain CDR
    with pytest.raises(CdrError, match="shorter than"):
        deserialize(b"\x00", typename)
