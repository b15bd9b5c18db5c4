"""Access control and authentication of the deployment's routers, on loopback (Python routers
with the deploy/zenoh configurations): a client with no or wrong credentials cannot even open a
session; the edge link carries what vlm and grounding may publish, nothing else, and only with
the deployment's certificates. Who may write which key, operation by operation, is
tests/integration/test_acl_zenoh.py."""

import json
import time

import pytest
import zenoh
from deploy_helpers import load_compose, make_certs, make_secrets, router_for
from testkit import poll

from navpatch.launcher import free_port
from navpatch.shared.keys import Keys
from navpatch.shared.zenoh_bus import ZenohSettings

pytestmark = pytest.mark.integration
K = Keys("robot0")


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    """Robot and edge routers of the compose deployment, linked over mutual TLS on loopback."""
    root = tmp_path_factory.mktemp("security")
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
    with zenoh.open(robot_cfg), zenoh.open(edge_cfg):
        yield {"secrets": secrets, "certs": certs, "ports": ports, "root": root}


def client(net, user, password=None, router="robot") -> zenoh.Session:
    settings = ZenohSettings(connect=[f"tcp/127.0.0.1:{net['ports'][router]}"])
    cfg = settings.to_zenoh()
    if user is not None:
        pw = password or (net["secrets"] / f"{user}.password").read_text().strip()
        cfg.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": pw}))
    return zenoh.open(cfg)


def delivered(net, publisher, key, router="robot", watch_at="robot") -> bool:
    """Whether a put on ``key`` by an open session reaches a monitor's subscriber. The puts start
    once the publisher's session sees the subscriber (zenoh's matching status), or after 0.5 s
    where it never does; the answer is yes at the first sample, no 0.5 s after the last put."""
    got = []
    with client(net, "monitor", router=watch_at) as mon:
        sub = mon.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
        probe = publisher.declare_publisher(key)
        poll(lambda: probe.matching_status.matching, 0.5)
        for _ in range(3):
            publisher.put(key, b"x")
            if poll(lambda: got, 0.1):
                break
        poll(lambda: got, 0.5)
        probe.undeclare()
        sub.undeclare()
    return bool(got)


def test_no_or_wrong_credentials_cannot_open_a_session(net):
    with pytest.raises(zenoh.ZError):
        client(net, None)
    with pytest.raises(zenoh.ZError):
        client(net, "fusion", password="not-the-password")
    with pytest.raises(zenoh.ZError):
        client(net, "vlm")  # a user of the edge dictionary, not of the robot's
    with pytest.raises(zenoh.ZError):
        client(net, None, router="edge")


def test_the_edge_link_carries_edge_outputs_only(net):
    with client(net, "vlm", router="edge") as vlm:
        assert delivered(net, vlm, K.proposals, watch_at="robot")  # across the TLS link
        assert not delivered(net, vlm, K.costmap, watch_at="robot")
        assert not delivered(net, vlm, K.costmap, watch_at="edge")
    with client(net, "grounding", router="edge") as grounding:
        assert delivered(net, grounding, K.detections, watch_at="robot")
        assert not delivered(net, grounding, K.patch_set, watch_at="robot")
    with client(net, "sensors") as sensors:  # robot -> edge: the camera reaches the edge
        assert delivered(net, sensors, K.rgb, watch_at="edge")


def test_an_edge_router_without_the_deployment_certificate_cannot_link(net, tmp_path):
    """Same passwords, certificates from another CA: the robot refuses the link."""
    other = make_certs(tmp_path / "other")
    compose = load_compose()
    edge_port = free_port()
    cfg, _ = router_for(
        compose, "edge", net["secrets"], other, listen=[f"tcp/127.0.0.1:{edge_port}"],
        connect=[f"tls/127.0.0.1:{net['ports']['tls']}"],
    )  # fmt: skip
    with zenoh.open(cfg):
        time.sleep(1.0)
        net2 = dict(net, ports=dict(net["ports"], edge=edge_port))
        with client(net2, "vlm", router="edge") as vlm:
            assert not delivered(net2, vlm, K.proposals, watch_at="robot")
            assert delivered(net2, vlm, K.proposals, watch_at="edge")  # the edge itself works
