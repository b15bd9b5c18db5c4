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
import tempfile
from pathlib import Path

import yaml

from navpatch.router import Localisation, router_config

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
REPO = DEPLOY.parent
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


CONTAINER_UID = 10001  # the images' user (useradd --uid 10001 in deploy/docker/*.Dockerfile)


def mount_secrets(compose: dict, name: str, secrets_dir: Path, run_secrets: Path) -> None:
    """What compose gives service ``name`` at /run/secrets: each file secret it names, at its
    target name, as the very host file (a hard link here: the same inode, so the same owner
    and mode, which compose's bind mount keeps too, ignoring uid/gid/mode)."""
    run_secrets.mkdir(parents=True, exist_ok=True)
    for entry in compose["services"][name].get("secrets", []):
        source = entry if isinstance(entry, str) else entry["source"]
        target = entry if isinstance(entry, str) else entry.get("target", source)
        os.link(secret_file(compose, source, secrets_dir), run_secrets / target)


def service_process(
    compose: dict,
    name: str,
    endpoints: dict[str, str],
    secrets_dir: Path,
    config_path: Path,
    log,
    *,
    root: Path | None = None,
    uid: int | None = None,
):
    """Start compose service ``name`` as a plain process: its command and environment, with
    the router host names mapped to ``endpoints`` ({"zenoh-robot": "tcp/127.0.0.1:P"}), secret
    files to ``secrets_dir`` and the configuration file to ``config_path``.

    With ``root`` (a folder standing for the container's filesystem), the service's secrets are
    mounted under ``root/run/secrets/`` (``mount_secrets``) and its snapshot path under
    ``root/state/``; with ``uid`` the process runs as that user (``setpriv``, needs root)."""
    svc = compose["services"][name]
    env = {k: interpolate(str(v)) for k, v in svc["environment"].items()}
    connect = json.loads(env["NAVPATCH_ZENOH__CONNECT"])
    env["NAVPATCH_ZENOH__CONNECT"] = json.dumps([_local(e, endpoints) for e in connect])
    if root is not None:
        mount_secrets(compose, name, secrets_dir, root / name / "run" / "secrets")
    for key, value in list(env.items()):
        if value.startswith("/run/secrets/"):
            if root is None:
                env[key] = str(secret_file(compose, value.split("/")[-1], secrets_dir))
            else:
                env[key] = str(root / name / value.lstrip("/"))
    env["NAVPATCH_CONFIG"] = str(config_path)
    snapshot = env.pop("NAVPATCH_PATCHES__SNAPSHOT_PATH", None)  # a container volume path
    if snapshot is not None and root is not None:
        env["NAVPATCH_PATCHES__SNAPSHOT_PATH"] = str(root / snapshot.lstrip("/"))
    full = dict(os.environ)
    full.update(env)
    full["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{full.get('PATH', '')}"
    full["HOSTNAME"] = f"{name}-0"
    cmd = [sys.executable if c == "python" else c for c in svc["command"]]
    cmd = [c.replace("$$", "$") for c in cmd]  # compose's escape of a literal $
    if uid is not None:
        cmd = as_user(uid, cmd, root if root is not None else Path(tempfile.gettempdir()))
        full["HOME"] = "/tmp"
    proc = subprocess.Popen(cmd, env=full, stdout=log, stderr=subprocess.STDOUT)
    return proc, env


def as_user(uid: int, cmd: list[str], scratch: Path) -> list[str]:
    """``cmd`` run as ``uid`` (setpriv, no capabilities left). When the interpreter, the venv or
    the checkout lies in or below a folder other users cannot enter (a pyenv under /root, a
    clone in a 0700 ``mktemp -d``), the command first gets a mount namespace of its own where
    each such folder is a 0755 tmpfs with its entries bind-mounted back (each entry keeps its own
    mode): the image's python and code are reachable by its user, and nothing else changes, on
    this machine or for the other processes."""
    switch = ["setpriv", f"--reuid={uid}", f"--regid={uid}", "--clear-groups", "--", *cmd]
    blocked: set[Path] = set()
    for tree in {Path(p).resolve() for p in (sys.base_prefix, sys.prefix, REPO)}:
        path = [*reversed(tree.parents), tree]
        first = next((p for p in path if not p.stat().st_mode & 0o001), None)
        if first is not None:
            blocked.add(first)
    if not blocked:
        return switch
    lines = ["set -e"]
    for folder in sorted(blocked, key=lambda p: len(p.parts)):  # outer folders first
        stage = Path(tempfile.mkdtemp(prefix="open-", dir=scratch))
        lines += [
            f'mount --bind "{folder}" "{stage}"',
            f'mount -t tmpfs -o mode=0755 tmpfs "{folder}"',
            f'for e in "{stage}"/* "{stage}"/.[!.]*; do [ -e "$e" ] || continue; '
            f'n="{folder}/$(basename "$e")"; if [ -d "$e" ]; then mkdir "$n"; else : > "$n"; fi; '
            'mount --bind "$e" "$n"; done',
        ]
    lines.append('exec "$@"')
    script = "; ".join(lines)
    return ["unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh", *switch]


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
