"""rmw_zenoh and zenoh-bridge-ros2dds names against upstream, not against ourselves.

Every expected string and byte below is a literal, worked out from rmw_zenoh's own text:

* data keys and liveliness tokens: the examples of ros2/rmw_zenoh ``docs/design.md`` and the
  rules of ``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp`` (``TopicInfo``, ``Entity``,
  ``qos_to_keyexpr`` against ``qos.cpp``'s defaults: RELIABLE, VOLATILE, KEEP_LAST, depth 42);
  Humble's ``TypeHashNotSupported`` from the humble release's ``rmw_publisher_data.cpp`` and
  ``rmw_subscription_data.cpp`` (ros2-gbp/rmw_zenoh-release, release/humble/rmw_zenoh_cpp 0.1.9);
* RIHS01 hashes: design.md's (std_msgs/String) and rosidl's generated ones (test_ros_types);
* GIDs: printed by rmw_zenoh's own ``simplified_xxhash3.cpp`` compiled with the two ``memcpy``
  of ``Entity::Entity`` (low64 then high64, little-endian host), not by xxhash or our code;
* the attachment: design.md's layout written out byte by byte.

A second check beside the literals: zenoh-ext's own serializer and the python xxhash package.
"""

from __future__ import annotations

import pytest
import xxhash
import zenoh.ext

from navpatch.services.bridge.ros.rmw import (
    MAP_QOS,
    SENSOR_QOS,
    TF_QOS,
    NodeIdentity,
    Qos,
    TopicNames,
    attachment,
    bridge_key,
    gid,
    parse_attachment,
    topic_key,
)

STRING = "std_msgs/msg/String"
GRID = "nav_msgs/msg/OccupancyGrid"
UPDATE = "map_msgs/msg/OccupancyGridUpdate"
INFO = "nav2_msgs/msg/CostmapFilterInfo"
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
GRID_HASH = "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7"
UPDATE_HASH = "RIHS01_c4095b0be2e4363f8978a1570e0293ee093436f1e1c61d99b48502ac317025e8"
INFO_HASH = "RIHS01_61ce391bf7690f76a331c01c9d5ce8ca71e6c99273b9fb75e48380f05c6dfdc8"

TALKER_ZID = "8b20917502ee955ac4476e0266340d5c"
LISTENER_ZID = "aac3178e146ba6f1fc6e6a4085e77f21"
TALKER_TOKEN = (  # design.md, verbatim
    "@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
    "std_msgs::msg::dds_::String_/"
    "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
)
TALKER_TOKEN_HUMBLE = (
    "@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
    "std_msgs::msg::dds_::String_/TypeHashNotSupported/::,7:,:,:,,"
)
MAP_TOKEN = (  # reliable (default: empty), transient local 1, keep last (empty), depth 1
    "@ros2_lv/0/1f/0/1/MP/%/%/navpatch_bridge/%navpatch%costmap/"
    "nav_msgs::msg::dds_::OccupancyGrid_/"
    "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7/:1:,1:,:,:,,"
)
MAP_TOKEN_HUMBLE = (
    "@ros2_lv/0/1f/0/1/MP/%/%/navpatch_bridge/%navpatch%costmap/"
    "nav_msgs::msg::dds_::OccupancyGrid_/TypeHashNotSupported/:1:,1:,:,:,,"
)
GIDS = {  # rmw_zenoh's simplified_XXH3_128bits, low64 || high64 as Entity lays them out
    TALKER_TOKEN: "eb85fa883b7846dc448a4501890ad062",
    TALKER_TOKEN_HUMBLE: "e857e03457b3c9edd3639c29337e669a",
    MAP_TOKEN: "fb45932b5c3f19f06a2db46cab085fec",
    MAP_TOKEN_HUMBLE: "10b71a93ec39a1cf527134cd6b1de791",
    "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener": (
        "5bd72f4daf53c0bb00c7394e7fc19547"
    ),
}


