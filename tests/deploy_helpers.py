"""The deployment's files as the tests use them: compose services, secrets, certificates, routers.

The compose file is read as data (no Docker engine here); what a container would get (its
command, environment, secret files, the router configuration it mounts) is turned into a plain
process or an in-process router on loopback, with container paths mapped onto temporary
folders that ``deploy/make_secrets.sh`` and ``deploy/make_certs.sh`` filled.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import yaml

from navpatch.router import Localisation, router_config

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
COMPOSE = DEPLOY / "docker-compose.yml"
ROUTERS = {"robot": "zenoh-robot", "edge": "zenoh-edge"}


def load_compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def navpatch_services(compose: dict) -> dict[str, dict]:
    """The compose services that run a NavPatch service (not the routers)."""
    return {n: s for n, s in compose["services"].items() if not n.startswith("zenoh-")}


def make_secrets(out: Path) -> Path:
    subprocess.run(["bash", str(DEPLOY / "make_secrets.sh"), str(out)], check=True, timeout=60)
    return out


def make_certs(out: Path) -> Path:
    subprocess.run(["bash", str(DEPLOY / "make_certs.sh"), str(out)], check=True, timeout=120)
    return out


def secret_file(compose: dict, name: str, secrets_dir: Path) -> Path:
    """Where the compose secret ``name`` (a ./secrets/ file) lies in ``secrets_dir``."""
    source = compose["secrets"][name]["file"]
    assert source.startswith("./secrets/"), source
    return secrets_dir / source[len("./secrets/") :]


def mounted(service: dict, target: str) -> Path:
    """The host file (under deploy/) that ``service`` mounts at ``target``."""
    for volume in service.get("volumes", []):
        src, dst = volume.split(":")[:2]
        if dst == target:
            return (DEPLOY / src).resolve()
    raise KeyError(target)


def router_for(compose: dict, profile: str, secrets_dir: Path, certs_dir: Path, listen, connect):
    """The zenoh.Config of the profile's router container, localised to the temp folders."""
    svc = compose["services"][ROUTERS[profile]]
    template = mounted(svc, svc["environment"]["ZENOH_CONFIG_TEMPLATE"])
    users = next(s for s in svc["secrets"] if isinstance(s, dict) and s["target"] == "zenoh_users")
    dictionary = secret_file(compose, users["source"], secrets_dir).name
    local = Localisation(secrets_dir, certs_dir, dictionary)
    return router_config(template, local=local, listen=listen, connect=connect), template


def service_process(
    compose: dict, name: str, endpoints: dict[str, str], secrets_dir: Path, config_path: Path, log
):
    """Start compose service ``name`` as a plain process: its command and environment, with
    the router host names mapped to ``endpoints`` ({"zenoh-robot": "tcp/127.0.0.1:P"}), secret
    files to ``secrets_dir`` and the configuration file to ``config_path``."""
    svc = compose["services"][name]
    env = {k: interpolate(str(v)) for k, v in svc["environment"].items()}
    connect = json.loads(env["NAVPATCH_ZENOH__CONNECT"])
    env["NAVPATCH_ZENOH__CONNECT"] = json.dumps([_local(e, endpoints) for e in connect])
    for key, value in list(env.items()):
        if value.startswith("/run/secrets/"):
            env[key] = str(secret_file(compose, value.split("/")[-1], secrets_dir))
    env["NAVPATCH_CONFIG"] = str(config_path)
    env.pop("NAVPATCH_PATCHES__SNAPSHOT_PATH", None)  # a container volume path
    full = dict(os.environ)
    full.update(env)
    full["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{full.get('PATH', '')}"
    full["HOSTNAME"] = f"{name}-0"
    cmd = [sys.executable if c == "python" else c for c in svc["command"]]
    cmd = [c.replace("$$", "$") for c in cmd]  # compose's escape of a literal $
    proc = subprocess.Popen(cmd, env=full, stdout=log, stderr=subprocess.STDOUT)
    return proc, env


def interpolate(value: str, environ: dict[str, str] | None = None) -> str:
    """Compose's ``${NAME}`` and ``${NAME:-default}`` against the environment."""
    environ = os.environ if environ is None else environ

    def sub(m: re.Match) -> str:
        found = environ.get(m[1])
        return found if found else (m[3] or "")

    return re.sub(r"\$\{(\w+)(:-([^}]*))?\}", sub, value)


def _local(endpoint: str, endpoints: dict[str, str]) -> str:
    m = re.fullmatch(r"tcp/([\w.-]+):\d+", endpoint)
    assert m and m[1] in endpoints, endpoint
    return endpoints[m[1]]
