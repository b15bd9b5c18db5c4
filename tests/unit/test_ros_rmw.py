"""rmw_zenoh and zenoh-bridge-ros2dds names: data keys, liveliness tokens, QoS, GID, attachment.

The expected strings are rmw_zenoh's own examples (ros2/rmw_zenoh docs/design.md) and the
values its C++ computes: the data key from the type's RIHS01 hash (rosbags' ``hash_rihs01``,
which equals rosidl's), the attachment byte for byte as zenoh-ext serializes it.
"""

from __future__ import annotations

import struct

import pytest
import xxhash
import zenoh.ext
from rosbags.typesys import Stores, get_typestore

from navpatch.ros.ingest import ROLES
from navpatch.ros.rmw import (
    MAP_QOS,
    SENSOR_QOS,
    NodeIdentity,
    Qos,
    TopicNames,
    attachment,
    bridge_key,
    gid,
    parse_attachment,
    topic_key,
)
from navpatch.ros.types import dds_type, type_hash
from navpatch.services.bridge.config import RosConfig

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


def test_data_key_of_interop_example():
    assert topic_key(0, "/map", "nav_msgs/msg/OccupancyGrid") == (
        "0/map/nav_msgs::msg::dds_::OccupancyGrid_/"
        "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7"
    )
    # design.md: namespaced names keep their inner slashes; one leading/trailing slash goes
    assert topic_key(3, "/robot1/chatter/", "std_msgs/msg/String") == (
        f"3/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )
    with pytest.raises(ValueError, match="absolute"):
        topic_key(0, "map", "nav_msgs/msg/OccupancyGrid")


def test_every_topic_key_uses_the_hash_rmw_zenoh_computes():
    """Each output and input topic's key: domain, name, DDS type, rosbags' hash_rihs01."""
    reference = get_typestore(Stores.ROS2_JAZZY)
    cfg = RosConfig()
    topics = {
        cfg.topics.costmap: "nav_msgs/msg/OccupancyGrid",
        cfg.topics.keepout_mask: "nav_msgs/msg/OccupancyGrid",
    }
    topics.update({getattr(cfg.ingest.topics, r): t for r, (t, _) in ROLES.items()})
    names = TopicNames("rmw_zenoh", 7)
    for topic, typename in topics.items():
        if topic is None:
            continue
        expected_hash = reference.hash_rihs01(typename)
        package, _, name = typename.split("/")
        expected = f"7/{topic[1:]}/{package}::msg::dds_::{name}_/{expected_hash}"
        assert names.publish_key(topic, typename) == expected
        assert names.subscribe_key(topic, typename) == expected.rsplit("/", 1)[0] + "/*"
    assert (
        dds_type("map_msgs/msg/OccupancyGridUpdate") == "map_msgs::msg::dds_::OccupancyGridUpdate_"
    )
    assert type_hash("map_msgs/msg/OccupancyGridUpdate").startswith("RIHS01_c4095b0b")


def test_bridge_keys():
    assert bridge_key("/navpatch/costmap") == "navpatch/costmap"
    assert bridge_key("/navpatch/costmap", "/robot1/") == "robot1/navpatch/costmap"
    names = TopicNames("ros2dds", namespace="bot")
    assert names.publish_key("/points", "sensor_msgs/msg/PointCloud2") == "bot/points"
    assert names.subscribe_key("/points", "sensor_msgs/msg/PointCloud2") == "bot/points"
    with pytest.raises(ValueError, match="key format"):
        TopicNames("dds")


def test_qos_chunk():
    assert Qos(depth=7).keyexpr() == "::,7:,:,:,,"  # the talker of design.md
    assert MAP_QOS.keyexpr() == ":1:,1:,:,:,,"  # reliable (default), transient local, depth 1
    assert SENSOR_QOS.keyexpr() == "2::,5:,:,:,,"  # best effort, volatile (default), depth 5
    assert Qos(depth=42).keyexpr() == "::,:,:,:,,"  # all defaults: every component empty


def test_liveliness_tokens_of_design_md():
    listener = NodeIdentity(0, "aac3178e146ba6f1fc6e6a4085e77f21", "listener")
    assert (
        listener.node_token() == "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    )
    talker = NodeIdentity(0, "8b20917502ee955ac4476e0266340d5c", "talker")
    assert talker.entity_token(10, "MP", "/chatter", "std_msgs/msg/String", Qos(depth=7)) == (
        "@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,"
    )


def test_liveliness_token_of_a_namespaced_map_publisher():
    node = NodeIdentity(2, "1f", "navpatch_bridge", "/robot1", nid=3)
    token = node.entity_token(5, "MP", "/navpatch/costmap", "nav_msgs/msg/OccupancyGrid", MAP_QOS)
    parts = token.split("/")
    assert parts[:9] == ["@ros2_lv", "2", "1f", "3", "5", "MP", "%", "%robot1", "navpatch_bridge"]
    assert parts[9:] == [
        "%navpatch%costmap",
        "nav_msgs::msg::dds_::OccupancyGrid_",
        type_hash("nav_msgs/msg/OccupancyGrid"),
        ":1:,1:,:,:,,",
    ]
    with pytest.raises(ValueError, match="MP or MS"):
        node.entity_token(5, "SS", "/x", "std_msgs/msg/String", MAP_QOS)


def test_gid_is_xxh3_128_low_then_high_little_endian():
    key = "@ros2_lv/0/abc/0/1/MP/%/%/n/%t/std_msgs::msg::dds_::String_/h/::,:,:,:,,"
    canonical = xxhash.xxh3_128_digest(key.encode())  # big-endian high64 || low64
    assert gid(key) == canonical[8:][::-1] + canonical[:8][::-1]
    assert len(gid(key)) == 16


def test_attachment_is_zenoh_ext_serialization():
    g = bytes(range(16))
    att = attachment(5, 1_700_000_000_123_456_789, g)
    expected = zenoh.ext.z_serialize(
        (zenoh.ext.Int64(5), zenoh.ext.Int64(1_700_000_000_123_456_789), g)
    ).to_bytes()
    assert att == expected
    assert len(att) == 33 and att[16] == 16
    assert att[:8] == struct.pack("<q", 5)
    assert parse_attachment(att) == (5, 1_700_000_000_123_456_789, g)
    with pytest.raises(ValueError):
        parse_attachment(att[:-1])
    with pytest.raises(ValueError):
        attachment(1, 2, b"short")