def test_data_keys_of_design_md():
    assert (
        topic_key(0, "/chatter", STRING) == f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )
    assert topic_key(0, "/robot1/chatter", STRING) == (
        f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )
    # liveliness_utils.cpp strip_slashes: one leading and one trailing slash go
    assert topic_key(3, "/robot1/chatter/", STRING) == (
        f"3/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )
    with pytest.raises(ValueError, match="absolute"):
        topic_key(0, "map", GRID)


def test_navpatch_output_keys_written_out():
    rihs, humble = TopicNames("rmw_zenoh", 7), TopicNames("rmw_zenoh", 7, type_hash="none")
    expected = {
        ("/navpatch/costmap", GRID): "7/navpatch/costmap/nav_msgs::msg::dds_::OccupancyGrid_/",
        ("/navpatch/costmap_updates", UPDATE): (
            "7/navpatch/costmap_updates/map_msgs::msg::dds_::OccupancyGridUpdate_/"
        ),
        ("/navpatch/keepout_mask", GRID): (
            "7/navpatch/keepout_mask/nav_msgs::msg::dds_::OccupancyGrid_/"
        ),
        ("/navpatch/costmap_filter_info", INFO): (
            "7/navpatch/costmap_filter_info/nav2_msgs::msg::dds_::CostmapFilterInfo_/"
        ),
    }
    hashes = {GRID: GRID_HASH, UPDATE: UPDATE_HASH, INFO: INFO_HASH}
    for (topic, typename), prefix in expected.items():
        assert rihs.publish_key(topic, typename) == prefix + hashes[typename]
        assert humble.publish_key(topic, typename) == prefix + "TypeHashNotSupported"


def test_input_keys_any_hash_or_exactly_humbles():
    rihs, humble = TopicNames("rmw_zenoh"), TopicNames("rmw_zenoh", type_hash="none")
    image = "sensor_msgs/msg/Image"
    assert rihs.subscribe_key("/camera/color/image_raw", image) == (
        "0/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/*"
    )
    assert humble.subscribe_key("/camera/color/image_raw", image) == (
        "0/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/TypeHashNotSupported"
    )
    with pytest.raises(ValueError, match="type hash mode"):
        TopicNames("rmw_zenoh", type_hash="rihs02")


def test_bridge_keys():
    assert bridge_key("/navpatch/costmap") == "navpatch/costmap"
    assert bridge_key("/navpatch/costmap", "/robot1/") == "robot1/navpatch/costmap"
    names = TopicNames("ros2dds", namespace="bot", type_hash="none")  # no hash in these keys
    assert names.publish_key("/points", "sensor_msgs/msg/PointCloud2") == "bot/points"
    assert names.subscribe_key("/points", "sensor_msgs/msg/PointCloud2") == "bot/points"
    with pytest.raises(ValueError, match="key format"):
        TopicNames("dds")


def test_qos_chunk():
    assert Qos(depth=7).keyexpr() == "::,7:,:,:,,"  # the talker of design.md
    assert Qos(depth=10).keyexpr() == "::,10:,:,:,,"  # the listener of design.md
    assert MAP_QOS.keyexpr() == ":1:,1:,:,:,,"  # reliable (default), transient local, depth 1
    assert SENSOR_QOS.keyexpr() == "2::,5:,:,:,,"  # best effort, volatile (default), depth 5
    assert Qos(depth=42).keyexpr() == "::,:,:,:,,"  # all defaults: every component empty
    assert Qos(keep_all=True, depth=42).keyexpr() == "::2,:,:,:,,"  # KEEP_ALL is 2


def test_publisher_qos_like_rmw_publisher_data():
    """BLOCK only for RELIABLE + KEEP_ALL; sporadic heartbeat 500 ms for reliable TL only."""
    assert not MAP_QOS.blocks and not TF_QOS.blocks and not SENSOR_QOS.blocks
    assert Qos(reliable=True, keep_all=True).blocks
    assert not Qos(reliable=False, keep_all=True).blocks
    assert MAP_QOS.heartbeat_s == 0.5
    assert TF_QOS.heartbeat_s is None and SENSOR_QOS.heartbeat_s is None
    assert Qos(reliable=False, transient_local=True).heartbeat_s is None


def test_liveliness_tokens_of_design_md():
    listener = NodeIdentity(0, LISTENER_ZID, "listener")
    assert (
        listener.node_token() == "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    )
    assert listener.entity_token(10, "MS", "/chatter", STRING, Qos(depth=10)) == (
        "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
        "std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,"
    )
    talker = NodeIdentity(0, TALKER_ZID, "talker")
    assert talker.entity_token(10, "MP", "/chatter", STRING, Qos(depth=7)) == TALKER_TOKEN
    humble = NodeIdentity(0, TALKER_ZID, "talker", type_hash="none")
    assert humble.entity_token(10, "MP", "/chatter", STRING, Qos(depth=7)) == TALKER_TOKEN_HUMBLE
    assert humble.node_token() == talker.node_token()  # a node token holds no hash


def test_liveliness_tokens_of_the_map_publisher():
    node = NodeIdentity(0, "1f", "navpatch_bridge")
    assert node.entity_token(1, "MP", "/navpatch/costmap", GRID, MAP_QOS) == MAP_TOKEN
    humble = NodeIdentity(0, "1f", "navpatch_bridge", type_hash="none")
    assert humble.entity_token(1, "MP", "/navpatch/costmap", GRID, MAP_QOS) == MAP_TOKEN_HUMBLE
    # the TFMessage hash as public rmw_zenoh-compatible clients write it in their /tf tokens
    namespaced = NodeIdentity(2, "1f", "navpatch_bridge", "/robot1", nid=3)
    assert namespaced.entity_token(5, "MS", "/tf", "tf2_msgs/msg/TFMessage", TF_QOS) == (
        "@ros2_lv/2/1f/3/5/MS/%/%robot1/navpatch_bridge/%tf/tf2_msgs::msg::dds_::TFMessage_/"
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087/::,100:,:,:,,"
    )
    with pytest.raises(ValueError, match="MP or MS"):
        node.entity_token(5, "SS", "/x", STRING, MAP_QOS)


@pytest.mark.parametrize("token", sorted(GIDS))
def test_gid_is_what_rmw_zenohs_own_xxh3_gives(token):
    assert gid(token).hex() == GIDS[token]
    # second check: the xxhash package's XXH3-128 (canonical form: high64 || low64, big-endian)
    canonical = xxhash.xxh3_128_digest(token.encode())
    assert bytes.fromhex(GIDS[token]) == canonical[8:][::-1] + canonical[:8][::-1]


def test_attachment_byte_for_byte():
    g = bytes.fromhex(GIDS[TALKER_TOKEN])
    att = attachment(5, 1_700_000_000_123_456_789, g)
    expected = bytes.fromhex(
        "0500000000000000"  # int64 sequence number 5, little-endian
        "15cd853dfe9c9717"  # int64 1_700_000_000_123_456_789 ns, little-endian
        "10"  # GID length 16
        "eb85fa883b7846dc448a4501890ad062"  # the talker's GID
    )
    assert att == expected and len(att) == 33
    # second check: zenoh-ext's serializer, which rmw_zenoh's AttachmentData uses
    ext = zenoh.ext.z_serialize((zenoh.ext.Int64(5), zenoh.ext.Int64(1_700_000_000_123_456_789), g))
    assert ext.to_bytes() == expected
    assert parse_attachment(expected) == (5, 1_700_000_000_123_456_789, g)
    with pytest.raises(ValueError):
        parse_attachment(expected[:-1])
    with pytest.raises(ValueError):
        attachment(1, 2, b"short")
