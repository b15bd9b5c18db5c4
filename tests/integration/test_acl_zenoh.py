"""The routers' access control as zenoh enforces it: both deploy/zenoh configurations loaded
into real routers (zenoh-python in router mode runs zenoh's own ACL interceptor, the code zenohd
runs), the edge linked to the robot over mutual TLS, one session per user of each dictionary.

Every user tries every operation the deployment uses on every kind of key, all at once, and the
tests compare what a monitor received with the table below (who may write what), not with a
re-implementation of the matcher: put and delete, query and reply (a ROS service, the zenoh-ext
advanced publishers' caches that late joiners query), liveliness tokens, on NavPatch keys, ROS
keys, ``@ros2_lv/**`` graph tokens and ``.../@adv/...`` cache keys (``**`` never matches a chunk
that starts with ``@``, so those need rules of their own).
"""

import contextlib
import json
import threading
import time

import pytest
import zenoh
import zenoh.ext
from deploy_helpers import load_compose, make_certs, make_secrets, router_for

from navpatch.launcher import free_port
from navpatch.shared.keys import Keys

pytestmark = pytest.mark.integration
K = Keys("robot0")
ROBOT_USERS = ("sensors", "geometry", "patches", "fusion", "bridge", "ros", "monitor")
EDGE_USERS = ("vlm", "grounding")
USERS = ROBOT_USERS + EDGE_USERS
RMW_COSTMAP = "0/navpatch/costmap/nav_msgs::msg::dds_::OccupancyGrid_/RIHS01_8d34"
RMW_MAP = "0/map/nav_msgs::msg::dds_::OccupancyGrid_/RIHS01_8d34"
RMW_TF_STATIC = "0/tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369"
ADV = "@adv/pub/1234abcd/1/_"  # an advanced publisher's heartbeat / token suffix

# key -> the users whose put and delete on it the robot router delivers
WRITERS = {
    K.proposals: {"vlm"},
    K.detections: {"grounding"},
    K.observations: {"geometry"},
    K.patch_events: {"patches"},
    K.patch_set: {"patches"},
    K.costmap: {"fusion"},
    K.occupancy_grid: {"bridge"},
    K.rgb: {"sensors", "bridge"},
    K.heartbeat("fusion", "0"): {"fusion"},
    K.heartbeat("grounding", "w1"): {"grounding"},
    RMW_COSTMAP: {"bridge"},  # the corrected costmap as rmw_zenoh's ROS topic
    "navpatch/costmap": {"bridge"},  # ... as zenoh-bridge-ros2dds's
    f"{RMW_COSTMAP}/{ADV}": {"bridge"},  # its cache's miss-detection heartbeat
    RMW_MAP: {"ros"},  # any ROS topic outside NavPatch's
    f"{RMW_MAP}/{ADV}": {"ros"},
    "navpatch/robot0/fusion/costmap/extra": set(),
    f"{K.costmap}/{ADV}": set(),  # nobody fakes a cache of a NavPatch key
}
# what the robot link may bring into the edge router
EDGE_WRITERS = {
    K.rgb: {"sensors", "bridge"},
    K.heartbeat("fusion", "0"): {"fusion"},
    K.costmap: set(),
    K.patch_set: set(),
    K.proposals: {"vlm"},
    K.detections: {"grounding"},
}
# liveliness token key ("{u}": the declaring user's name in a free chunk) -> the users whose
# token the robot router shows
TOKENS = {
    K.key("alive", "fusion", "{u}"): {"fusion"},
    K.key("alive", "patches", "{u}"): {"patches"},
    K.key("alive", "grounding", "{u}"): {"grounding"},
    K.key("alive", "vlm", "{u}"): {"vlm"},
    "@ros2_lv/0/aa/0/0/NN/%/%/{u}": {"ros", "bridge"},  # rmw_zenoh's graph
    f"{RMW_COSTMAP}/@adv/pub/{{u}}/1/_": {"bridge"},  # publisher detection of the bridge's cache
    f"{RMW_MAP}/@adv/pub/{{u}}/1/_": {"ros"},
    f"{K.costmap}/@adv/pub/{{u}}/1/_": set(),
}


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    """Both routers linked over mTLS, a session per user (robot users on the robot router, vlm
    and grounding on the edge's) and a monitor on each router."""
    root = tmp_path_factory.mktemp("acl")
    secrets, certs = make_secrets(root / "secrets"), make_certs(root / "certs")
    compose = load_compose()
    ports = {"robot": free_port(), "tls": free_port(), "edge": free_port()}
    robot_cfg, _ = router_for(
        compose, "robot", secrets, certs, connect=[],
        listen=[f"tcp/127.0.0.1:{ports['robot']}", f"tls/127.0.0.1:{ports['tls']}"],
    )  # fmt: skip
    edge_cfg, _ = router_for(
        compose, "edge", secrets, certs, listen=[f"tcp/127.0.0.1:{ports['edge']}"],
        connect=[f"tls/127.0.0.1:{ports['tls']}"],
    )  # fmt: skip

    def client(user, router):
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{ports[router]}"]))
        pw = (secrets / f"{user}.password").read_text().strip()
        cfg.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": pw}))
        return zenoh.open(cfg)

    with contextlib.ExitStack() as stack:
        stack.enter_context(zenoh.open(robot_cfg))
        stack.enter_context(zenoh.open(edge_cfg))
        time.sleep(1.0)  # the TLS link
        sessions = {u: stack.enter_context(client(u, "robot")) for u in ROBOT_USERS}
        sessions |= {u: stack.enter_context(client(u, "edge")) for u in EDGE_USERS}
        sessions["ros2"] = stack.enter_context(client("ros", "robot"))  # a second ROS node
        # the observers: sessions of their own (a session delivers its own puts locally)
        sessions["watch"] = stack.enter_context(client("monitor", "robot"))
        sessions["edge-watch"] = stack.enter_context(client("monitor", "edge"))
        yield sessions


