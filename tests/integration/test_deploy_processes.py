"""The compose deployment without Docker: both routers from the Zenoh configurations the compose
file mounts (access control, deny by default; the edge linked to the robot over mutual TLS), and
every compose service started as a plain process with the compose file's command, environment
and secret files. The synthetic scenario then runs through all of it, frame by frame.

Also ``navpatch up --profile robot`` and ``--profile edge``, each with its router
configuration, as two commands that find each other over the TLS link.
"""

import asyncio
import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import zenoh
from deploy_helpers import (
    CONTAINER_UID,
    DEPLOY,
    ROUTERS,
    load_compose,
    make_certs,
    make_secrets,
    navpatch_services,
    router_for,
    service_process,
)
from testkit import matched, reader

from navpatch.launcher import free_port
from navpatch.lockstep import Driver
from navpatch.replay import prepare
from navpatch.shared.keys import Keys
from navpatch.shared.zenoh_bus import ZenohBus, ZenohSettings

pytestmark = pytest.mark.integration
K = Keys("robot0")


@pytest.fixture(scope="module")
def material(tmp_path_factory):
    root = tmp_path_factory.mktemp("deploy")
    return make_secrets(root / "secrets"), make_certs(root / "certs")


def wait_tokens(session: zenoh.Session, want: set[str], timeout_s: float, procs=()) -> set[str]:
    deadline = time.monotonic() + timeout_s
    seen: set[str] = set()
    while time.monotonic() < deadline:
        assert all(p.poll() is None for p in procs), "a service died at start (see its log)"
        replies = session.liveliness().get(K.key("alive", "**"), timeout=1.0)
        seen = {str(r.ok.key_expr).split("/")[3] for r in replies if r.ok is not None}
        if want <= seen:
            return seen
        time.sleep(0.2)
    return seen


@pytest.fixture
def container_root():
    """A folder standing for the containers' filesystem, readable by the images' uid 10001 (the
    pytest folders are root's, 0700): ``state/`` as the patches image makes it (0755, owned by
    10001), and the services' /run/secrets under ``<service>/run/secrets``. None when this
    process cannot switch users (not root, or no setpriv): then the services run as we do."""
    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        yield None
        return
    root = Path(tempfile.mkdtemp(prefix="navpatch-container-", dir="/tmp"))
    try:
        root.chmod(0o755)
        (root / "state").mkdir(mode=0o755)
        os.chown(root / "state", CONTAINER_UID, CONTAINER_UID)
        yield root
    finally:
        shutil.rmtree(root, ignore_errors=True)


def as_container_user(cmd: list[str]) -> subprocess.CompletedProcess:
    setpriv = ["setpriv", f"--reuid={CONTAINER_UID}", f"--regid={CONTAINER_UID}", "--clear-groups"]
    return subprocess.run([*setpriv, "--", *cmd], capture_output=True, timeout=30)


