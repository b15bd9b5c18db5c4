"""The deployment files, checked as data: the compose file, every Zenoh configuration it names,
the Dockerfiles, and the access rules (who may publish what) of both routers."""

import importlib.metadata
import re
import shutil
import subprocess

import pytest
import zenoh
from deploy_helpers import COMPOSE, DEPLOY, ROUTERS, load_compose, mounted, navpatch_services

from navpatch.launcher import PROFILES
from navpatch.nodes import SERVICES
from navpatch.router import access_rules, get, subjects
from navpatch.shared.bus import key_matches
from navpatch.shared.keys import Keys

K = Keys("robot0")
OUTPUTS = {
    "vlm": [K.proposals],
    "grounding": [K.detections],
    "geometry": [K.observations],
    "patches": [K.patch_events, K.patch_set],
    "fusion": [K.costmap],
    "bridge": [K.occupancy_grid],
}


@pytest.fixture(scope="module")
def compose():
    return load_compose()


def router_files(compose) -> dict[str, zenoh.Config]:
    out = {}
    for profile, name in ROUTERS.items():
        svc = compose["services"][name]
        out[profile] = zenoh.Config.from_file(
            str(mounted(svc, svc["environment"]["ZENOH_CONFIG_TEMPLATE"]))
        )
    return out


def may_put(cfg: zenoh.Config, key: str) -> set[str]:
    """Subjects an ingress ``put`` on ``key`` is allowed for: deny by default, an explicit deny
    wins over an allow."""

    def hits(rule) -> bool:
        return (
            "put" in rule["messages"]
            and "ingress" in rule.get("flows", ["ingress", "egress"])
            and any(key_matches(p, key) for p in rule["key_exprs"])
        )

    out = set()
    for subject, rules in access_rules(cfg).items():
        verdicts = {r["permission"] for r in rules if hits(r)}
        if "allow" in verdicts and "deny" not in verdicts:
            out.add(subject)
    return out


def test_compose_services_profiles_and_explicit_endpoints(compose):
    services = navpatch_services(compose)
    assert set(services) == set(SERVICES)
    for profile, router in ROUTERS.items():
        assert compose["services"][router]["profiles"] == [profile]
        names = {n for n, s in services.items() if s["profiles"] == [profile]}
        assert names == set(PROFILES[profile])
        for name in names:
            env = services[name]["environment"]
            # no multicast on Docker networks: each service names its router's endpoint
            assert env["NAVPATCH_ZENOH__CONNECT"] == f'["tcp/{router}:7447"]'
            assert env["NAVPATCH_ZENOH__MODE"] == "client"
            assert router in services[name]["depends_on"]


def test_compose_images_build_from_their_dockerfiles(compose):
    zenoh_version = importlib.metadata.version("eclipse-zenoh")
    for router in ROUTERS.values():
        assert compose["services"][router]["image"] == f"eclipse/zenoh:{zenoh_version}"
    for name, svc in navpatch_services(compose).items():
        dockerfile = DEPLOY.parent / svc["build"]["dockerfile"]
        text = "\n".join(
            line for line in dockerfile.read_text().splitlines() if not line.startswith("#")
        )
        assert f"navpatch.services.{name}" in " ".join(svc["command"]) + text
        assert ("torch" in text) == (name == "grounding"), name  # only grounding carries torch
        assert "python:3.11-slim" in text and re.search(r"^USER navpatch", text, re.M)
        copies = re.findall(r"^(?:COPY|ADD)\s+(?!--from)(.+)$", text, re.M)
        assert copies and all(not re.search(r"(^|\s)\.(\s|$)", c) for c in copies), copies
        assert not any("deploy" in c or "secret" in c or "cert" in c for c in copies), copies
    assert "capabilities: [gpu]" in COMPOSE.read_text().replace('"', "")


