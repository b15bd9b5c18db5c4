"""The codec's envelope and error reasons, zero-copy arrays, and the key builder."""

import msgpack
import numpy as np
import pytest

from navpatch.shared.codec import MessageError, decode, encode
from navpatch.shared.grid import GridSpec
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Costmap, LidarScan, Mask, OccupancyGrid, Pose
from navpatch.shared.schemas import Transform


def scan(points) -> LidarScan:
    return LidarScan(stamp=1.0, frame_id="lidar", extrinsic=Transform(), points=points)


def test_array_round_trip_is_exact_and_not_a_list():
    pts = np.random.default_rng(0).normal(size=(1000, 3)).astype(np.float32)
    payload = encode(scan(pts))
    # 12 kB of floats plus a small envelope: the array travelled as one binary blob
    assert 12_000 <= len(payload) < 12_300
    back = decode(payload, LidarScan)
    assert back.points.dtype == np.float32
    np.testing.assert_array_equal(back.points, pts)
    assert not back.points.flags.writeable  # a view on the received bytes, no copy


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"", "not_msgpack"),
        (b"\xc1garbage", "not_msgpack"),
        (msgpack.packb([1, 2, 3]), "no_envelope"),
        (msgpack.packb({"schema": "navpatch.pose", "v": 1, "body": {}}), "wrong_schema"),
        (msgpack.packb({"schema": "navpatch.lidar_scan", "v": 2, "body": {}}), "wrong_version"),
        (msgpack.packb({"schema": "navpatch.lidar_scan", "v": 1, "body": 5}), "bad_body"),
        (msgpack.packb({"schema": "navpatch.lidar_scan", "v": 1, "body": {}}), "invalid"),
    ],
)
def test_bad_payloads_have_reasons(payload, reason):
    with pytest.raises(MessageError) as err:
        decode(payload, LidarScan)
    assert err.value.reason == reason


def test_object_dtype_and_bad_length_are_refused():
    good = msgpack.unpackb(encode(scan(np.zeros((2, 3), np.float32))))
    good["body"]["points"]["__nd__"] = "|O"
    with pytest.raises(MessageError, match="bad_array"):
        decode(msgpack.packb(good), LidarScan)
    good["body"]["points"]["__nd__"] = "<f4"
    good["body"]["points"]["data"] = b"\x00" * 5
    with pytest.raises(MessageError, match="bad_array"):
        decode(msgpack.packb(good), LidarScan)


def test_nan_points_and_stamps_are_invalid():
    pts = np.zeros((2, 3), np.float32)
    raw = msgpack.unpackb(encode(scan(pts)))
    raw["body"]["points"]["data"] = np.array([[np.nan, 0, 0], [0, 0, 0]], np.float32).tobytes()
    with pytest.raises(MessageError, match="NaN"):
        decode(msgpack.packb(raw), LidarScan)
    raw = msgpack.unpackb(encode(scan(pts)))
    raw["body"]["stamp"] = float("inf")
    with pytest.raises(MessageError, match="invalid"):
        decode(msgpack.packb(raw), LidarScan)


def test_costmap_shape_must_match_grid():
    grid = GridSpec("map", 0.05, 0.0, 0.0, 4, 3)
    ok = Costmap(stamp=0, frame_id="map", seq=0, grid=grid, data=np.zeros((3, 4), np.uint8))
    assert decode(encode(ok), Costmap).grid == grid
    raw = msgpack.unpackb(encode(ok))
    raw["body"]["grid"]["width"] = 5
    with pytest.raises(MessageError, match="does not match"):
        decode(msgpack.packb(raw), Costmap)


