"""The deployment files against what reads them: the compose files against the Compose
Specification's JSON schema (vendored in tests/data/), every Zenoh configuration they name,
the routers' entry point run against a stand-in zenohd, and the secret and certificate scripts'
output. The access rules are tested on real routers (tests/integration/test_acl_zenoh.py).

Over 300 lines because each deployment file is checked against what reads it.
"""

import copy
import importlib.metadata
import json
import os
import re
import shutil
import stat
import subprocess
from pathlib import Path

import pytest
import yaml
import zenoh
from deploy_helpers import COMPOSE, DEPLOY, ROUTERS, load_compose, mounted, navpatch_services

from navpatch.launcher import PROFILES
from navpatch.nodes import SERVICES
from navpatch.router import get, subjects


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
            assert services[name]["depends_on"] == {router: {"condition": "service_healthy"}}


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
        assert not any("secret" in c or "cert" in c for c in copies), copies
        assert svc["pull_policy"] == "build"  # never pulled: built here
    devices = compose["services"]["grounding"]["deploy"]["resources"]["reservations"]["devices"]
    assert devices == [{"driver": "nvidia", "device_ids": ["${NAVPATCH_GPU:-0}"],
                        "capabilities": ["gpu"]}]  # fmt: skip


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
    for secret in secrets.values():  # files only (an environment secret breaks read_only)
        assert set(secret) == {"file"} and secret["file"].startswith("./secrets/"), secret
    ignored = (DEPLOY / ".gitignore").read_text().split()
    assert {"secrets/", "certs/", ".env"} <= set(ignored)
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
    assert compose["services"]["zenoh-robot"]["ports"] == ["7448:7448", "127.0.0.1:7447:7447"]
    assert subjects(robot)["edge-link"]["cert_common_names"] == ["zenoh-edge"]
    assert subjects(edge)["robot-link"]["cert_common_names"] == ["zenoh-robot"]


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


# -- the compose files against the Compose Specification's JSON schema -------------------------

SCHEMA = DEPLOY.parent / "tests" / "data" / "compose-spec.json"  # source: compose-spec.SOURCE
COMPOSE_FILES = [COMPOSE, DEPLOY / "compose.two-hosts.yaml", DEPLOY / "compose.no-gpu.yaml"]


class _ComposeLoader(yaml.SafeLoader):
    """YAML with compose's ``!reset`` tag (a value removed from the merged model)."""


_ComposeLoader.add_constructor("!reset", lambda loader, node: None)


def schema_errors(doc) -> list[str]:
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads(SCHEMA.read_text())
    validator = jsonschema.Draft7Validator(schema, format_checker=jsonschema.FormatChecker())
    return [f"{list(e.absolute_path)}: {e.message}" for e in validator.iter_errors(doc)]


@pytest.mark.parametrize("path", COMPOSE_FILES, ids=lambda p: p.name)
def test_compose_files_pass_the_compose_spec_schema(path):
    assert schema_errors(yaml.load(path.read_text(), Loader=_ComposeLoader)) == []


def test_the_schema_refuses_what_compose_refuses(compose):
    """The vendored schema is not vacuous: a wrong depends_on condition, an unknown key."""
    bad = copy.deepcopy(compose)
    bad["services"]["fusion"]["depends_on"] = {"zenoh-robot": {"condition": "healthy"}}
    bad["services"]["bridge"]["secret"] = ["zenoh_bridge"]
    errors = schema_errors(bad)
    assert any("fusion" in e and "healthy" in e for e in errors), errors
    assert any("bridge" in e and "secret" in e for e in errors), errors