def test_credentials_come_from_secret_files_only(compose):
    secrets = compose["secrets"]
    for name, svc in navpatch_services(compose).items():
        env = svc["environment"]
        assert env["NAVPATCH_ZENOH__USER"] == name
        path = env["NAVPATCH_ZENOH__PASSWORD_FILE"]
        secret = path.removeprefix("/run/secrets/")
        assert path.startswith("/run/secrets/") and secret in svc["secrets"]
        assert secrets[secret]["file"] == f"./secrets/{name}.password"
        assert not any("PASSWORD" in k and not k.endswith("_FILE") for k in env), env
    for secret in secrets.values():  # files under the git-ignored folder, or the host's env
        assert secret.get("file", "./secrets/").startswith("./secrets/") or "environment" in secret
    ignored = (DEPLOY / ".gitignore").read_text().split()
    assert "secrets/" in ignored and "certs/" in ignored
    for cfg in router_files(compose).values():
        assert get(cfg, "transport/auth/usrpwd/password") == "@ZENOH_PASSWORD@"


def test_router_configurations_parse_and_link_over_mutual_tls(compose):
    cfgs = router_files(compose)
    robot, edge = cfgs["robot"], cfgs["edge"]
    for cfg in cfgs.values():
        assert get(cfg, "mode") == "router"
        assert get(cfg, "scouting/multicast/enabled") is False
        assert get(cfg, "access_control/enabled") is True
        assert get(cfg, "access_control/default_permission") == "deny"
        assert get(cfg, "transport/link/tls/enable_mtls") is True
    assert "tls/0.0.0.0:7448" in get(robot, "listen/endpoints")
    assert get(edge, "connect/endpoints") == ["tls/zenoh-robot:7448"]
    assert compose["services"]["zenoh-robot"]["ports"] == ["7448:7448"]
    assert subjects(robot)["edge-link"]["cert_common_names"] == ["zenoh-edge"]
    assert subjects(edge)["robot-link"]["cert_common_names"] == ["zenoh-robot"]


def test_each_key_has_exactly_its_publisher(compose):
    cfgs = router_files(compose)
    robot, edge = cfgs["robot"], cfgs["edge"]
    link = {"vlm": "edge-link", "grounding": "edge-link"}
    for service, keys in OUTPUTS.items():
        for key in keys:
            assert may_put(robot, key) == {link.get(service, service)}, key
            assert may_put(edge, key) == ({service} if service in link else set()), key
        for worker in ("0", "7"):  # heartbeats: the service itself (through the edge link)
            assert may_put(robot, K.heartbeat(service, worker)) == {link.get(service, service)}
    # sensor data: the sensor driver, or the bridge when it ingests the robot's ROS topics
    assert may_put(robot, K.rgb) == {"sensors", "bridge"}
    assert may_put(edge, K.rgb) == {"robot-link"}
    # the robot-facing costmap as ROS 2 topics (rmw_zenoh and zenoh-bridge-ros2dds keys)
    rmw = "0/navpatch/costmap/nav_msgs::msg::dds_::OccupancyGrid_/RIHS01_8d34"
    assert may_put(robot, rmw) == {"bridge"} and may_put(robot, "navpatch/costmap") == {"bridge"}
    assert may_put(robot, "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_x") == {"ros"}
    assert may_put(robot, "navpatch/robot0/fusion/costmap/extra") == set()


def test_scripts_are_executable_and_strict():
    for script in ("make_certs.sh", "make_secrets.sh", "zenoh/start-router.sh"):
        path = DEPLOY / script
        assert path.stat().st_mode & 0o111, script
        assert "set -e" in path.read_text(), script


def test_docker_compose_config_when_the_client_has_it():
    docker = shutil.which("docker")
    if docker is None:
        pytest.skip("no docker client")
    probe = subprocess.run([docker, "compose", "version"], capture_output=True, timeout=30)
    if probe.returncode != 0:
        pytest.skip("docker has no compose plugin here")
    result = subprocess.run(
        [docker, "compose", "-f", str(COMPOSE), "--profile", "robot", "--profile", "edge",
         "config", "--quiet", "--no-interpolate"],
        capture_output=True,
        text=True,
        timeout=60,
        env={"PATH": "/usr/bin:/bin:/usr/local/bin", "DASHSCOPE_API_KEY": "x"},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