def test_compose_services_run_as_plain_processes(material, synthetic, tmp_path, container_root):
    """Every compose service as a plain process; as uid 10001 where we can switch users, with
    the secret files exactly as make_secrets.sh leaves them (seen through a bind mount)."""
    secrets, certs = material
    _, settings, config_path, frames = synthetic
    root, uid = container_root, (None if container_root is None else CONTAINER_UID)
    if root is not None:  # the same configuration, where uid 10001 can read it
        config_path = prepare(root / "synthetic")[2]
        subprocess.run(["chmod", "-R", "a+rX", str(root / "synthetic")], check=True)
        # the host folder keeps other users out; the mounted file itself is readable
        assert as_container_user(["cat", str(secrets / "fusion.password")]).returncode != 0
    compose = load_compose()
    robot_tcp, robot_tls, edge_tcp = free_port(), free_port(), free_port()
    robot_cfg, _ = router_for(
        compose, "robot", secrets, certs,
        listen=[f"tcp/127.0.0.1:{robot_tcp}", f"tls/127.0.0.1:{robot_tls}"], connect=[],
    )  # fmt: skip
    edge_cfg, _ = router_for(
        compose, "edge", secrets, certs,
        listen=[f"tcp/127.0.0.1:{edge_tcp}"], connect=[f"tls/127.0.0.1:{robot_tls}"],
    )  # fmt: skip
    endpoints = {
        ROUTERS["robot"]: f"tcp/127.0.0.1:{robot_tcp}",
        ROUTERS["edge"]: f"tcp/127.0.0.1:{edge_tcp}",
    }
    procs = {}
    with zenoh.open(robot_cfg) as robot, zenoh.open(edge_cfg):
        try:
            for name in navpatch_services(compose):
                log = open(tmp_path / f"{name}.log", "wb")  # noqa: SIM115 - closed below
                procs[name] = (*service_process(
                    compose, name, endpoints, secrets, config_path, log, root=root, uid=uid
                ), log)  # fmt: skip
            live = [p[0] for p in procs.values()]
            seen = wait_tokens(robot, set(navpatch_services(compose)), 90, live)
            assert seen >= set(navpatch_services(compose)), seen
            # the images' healthcheck, with a service's own environment, sees its token
            for name in ("fusion", "grounding"):
                check = subprocess.run(
                    [sys.executable, str(DEPLOY / "docker" / "healthcheck.py")],
                    env=dict(os.environ, **procs[name][1], HOSTNAME=f"{name}-0"),
                    capture_output=True, text=True, timeout=30,
                )  # fmt: skip
                assert check.returncode == 0, check.stderr
            rec = asyncio.run(drive(robot_tcp, secrets, settings, frames[:25]))
            assert [p for p in procs.values() if p[0].poll() is not None] == []
        finally:
            for proc, _, _log in procs.values():
                proc.send_signal(signal.SIGTERM)
            for proc, _, log in procs.values():
                try:
                    proc.wait(15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                log.close()
    # the whole graph ran under deny-by-default access control, across the TLS link
    assert len([ps for ps in rec.patch_sets if ps.image_seq >= 0]) == 25
    assert rec.proposals and rec.costmaps and rec.occupancy
    passwords = [p.read_text().strip() for p in secrets.glob("*.password")]
    for name in procs:
        text = (tmp_path / f"{name}.log").read_text()
        assert f"{name}[" in text and "up on" in text  # it started with the compose settings
        assert not any(pw in text for pw in passwords), name  # no secret in any log line
    if root is not None:  # the patch service wrote its snapshot on the volume, as uid 10001
        snapshot = root / "state" / "patches.json"
        assert snapshot.stat().st_uid == CONTAINER_UID and json.loads(snapshot.read_text())


async def drive(port, secrets, settings, frames):
    """The synthetic frames published as the robot's sensor driver (user "sensors")."""
    bus = ZenohBus(
        ZenohSettings(
            connect=[f"tcp/127.0.0.1:{port}"],
            user="sensors",
            password_file=str(secrets / "sensors.password"),
        )
    )
    try:
        driver = Driver(bus, K, settings)
        await matched(bus.session, [K.pose, K.lidar, K.depth, K.rgb])
        return await driver.run(frames, timeout_s=30.0)
    finally:
        await bus.close()


def read_until(lines, pattern, timeout_s, seen):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.1)
        except queue.Empty:
            continue
        seen.append(line)
        if re.search(pattern, line):
            return
    raise AssertionError(f"no {pattern!r} in:\n{''.join(seen)}")


def test_up_profiles_robot_and_edge_link_over_tls(material, synthetic, tmp_path):
    secrets, certs = material
    _, _, config_path, _ = synthetic
    robot_tcp, robot_tls, edge_tcp = free_port(), free_port(), free_port()
    common = ["--config", str(config_path), "--secrets-dir", str(secrets),
              "--certs-dir", str(certs)]  # fmt: skip
    robot_cmd = [
        sys.executable, "-m", "navpatch.cli", "up", "--profile", "robot", *common,
        "--router-config", str(DEPLOY / "zenoh" / "robot.json5"), "--port", str(robot_tcp),
        "--listen", f"tcp/127.0.0.1:{robot_tcp}", "--listen", f"tls/127.0.0.1:{robot_tls}",
    ]  # fmt: skip
    edge_cmd = [
        sys.executable, "-m", "navpatch.cli", "up", "--profile", "edge", *common,
        "--router-config", str(DEPLOY / "zenoh" / "edge.json5"), "--port", str(edge_tcp),
        "--listen", f"tcp/127.0.0.1:{edge_tcp}", "--connect", f"tls/127.0.0.1:{robot_tls}",
    ]  # fmt: skip
    env = dict(os.environ, NAVPATCH_ZENOH_PASSWORD="")
    ups = [
        subprocess.Popen(c, stderr=subprocess.PIPE, text=True, env=env)
        for c in (robot_cmd, edge_cmd)
    ]
    seen: list[str] = []
    try:
        for up in ups:
            read_until(reader(up), r"up.*Ctrl-C", 90, seen)
        monitor = ZenohSettings(
            connect=[f"tcp/127.0.0.1:{robot_tcp}"],
            user="monitor",
            password_file=str(secrets / "monitor.password"),
        )
        with zenoh.open(monitor.to_zenoh()) as s:
            tokens = wait_tokens(
                s, {"vlm", "grounding", "geometry", "patches", "fusion", "bridge"}, 30
            )
        assert tokens == {"vlm", "grounding", "geometry", "patches", "fusion", "bridge"}
    finally:
        for up in ups:
            up.send_signal(signal.SIGINT)
        codes = [up.wait(30) for up in ups]
    assert codes == [0, 0], "".join(seen)