def test_routers_mount_the_ca_and_their_own_pair_only(compose):
    for profile, name in ROUTERS.items():
        svc = compose["services"][name]
        assert svc["init"] is True
        assert svc["entrypoint"] == ["/bin/sh", "/etc/zenoh/start-router.sh"]
        certs = sorted(v.split(":")[0] for v in svc["volumes"] if "/certs/" in v)
        own = f"zenoh-{profile}"
        assert certs == ["./certs/ca.pem", f"./certs/{own}.key", f"./certs/{own}.pem"], certs
        assert svc["healthcheck"]["test"][0] == "CMD-SHELL"
    for svc in navpatch_services(compose).values():
        assert svc["init"] is True and svc["read_only"] is True
        assert svc["logging"]["options"] == {"max-size": "10m", "max-file": "3"}
        assert svc["healthcheck"]["test"] == ["CMD", "python", "/opt/navpatch/healthcheck.py"]
    assert "/state" in (DEPLOY / "docker" / "patches.Dockerfile").read_text()


# -- start-router.sh against a stand-in zenohd --------------------------------------------------

STAND_IN = """#!/bin/sh
# a stand-in zenohd: records its pid, arguments, environment and the configuration it got
{ echo "pid=$$"; for a in "$@"; do echo "arg=$a"; done; } > "$RECORD/zenohd.args"
env > "$RECORD/zenohd.env"
cp "$2" "$RECORD/config.json5"
stat -c %a "$2" > "$RECORD/config.mode"
"""
LOGGED = """#!/bin/sh
# records the command line of every helper the entry point runs, then runs the real one
echo "$(basename "$0") $*" >> "$RECORD/commands"
exec /usr/bin/env -u RECORD PATH=/usr/bin:/bin "$(basename "$0")" "$@"
"""