ALL_KEYS = ("**", "@ros2_lv/**", "**/@adv/**")


class Collector:
    def __init__(self):
        self.got: set[tuple] = set()
        self.lock = threading.Lock()

    def __call__(self, sample) -> None:
        att = sample.attachment.to_bytes().decode() if sample.attachment else ""
        with self.lock:
            self.got.add((str(sample.kind).split(".")[-1], str(sample.key_expr), att))


def test_put_and_delete_reach_subscribers_only_from_their_writers(net):
    robot, edge = Collector(), Collector()
    subs = [net["watch"].declare_subscriber(k, robot) for k in ALL_KEYS]
    subs += [net["edge-watch"].declare_subscriber(k, edge) for k in ALL_KEYS]
    time.sleep(1.0)
    keys = set(WRITERS) | set(EDGE_WRITERS)
    for user in USERS:
        for key in keys:
            net[user].put(key, b"x", attachment=user)
            net[user].delete(key, attachment=user)
    time.sleep(1.5)
    for sub in subs:
        sub.undeclare()
    for kind in ("PUT", "DELETE"):
        at_robot = {
            k: {u for (kd, key, u) in robot.got if kd == kind and key == k} for k in WRITERS
        }
        assert at_robot == WRITERS, kind
        at_edge = {
            k: {u for (kd, key, u) in edge.got if kd == kind and key == k} for k in EDGE_WRITERS
        }
        assert at_edge == EDGE_WRITERS, kind


def test_liveliness_tokens_only_from_their_owners(net):
    tokens = [net[u].liveliness().declare_token(k.format(u=u)) for u in USERS for k in TOKENS]
    try:
        time.sleep(1.0)
        seen: set[str] = set()
        for pattern in ALL_KEYS:
            for reply in net["watch"].liveliness().get(pattern, timeout=2.0):
                if reply.ok is not None:
                    seen.add(str(reply.ok.key_expr))
        got = {k: {u for u in USERS if k.format(u=u) in seen} for k in TOKENS}
        assert got == TOKENS
    finally:
        for token in tokens:
            token.undeclare()


def answers(session, selector) -> list[tuple[str, bytes]]:
    out = []
    for reply in session.get(selector, timeout=2.0):
        if reply.ok is not None:
            out.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
    return out


def test_a_ros_service_is_queried_and_answered_between_ros_nodes(net):
    key = "0/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118"
    qable = net["ros"].declare_queryable(key, lambda q: q.reply(key, b"3"))
    try:
        time.sleep(0.5)
        assert answers(net["ros2"], key) == [(key, b"3")]
    finally:
        qable.undeclare()


def late_joiner(session, key, wait_s=2.0) -> list[bytes]:
    """What an advanced subscriber with history (a late joiner) gets from the caches."""
    got: list[bytes] = []
    history = zenoh.ext.HistoryConfig(detect_late_publishers=True)
    sub = zenoh.ext.declare_advanced_subscriber(
        session, key, lambda s: got.append(s.payload.to_bytes()), history=history
    )
    time.sleep(wait_s)
    sub.undeclare()
    return got


def advanced_publisher(session, key):
    return zenoh.ext.declare_advanced_publisher(
        session,
        key,
        cache=zenoh.ext.CacheConfig(1),
        publisher_detection=True,
        sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=0.5),
    )  # as the bridge and rmw_zenoh declare a reliable transient-local publisher


def test_late_joiners_get_the_bridge_cache_and_ros_caches(net):
    bridge_pub = advanced_publisher(net["bridge"], RMW_COSTMAP)
    ros_pub = advanced_publisher(net["ros"], RMW_TF_STATIC)
    try:
        bridge_pub.put(b"corrected")
        ros_pub.put(b"tf")
        time.sleep(0.5)
        assert late_joiner(net["ros2"], RMW_COSTMAP) == [b"corrected"]  # Nav2 joining late
        assert late_joiner(net["bridge"], RMW_TF_STATIC) == [b"tf"]  # the bridge's ROS ingest
    finally:
        bridge_pub.undeclare()
        ros_pub.undeclare()


def test_ros_cannot_fake_a_cache_or_answer_for_navpatch_keys(net):
    forged = []
    for key in (K.costmap, RMW_COSTMAP, "navpatch/costmap"):
        for pattern in (key, f"{key}/@adv/pub/**"):
            forged.append(
                net["ros"].declare_queryable(pattern, lambda q, k=key: q.reply(k, b"forged"))
            )
    try:
        time.sleep(0.5)
        for key in (K.costmap, RMW_COSTMAP, "navpatch/costmap"):
            assert answers(net["ros2"], f"{key}/@adv/**") == []
            assert answers(net["monitor"], f"{key}/@adv/**") == []
            assert late_joiner(net["monitor"], key, wait_s=1.0) == []
    finally:
        for q in forged:
            q.undeclare()
