"""The bridge's ROS 2 side over real Zenoh on loopback.

rmw_zenoh format, the bridge as its own process: its liveliness tokens are in the ROS graph, a
subscriber that joins late (an advanced subscriber with history, as rmw_zenoh declares a
transient-local subscription) gets the last full grid and the last update, which together are
the current map (Nav2's StaticLayer subscribes to updates volatile and gets only the grid: see
test_ros_static_layer), and the filter info published at start; every sample carries
rmw_zenoh's attachment with the publisher's GID; sensor topics published the way rmw_zenoh
publishes them come out on the pipeline's keys, and garbage is counted. Humble
(``type_hash: none``): TypeHashNotSupported in keys and tokens, DROP publishers.
zenoh-bridge-ros2dds format: the node in this process, plain keys, no tokens, the late joiner
still served.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time

import numpy as np
import pytest
import yaml
import zenoh
import zenoh.ext
from testkit import matched, poll

from navpatch.launcher import Launcher, free_port
from navpatch.services.bridge.config import BridgeConfig, RosConfig
from navpatch.services.bridge.node import BridgeNode
from navpatch.services.bridge.ros import build
from navpatch.services.bridge.ros.grids import apply_update, grid_from_msg
from navpatch.services.bridge.ros.rmw import gid, parse_attachment, topic_key
from navpatch.services.bridge.ros.types import deserialize, serialize, type_hash
from navpatch.shared.codec import decode, encode
from navpatch.shared.grid import GridSpec
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Costmap, Heartbeat, LidarScan, Pose, RgbImage
from navpatch.shared.zenoh_bus import ZenohBus, ZenohSettings

pytestmark = pytest.mark.integration
K = Keys("robot0")
GRID_T, UPDATE_T = "nav_msgs/msg/OccupancyGrid", "map_msgs/msg/OccupancyGridUpdate"
INFO_T = "nav2_msgs/msg/CostmapFilterInfo"
GRID = GridSpec("map", 0.05, -1.0, -1.0, 60, 40)


def costmap(seq: int, stamp: float, lethal_col: int) -> Costmap:
    data = np.zeros(GRID.shape, np.uint8)
    data[10:14, lethal_col : lethal_col + 3] = 254
    return Costmap(stamp=stamp, frame_id="map", seq=seq, grid=GRID, data=data)


class Late:
    """A late-joining transient-local subscriber (what rmw_zenoh declares for such a topic)."""

    def __init__(self, session, key: str):
        self.samples: list[tuple[str, bytes, bytes | None]] = []
        self._lock = threading.Lock()
        history = zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1)
        self.sub = zenoh.ext.declare_advanced_subscriber(session, key, self._on, history=history)

    def _on(self, s) -> None:
        att = s.attachment.to_bytes() if s.attachment is not None else None
        with self._lock:
            self.samples.append((str(s.key_expr), s.payload.to_bytes(), att))

    def wait(self, n: int = 1, timeout_s: float = 10.0) -> list:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if len(self.samples) >= n:
                    return list(self.samples)
            time.sleep(0.02)
        raise TimeoutError(f"{len(self.samples)} of {n} samples")


def _client(endpoint: str) -> zenoh.Config:
    return ZenohSettings(mode="client", connect=[endpoint]).to_zenoh()


def test_rmw_zenoh_bridge_process_serves_late_joiners_tokens_and_ingest(tmp_path, synthetic):
    f = synthetic[3][0]
    cfg = {"bridge": {"ros": {"keepout": True, "full_grid_period_s": 100.0,
                              "ingest": {"enabled": True}}}}  # fmt: skip
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    env = {"NAVPATCH_SERVICE__HEARTBEAT_PERIOD_S": "0.2"}

    async def navpatch_side(up: Launcher, ros: zenoh.Session):
        bus = ZenohBus(up.client_settings())
        got: dict[str, list] = {}
        beats: list[Heartbeat] = []
        for key in (K.pose, K.lidar, K.rgb):
            bus.subscribe(key, lambda k, p: got.setdefault(k, []).append(p), capacity=100)
        bus.subscribe(K.heartbeat("bridge"), lambda k, p: beats.append(decode(p, Heartbeat)))
        try:
            pub = bus.publisher(K.costmap, block_on_congestion=True)
            await matched(bus.session, [K.costmap])  # the bridge's subscriber
            for seq, col in enumerate((5, 20, 22)):
                pub.put(encode(costmap(seq, 1.0 + 0.2 * seq, col)))
                await asyncio.sleep(0.15)  # latest-only input: one at a time
            await asyncio.sleep(0.3)
            _publish_sensors(ros, f)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and len(got.get(K.rgb, [])) < 1:
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.5)  # two more heartbeats
        finally:
            await bus.close()
        return got, beats

    with Launcher(config_path=str(tmp_path / "c.yaml"), services=["bridge"], extra_env=env) as up:
        up.wait_ready(60)
        ros = zenoh.open(_client(up.endpoint))
        try:
            got, beats = asyncio.run(navpatch_side(up, ros))
            time.sleep(0.3)
            tokens = [str(r.ok.key_expr) for r in ros.liveliness().get("@ros2_lv/0/**") if r.ok]
            grid_key = topic_key(0, "/navpatch/costmap", GRID_T)
            late_grid = Late(ros, grid_key)
            late_update = Late(ros, topic_key(0, "/navpatch/costmap_updates", UPDATE_T))
            late_info = Late(ros, topic_key(0, "/navpatch/costmap_filter_info", INFO_T))
            grids_ = late_grid.wait(1)
            updates = late_update.wait(1)
            infos = late_info.wait(1)
            time.sleep(0.5)  # a cache of 1: nothing more comes
            assert len(late_grid.samples) == 1 and len(late_update.samples) == 1
            for late in (late_grid, late_update, late_info):
                late.sub.undeclare()
        finally:
            ros.close()
        assert up.check() == []

    # the ROS graph: node, publishers and subscriptions of one session
    node = [t for t in tokens if "/NN/" in t]
    assert len(node) == 1 and node[0].endswith("/NN/%/%/navpatch_bridge")
    zid = node[0].split("/")[2]
    mp = {t.split("/")[9]: t for t in tokens if "/MP/" in t}
    assert set(mp) >= {"%navpatch%costmap", "%navpatch%costmap_updates", "%navpatch%keepout_mask",
                       "%navpatch%costmap_filter_info"}  # fmt: skip
    grid_token = mp["%navpatch%costmap"]
    assert grid_token.split("/")[2] == zid
    assert grid_token.endswith(
        f"/MP/%/%/navpatch_bridge/%navpatch%costmap/nav_msgs::msg::dds_::OccupancyGrid_/"
        f"{type_hash(GRID_T)}/:1:,1:,:,:,,"
    )
    ms = {t.split("/")[9] for t in tokens if "/MS/" in t}
    assert {"%points", "%tf", "%tf_static", "%camera%color%image_raw"} <= ms

    # a transient-local late joiner: the last full grid plus the last update is the map
    key, payload, att = grids_[-1]
    assert key == grid_key
    seq, stamp_ns, source_gid = parse_attachment(att)
    assert seq == 1 and abs(stamp_ns - time.time_ns()) < 120e9
    assert source_gid == gid(grid_token)
    _, full = grid_from_msg(deserialize(payload, GRID_T))
    update = deserialize(updates[-1][1], UPDATE_T)
    assert parse_attachment(updates[-1][2])[0] == 2  # the second update of that publisher
    current = apply_update(full, update)
    expected = np.zeros(GRID.shape, np.int8)
    expected[10:14, 22:25] = 100
    assert np.array_equal(current, expected)
    info = deserialize(infos[-1][1], INFO_T)
    assert info.filter_mask_topic == "/navpatch/keepout_mask" and info.type == 0

    # sensors in: the pipeline's messages, frames resolved; garbage counted
    pose = decode(got[K.pose][0], Pose)
    assert pose.pose == f.pose.pose
    scan = decode(got[K.lidar][0], LidarScan)
    assert scan.extrinsic == f.lidar.extrinsic and np.array_equal(scan.points, f.lidar.points)
    rgb = decode(got[K.rgb][0], RgbImage)
    assert rgb.seq == 0 and np.array_equal(rgb.image, f.rgb.image)
    counters = beats[-1].counters
    assert counters["rejected.bad_cdr"] == 1 and counters.get("errors", 0) == 0


def _publish_sensors(ros: zenoh.Session, f) -> None:
    """The robot side, as rmw_zenoh publishes: CDR, attachment; /tf_static transient-local."""
    from navpatch.services.bridge.ros.rmw import attachment

    g = bytes(range(16))

    def put(pub, typename, msg, seq):
        pub.put(serialize(msg, typename), attachment=attachment(seq, time.time_ns(), g))

    static = build.tf_message([("base_link", f.lidar.frame_id, 0.0, f.lidar.extrinsic),
                               ("base_link", f.rgb.frame_id, 0.0, f.rgb.extrinsic)])  # fmt: skip
    tf_static = zenoh.ext.declare_advanced_publisher(
        ros, topic_key(0, "/tf_static", "tf2_msgs/msg/TFMessage"),
        cache=zenoh.ext.CacheConfig(1), publisher_detection=True,
        sample_miss_detection=zenoh.ext.MissDetectionConfig(sporadic_heartbeat=1.0),
    )  # fmt: skip
    put(tf_static, "tf2_msgs/msg/TFMessage", static, 1)
    sends = [
        ("/tf", "tf2_msgs/msg/TFMessage",
         build.tf_message([("map", "base_link", f.stamp, f.pose.pose)])),
        ("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo",
         build.camera_info(f.rgb.intrinsics, f.stamp, f.rgb.frame_id)),
        ("/points", "sensor_msgs/msg/PointCloud2", build.pointcloud2(f.lidar)),
        ("/camera/color/image_raw", "sensor_msgs/msg/Image", build.color_image(f.rgb)),
    ]  # fmt: skip
    time.sleep(0.3)
    for topic, typename, msg in sends:
        pub = ros.declare_publisher(topic_key(0, topic, typename),
                                    congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
        assert poll(lambda p=pub: p.matching_status.matching, 10.0), topic  # the bridge's input
        if topic == "/camera/color/image_raw":
            pub.put(b"\x00\x01\x00\x00garbage")  # refused, counted, the next one still flows
            time.sleep(0.1)
        put(pub, typename, msg, 1)
        time.sleep(0.1)
        pub.undeclare()
    tf_static.undeclare()


def test_ros2dds_keys_over_zenoh_without_tokens():
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    config = BridgeConfig(ros=RosConfig(key_format="ros2dds", full_grid_period_s=100.0))

    async def go():
        router = ZenohBus(ZenohSettings(mode="router", connect=[], listen=[endpoint]))
        client = ZenohBus(ZenohSettings(mode="client", connect=[endpoint]))
        node = BridgeNode(client, K, config)
        try:
            await node.start()
            pub = router.publisher(K.costmap, block_on_congestion=True)
            await matched(router.session, [K.costmap])  # the bridge's subscriber
            pub.put(encode(costmap(0, 1.0, 5)))
            await asyncio.sleep(0.4)
            late = Late(router.session, "navpatch/costmap")
            samples = await asyncio.to_thread(late.wait, 1)
            tokens = [r.ok for r in router.session.liveliness().get("@ros2_lv/**") if r.ok]
            late.sub.undeclare()
            return samples, tokens
        finally:
            await node.on_stop()
            await client.close()
            await router.close()

    samples, tokens = asyncio.run(go())
    key, payload, att = samples[0]
    assert key == "navpatch/costmap" and att is None  # the bridge's plain CDR, no attachment
    _, data = grid_from_msg(deserialize(payload, GRID_T))
    assert (data == 100).sum() == 12
    assert tokens == []
    assert json.dumps(config.ros.model_dump())  # the section serializes (effective config)


def test_humble_type_hash_in_keys_and_tokens_and_rmw_zenoh_publisher_qos():
    """type_hash: none, as Humble's rmw_zenoh: TypeHashNotSupported in every data key and token
    the bridge declares, inputs matched on that key only; publishers DROP (KEEP_LAST)."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    ingest = {"enabled": True, "pose_source": "odometry"}
    config = BridgeConfig(ros={"type_hash": "none", "full_grid_period_s": 100.0,
                               "ingest": ingest})  # fmt: skip
    humble_grid = "0/navpatch/costmap/nav_msgs::msg::dds_::OccupancyGrid_/TypeHashNotSupported"
    odom = "0/odom/nav_msgs::msg::dds_::Odometry_/"

    async def go():
        router = ZenohBus(ZenohSettings(mode="router", connect=[], listen=[endpoint]))
        client = ZenohBus(ZenohSettings(mode="client", connect=[endpoint]))
        node = BridgeNode(client, K, config)
        try:
            await node.start()
            pub = router.publisher(K.costmap, block_on_congestion=True)
            await matched(router.session, [K.costmap, odom + "TypeHashNotSupported"])
            pub.put(encode(costmap(0, 1.0, 5)))
            for hash_ in ("TypeHashNotSupported", type_hash("nav_msgs/msg/Odometry")):
                router.session.put(odom + hash_, b"\x00\x01\x00\x00garbage")
            await asyncio.sleep(0.4)
            late = Late(router.session, humble_grid)
            samples = await asyncio.to_thread(late.wait, 1)
            tokens = [str(r.ok.key_expr) for r in router.session.liveliness().get("@ros2_lv/**")
                      if r.ok]  # fmt: skip
            late.sub.undeclare()
            ccs = {w: p._pub.congestion_control for w, p in node.ros_out.items()}
            return samples, tokens, ccs, dict(node.counters)
        finally:
            await node.on_stop()
            await client.close()
            await router.close()

    samples, tokens, ccs, counters = asyncio.run(go())
    assert samples[0][0] == humble_grid
    assert parse_attachment(samples[0][2])[0] == 1
    entities = [t for t in tokens if "/MP/" in t or "/MS/" in t]
    assert entities and all(t.split("/")[11] == "TypeHashNotSupported" for t in entities)
    assert not any("RIHS01" in t for t in tokens)
    grid_token = next(t for t in entities if "/MP/" in t and "%navpatch%costmap/" in t)
    assert grid_token.endswith(
        "/navpatch_bridge/%navpatch%costmap/nav_msgs::msg::dds_::OccupancyGrid_/"
        "TypeHashNotSupported/:1:,1:,:,:,,"
    )
    assert parse_attachment(samples[0][2])[2] == gid(grid_token)
    assert ccs and all(cc == zenoh.CongestionControl.DROP for cc in ccs.values())
    assert counters["rejected"] == counters["rejected.bad_cdr"] == 1  # the Humble key only
