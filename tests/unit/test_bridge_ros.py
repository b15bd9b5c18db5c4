"""The bridge node's ROS side on the in-process bus: full grids then update windows on rmw_zenoh
or zenoh-bridge-ros2dds keys, the keepout mask and its filter info, sensor topics ingested onto
the pipeline's keys, and bad ROS payloads counted with their reason while good ones flow."""

from __future__ import annotations

import asyncio

import numpy as np

from navpatch.services.bridge.config import BridgeConfig, RosConfig, RosIngestConfig
from navpatch.services.bridge.node import BridgeNode
from navpatch.services.bridge.ros import build
from navpatch.services.bridge.ros.grids import apply_update, grid_from_msg
from navpatch.services.bridge.ros.rmw import topic_key
from navpatch.services.bridge.ros.types import deserialize, serialize
from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import decode, encode
from navpatch.shared.grid import GridSpec, Region
from navpatch.shared.keys import Keys
from navpatch.shared.messages import (
    Costmap,
    DepthImage,
    LidarScan,
    OccupancyGrid,
    Patch,
    PatchSet,
    Pose,
    RegionMsg,
    RgbImage,
)

K = Keys("robot0")
GRID_T, UPDATE_T = "nav_msgs/msg/OccupancyGrid", "map_msgs/msg/OccupancyGridUpdate"
INFO_T = "nav2_msgs/msg/CostmapFilterInfo"
GRID = GridSpec("map", 0.05, 0.0, 0.0, 20, 10)


def costmap(seq: int, stamp: float, lethal=()) -> Costmap:
    data = np.zeros(GRID.shape, np.uint8)
    for r, c in lethal:
        data[r, c] = 254
    return Costmap(stamp=stamp, frame_id="map", seq=seq, grid=GRID, data=data)


class Harness:
    def __init__(self, config: BridgeConfig):
        self.bus = InprocBus()
        self.node = BridgeNode(self.bus, K, config)
        self.out: dict[str, list[bytes]] = {}

    async def __aenter__(self):
        self.bus.subscribe("**", self._tap, capacity=100_000)
        await self.node.start()
        await self.bus.drain()
        return self

    async def __aexit__(self, *exc):
        await self.node.on_stop()
        await self.bus.close()

    def _tap(self, key, payload):
        self.out.setdefault(key, []).append(payload)

    async def put(self, key: str, payload: bytes) -> None:
        self.bus.publisher(key).put(payload)
        await self.bus.drain()


def test_full_grid_then_updates_and_the_keepout_mask_on_rmw_zenoh_keys():
    cfg = BridgeConfig(ros=RosConfig(keepout=True, full_grid_period_s=100.0))
    grid_key = topic_key(0, "/navpatch/costmap", GRID_T)
    update_key = topic_key(0, "/navpatch/costmap_updates", UPDATE_T)
    mask_key = topic_key(0, "/navpatch/keepout_mask", GRID_T)
    info_key = topic_key(0, "/navpatch/costmap_filter_info", INFO_T)

    async def go():
        async with Harness(cfg) as h:
            info = deserialize(h.out[info_key][0], INFO_T)  # sent at start
            assert (info.type, info.base, info.multiplier) == (0, 0.0, 1.0)
            assert info.filter_mask_topic == "/navpatch/keepout_mask"
            await h.put(K.costmap, encode(costmap(0, 1.0)))
            await h.put(K.costmap, encode(costmap(1, 1.2, lethal=[(3, 4), (5, 6)])))
            await h.put(K.costmap, encode(costmap(2, 1.4, lethal=[(3, 4), (5, 6)])))
            region = RegionMsg.from_region(Region.from_cells(np.array([[7, 2]]), 0.05, "map"))
            patch = Patch(instance_id=1, category="cable", action="ADD", region=region,
                          anchor_xy=(0.37, 0.12), committed_at=1.0, updated_at=1.4,
                          expires_at=21.4)  # fmt: skip
            ps = PatchSet(stamp=1.4, frame_id="map", seq=3, strategy="navpatch", patches=[patch])
            await h.put(K.patch_set, encode(ps))
            await h.put(K.patch_set, encode(ps.model_copy(update={"stamp": 1.6, "seq": 4})))
            return h.out, h.node.counters

    out, counters = asyncio.run(go())
    assert len(out[K.occupancy_grid]) == 3  # the navpatch grid of every costmap, as before
    assert decode(out[K.occupancy_grid][1], OccupancyGrid).data[3, 4] == 100
    # third costmap, no change but within update_repeat_s of the full grid: the update again
    assert len(out[grid_key]) == 1 and len(out[update_key]) == 2
    _, full = grid_from_msg(deserialize(out[grid_key][0], GRID_T))
    update, again = (deserialize(raw, UPDATE_T) for raw in out[update_key])
    assert (update.x, update.y, update.width, update.height) == (4, 3, 3, 3)
    assert (again.x, again.y, again.width, again.height) == (4, 3, 3, 3)
    assert np.array_equal(again.data, update.data)
    rebuilt = apply_update(full, update)
    assert rebuilt[3, 4] == rebuilt[5, 6] == 100 and (rebuilt != 0).sum() == 2
    assert len(out[mask_key]) == 1  # the same mask twice: sent once
    _, mask = grid_from_msg(deserialize(out[mask_key][0], GRID_T))
    assert mask[2, 7] == 100 and (mask == -1).sum() == mask.size - 1
    assert counters["ros.grid"] == 1 and counters["ros.update"] == 2 and counters["ros.mask"] == 1
    assert counters["ros.update_repeat"] == 1