def run_start_router(tmp_path, password: str, **env):
    tmp_path.mkdir(exist_ok=True)
    record = tmp_path / "record"
    stubs = tmp_path / "bin"
    record.mkdir()
    stubs.mkdir()
    (tmp_path / "zenohd").write_text(STAND_IN)
    (tmp_path / "zenohd").chmod(0o755)
    for tool in ("awk", "sed", "grep", "mkdir", "tr", "cat", "dirname"):
        (stubs / tool).write_text(LOGGED)
        (stubs / tool).chmod(0o755)
    (tmp_path / "pw").write_text(password + "\n")
    full = {
        "PATH": f"{stubs}:/usr/bin:/bin",
        "RECORD": str(record),
        "ZENOHD": str(tmp_path / "zenohd"),
        "ZENOH_CONFIG_TEMPLATE": str(DEPLOY / "zenoh" / "robot.json5"),
        "ZENOH_PASSWORD_FILE": str(tmp_path / "pw"),
        "ZENOH_RENDERED": str(tmp_path / "run" / "config.json5"),
        **env,
    }
    full = {k: v for k, v in full.items() if v is not None}
    proc = subprocess.Popen(["sh", str(DEPLOY / "zenoh" / "start-router.sh")], env=full,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    _, err = proc.communicate(timeout=30)
    return proc, err, record


def test_start_router_execs_zenohd_with_the_rendered_configuration(tmp_path):
    password = "0123456789abcdef0123456789abcdef"
    proc, err, record = run_start_router(tmp_path, password, RUST_LOG="debug")
    assert proc.returncode == 0, err
    args = (record / "zenohd.args").read_text().splitlines()
    # exec: zenohd has the entry point's pid (it becomes the container's main process)
    assert args == [f"pid={proc.pid}", "arg=-c", f"arg={tmp_path / 'run' / 'config.json5'}"]
    env = dict(line.split("=", 1) for line in (record / "zenohd.env").read_text().splitlines())
    # zenohd logs its initial configuration (password included) at INFO under target zenohd
    assert env["RUST_LOG"] == "debug,zenohd=warn"
    assert (record / "config.mode").read_text().strip() == "600"
    rendered = zenoh.Config.from_file(str(record / "config.json5"))
    assert get(rendered, "transport/auth/usrpwd/password") == password
    template = (DEPLOY / "zenoh" / "robot.json5").read_text()
    assert (record / "config.json5").read_text() == template.replace("@ZENOH_PASSWORD@", password)
    commands = (record / "commands").read_text()
    assert "awk" in commands and password not in commands  # on no helper's command line
    assert not any(password in v for k, v in env.items()), "password in zenohd's environment"


def test_start_router_defaults_to_the_image_binary_and_image_log_level(tmp_path):
    proc, err, record = run_start_router(tmp_path / "given", "abc", RUST_LOG="info")
    assert proc.returncode == 0, err
    env = (record / "zenohd.env").read_text().splitlines()
    assert "RUST_LOG=info,zenohd=warn" in env  # the image's RUST_LOG=info, config log hidden
    if Path("/zenohd").exists():
        pytest.skip("this machine has a /zenohd")
    proc, err, _ = run_start_router(tmp_path / "image", "abc", ZENOHD=None)
    assert proc.returncode == 127 and "/zenohd" in err, err  # the image's path, not $PATH


def test_start_router_refuses_a_bad_password_file(tmp_path):
    proc, err, record = run_start_router(tmp_path, 'a"b')
    assert proc.returncode == 2 and "[A-Za-z0-9._-]" in err
    assert not (record / "zenohd.args").exists()


# -- make_secrets.sh and make_certs.sh ----------------------------------------------------------


def test_make_secrets_modes_let_uid_10001_read_through_a_bind_mount(tmp_path):
    out = tmp_path / "secrets"
    env = dict(os.environ, DASHSCOPE_API_KEY="sk-test")
    subprocess.run(["bash", str(DEPLOY / "make_secrets.sh"), str(out)], check=True, env=env,
                   capture_output=True, timeout=60)  # fmt: skip
    assert stat.S_IMODE(out.stat().st_mode) == 0o700  # other host users cannot reach them
    files = {p.name: stat.S_IMODE(p.stat().st_mode) for p in out.iterdir()}
    assert set(files.values()) == {0o644}, files  # the container's uid 10001 can read them
    assert (out / "vlm_api_key.txt").read_text() == "sk-test"
    for secret in load_compose()["secrets"].values():
        assert secret["file"].removeprefix("./secrets/") in files, secret
    before = (out / "fusion.password").read_text()
    env = dict(os.environ, DASHSCOPE_API_KEY="")
    subprocess.run(["bash", str(DEPLOY / "make_secrets.sh"), str(out)], check=True, env=env,
                   capture_output=True, stdin=subprocess.DEVNULL, timeout=60)  # fmt: skip
    assert (out / "fusion.password").read_text() == before  # kept
    assert (out / "vlm_api_key.txt").read_text() == "sk-test"  # kept


def test_make_certs_keeps_its_ca_across_runs(tmp_path):
    out = tmp_path / "certs"
    run = ["bash", str(DEPLOY / "make_certs.sh"), str(out)]
    subprocess.run([*run, "robot.lan", "10.0.0.2"], check=True, capture_output=True, timeout=120)
    ca = (out / "ca.pem").read_bytes()
    first = (out / "zenoh-robot.pem").read_bytes()
    subprocess.run([*run, "robot.lan"], check=True, capture_output=True, timeout=120)
    assert (out / "ca.pem").read_bytes() == ca  # the other host's certificates stay valid
    assert (out / "zenoh-robot.pem").read_bytes() != first  # renewed
    for name in ("zenoh-robot", "zenoh-edge"):
        subprocess.run(["openssl", "verify", "-CAfile", str(out / "ca.pem"),
                        str(out / f"{name}.pem")], check=True, capture_output=True)  # fmt: skip
        assert stat.S_IMODE((out / f"{name}.key").stat().st_mode) == 0o600
    san = [
        "openssl",
        "x509",
        "-noout",
        "-ext",
        "subjectAltName",
        "-in",
        str(out / "zenoh-robot.pem"),
    ]
    text = subprocess.run(san, capture_output=True, text=True, timeout=30).stdout
    assert "DNS:zenoh-robot" in text and "DNS:robot.lan" in text