@pytest.mark.parametrize(
    "field, value, accepted",
    [
        ("resolution_m", 1e300, False),  # overflowed the bridge's float32 MapMetaData.resolution
        ("resolution_m", 2e6, False),
        ("resolution_m", 1e6, True),
        ("origin_x_m", -1e6, True),
        ("origin_x_m", -1.0000001e6, False),
        ("origin_y_m", 3e38, False),
    ],
)
def test_grids_on_the_wire_lie_within_the_map_limit(field, value, accepted):
    # MAP_LIMIT_M = 1e6 m (shared.schemas): a costmap or occupancy grid beyond it is corrupt
    grid = GridSpec("map", 0.05, 0.0, 0.0, 4, 3)
    ok = Costmap(stamp=0, frame_id="map", seq=0, grid=grid, data=np.zeros((3, 4), np.uint8))
    occ = OccupancyGrid(stamp=0, frame_id="map", seq=0, grid=grid, data=np.zeros((3, 4), np.int8))
    for msg in (ok, occ):
        raw = msgpack.unpackb(encode(msg))
        raw["body"]["grid"][field] = value
        if accepted:
            assert getattr(decode(msgpack.packb(raw), type(msg)).grid, field) == value
        else:
            with pytest.raises(MessageError, match="grid"):
                decode(msgpack.packb(raw), type(msg))


def test_mask_packs_bits():
    m = np.zeros((3, 5), bool)
    m[1, 2] = m[2, 4] = True
    mask = Mask.from_array(m)
    assert mask.bits.size == 2  # 15 bits -> 2 bytes
    np.testing.assert_array_equal(mask.to_array(), m)


def test_transform_matrix_round_trip():
    t = Transform.from_xy_yaw(1.0, -2.0, 0.7, z=0.3)
    np.testing.assert_allclose(Transform.from_matrix(t.matrix()).matrix(), t.matrix(), atol=1e-12)
    assert t.yaw == pytest.approx(0.7)


def test_a_translation_beyond_the_map_limit_is_refused():
    """A corrupt pose (here 1e300 m) is refused at the schema: downstream cell indices would
    overflow int64 on it. 1e6 m itself is still a position."""
    pose = Pose(stamp=1.0, frame_id="map", pose=Transform(translation=(1.0e6, -1.0e6, 0.0)))
    raw = msgpack.unpackb(encode(pose))
    raw["body"]["pose"]["translation"][1] = 1e300
    with pytest.raises(MessageError, match="less than or equal to 1000000"):
        decode(msgpack.packb(raw), Pose)


def test_keys_are_built_from_the_robot_id():
    k = Keys("r2")
    assert k.rgb == "navpatch/r2/sensors/rgb"
    assert k.costmap == "navpatch/r2/fusion/costmap"
    assert k.heartbeat("geometry", "1") == "navpatch/r2/health/geometry/1"
    assert (
        len(
            {
                k.rgb,
                k.depth,
                k.lidar,
                k.pose,
                k.proposals,
                k.detections,
                k.observations,
                k.patch_events,
                k.patch_set,
                k.costmap,
                k.occupancy_grid,
            }
        )
        == 11
    )
    with pytest.raises(ValueError):
        Keys("bad/robot")


@pytest.mark.parametrize(
    ("values", "why"),
    [
        (np.full((3, 4), np.nan, np.float32), "NaN"),  # a cast gives 0 or 255 silently
        (np.full((3, 4), 3.7), "non-integer"),
        (np.full((3, 4), 300, np.int32), "out of range"),
        (np.full((3, 4), -1, np.int16), "out of range"),
    ],
)
def test_costmap_cells_a_uint8_cannot_hold_are_refused(values, why):
    grid = GridSpec("map", 0.05, 0.0, 0.0, 4, 3)
    ok = Costmap(stamp=0, frame_id="map", seq=0, grid=grid, data=np.zeros((3, 4), np.uint8))
    raw = msgpack.unpackb(encode(ok))
    raw["body"]["data"] = {"__nd__": values.dtype.str, "shape": [3, 4], "data": values.tobytes()}
    with pytest.raises(MessageError, match=why):
        decode(msgpack.packb(raw), Costmap)
    exact = np.full((3, 4), 254.0)  # integral floats in range still convert
    assert Costmap(stamp=0, frame_id="map", seq=0, grid=grid, data=exact).data.dtype == np.uint8