def test_ros2dds_keys_and_no_ros_side_when_disabled():
    async def go(cfg):
        async with Harness(cfg) as h:
            await h.put(K.costmap, encode(costmap(0, 1.0)))
            return h.out

    out = asyncio.run(go(BridgeConfig(ros=RosConfig(key_format="ros2dds", namespace="bot"))))
    assert deserialize(out["bot/navpatch/costmap"][0], GRID_T).info.width == 20
    out = asyncio.run(go(BridgeConfig(ros=RosConfig(enabled=False))))
    assert set(out) == {K.costmap, K.occupancy_grid}  # the input and the navpatch grid only


def test_ingest_through_the_node_counts_bad_payloads_and_keeps_going(synthetic):
    f = synthetic[3][0]
    cfg = BridgeConfig(ros=RosConfig(enabled=False, ingest=RosIngestConfig(enabled=True)))

    def key(topic, typename):  # a Humble robot: the hash chunk is not RIHS01
        return f"0/{topic[1:]}/{typename.replace('/msg/', '::msg::dds_::')}_/TypeHashNotSupported"

    static = build.tf_message([("base_link", f.lidar.frame_id, 0.0, f.lidar.extrinsic),
                               ("base_link", f.rgb.frame_id, 0.0, f.rgb.extrinsic)])  # fmt: skip
    sends = [
        ("/tf_static", "tf2_msgs/msg/TFMessage", static),
        ("/tf", "tf2_msgs/msg/TFMessage",
         build.tf_message([("map", "base_link", f.stamp, f.pose.pose)])),
        ("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo",
         build.camera_info(f.rgb.intrinsics, f.stamp, f.rgb.frame_id)),
        ("/points", "sensor_msgs/msg/PointCloud2", build.pointcloud2(f.lidar)),
        ("/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image",
         build.depth_image(f.depth, "16UC1")),
        ("/camera/color/image_raw", "sensor_msgs/msg/Image", build.color_image(f.rgb)),
    ]  # fmt: skip

    async def go():
        async with Harness(cfg) as h:
            image_key = key("/camera/color/image_raw", "sensor_msgs/msg/Image")
            raw_image = serialize(sends[-1][2], "sensor_msgs/msg/Image")
            await h.put(image_key, raw_image)  # before camera info and TF: refused
            await h.put(image_key, b"\x00\x01\x00\x00" + bytes(10))  # garbage CDR
            await h.put(image_key, raw_image[:-7])  # truncated
            for topic, typename, msg in sends:
                await h.put(key(topic, typename), serialize(msg, typename))
            return h.out, h.node.counters

    out, c = asyncio.run(go())
    assert c["rejected.no_camera_info"] == 1 and c["rejected.bad_cdr"] == 2
    assert c["rejected"] == 3 and c["errors"] == 0 and c["processed"] == len(sends)
    pose = decode(out[K.pose][0], Pose)
    assert pose.pose == f.pose.pose and len(out[K.pose]) == 1  # once for the shared stamp
    scan = decode(out[K.lidar][0], LidarScan)
    assert np.array_equal(scan.points, f.lidar.points) and scan.extrinsic == f.lidar.extrinsic
    depth = decode(out[K.depth][0], DepthImage)
    assert np.allclose(depth.depth_m, f.depth.depth_m, atol=5e-4)  # millimetres
    rgb = decode(out[K.rgb][0], RgbImage)
    assert rgb.seq == 0 and np.array_equal(rgb.image, f.rgb.image)


def test_stamps_past_ros_time_are_refused_and_counted():
    # builtin_interfaces/Time.sec is an int32: a costmap stamped 2**31 s (valid on the bus:
    # finite, >= 0) cannot go to ROS; it is rejected with its reason, the next one still flows
    cfg = BridgeConfig(ros=RosConfig(keepout=False))
    grid_key = topic_key(0, "/navpatch/costmap", GRID_T)

    async def go():
        async with Harness(cfg) as h:
            await h.put(K.costmap, encode(costmap(0, 2.0**31)))
            await h.put(K.costmap, encode(costmap(1, 2.0**31 - 1.0)))
            c = h.node.counters
            assert c["rejected"] == 1 and c["errors"] == 0
            assert c["rejected.stamp_beyond_ros_time"] == 1
            (sent,) = h.out[grid_key]
            assert deserialize(sent, GRID_T).header.stamp.sec == 2**31 - 1

    asyncio.run(go())
