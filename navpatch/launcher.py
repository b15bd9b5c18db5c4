"""``navpatch up``: every service as its own process on loopback, around an in-process router.

Over 300 lines because ``Launcher`` is one supervisor whose steps share its children.

The launcher opens a Zenoh router session in its own process (no zenohd binary needed), then
starts each service as a fresh interpreter (``python -m navpatch.services.<name>``: never a fork
of a process holding a session) connected to it as a client. It waits for every service's
liveliness token, reports a service that dies, and on stop sends SIGTERM, then SIGKILL to what
is still running after a grace period, and closes the router session last.

Lifecycle (``navpatch.lifecycle``): each child runs in its own process group, so a terminal's
Ctrl-C reaches only the launcher, which stops the children itself; each child knows the
launcher's pid and dies with it, SIGKILL included. ``wait_ready`` fails at once with
``ServiceDied`` (the child's last error line) when a child dies before the graph is ready, and
with ``StartCancelled`` when its ``cancel`` event is set (Ctrl-C during start).

Deployment without Docker: a profile picks the services of one machine (``robot``: bridge,
fusion, patches, geometry; ``edge``: vlm, grounding), and a router configuration of ``deploy/zenoh``
makes the in-process router the one that machine's container would run, access control and TLS
link included (``navpatch.router``); with a secrets folder each service then connects as its own
user, its password read from ``<secrets>/<service>.password``. ``kill`` and ``restart`` single
services out (fault tests); ``workers`` runs several workers of a service (grounding).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from navpatch.lifecycle import ServiceDied, StartCancelled, last_error_line, launcher_env
from navpatch.nodes import SERVICES
from navpatch.router import PROFILE_DICTIONARY, Localisation, router_config
from navpatch.shared.keys import Keys
from navpatch.shared.zenoh_bus import ZenohSettings

log = logging.getLogger(__name__)

PROFILES: dict[str, tuple[str, ...]] = {
    "all": SERVICES,
    "robot": ("bridge", "fusion", "patches", "geometry"),
    "edge": ("vlm", "grounding"),
}
"""The services each machine of the robot/edge split runs (the compose file's profiles)."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def child_id(name: str, worker: str = "0") -> str:
    """How the launcher names a child: the service, or ``service.worker`` beyond worker 0."""
    return name if worker == "0" else f"{name}.{worker}"


LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
"""A peer's own listening endpoint: loopback, a port the system picks."""


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    worker: str = "0"
    reported: bool = False
    log_path: Path | None = None


@dataclass
class Launcher:
    """Starts a router and the services; use as a context manager."""

    config_path: str | None = None
    services: Sequence[str] = SERVICES
    robot_id: str = "robot0"
    port: int = 0
    log_dir: Path | None = None
    extra_env: dict[str, str] = field(default_factory=dict)
    workers: dict[str, int] = field(default_factory=dict)
    router_config_path: str | None = None
    profile: str = "all"
    secrets_dir: Path | None = None
    certs_dir: Path | None = None
    listen: list[str] | None = None
    connect: list[str] | None = None
    zenoh_mode: str = "client"
    """``client``: every service talks through the router; ``peer``: services meet at the router
    and then link to each other directly on loopback (one hop less each way: lower latency)."""
    children: dict[str, Child] = field(default_factory=dict)
    router: zenoh.Session | None = None
    _alive: set[tuple[str, str]] = field(default_factory=set)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def client_settings(self, user: str | None = None) -> ZenohSettings:
        """Settings of a client of this router (as ``user`` when the router checks passwords)."""
        if self.zenoh_mode == "peer":
            return ZenohSettings(mode="peer", connect=[self.endpoint], listen=[LOOPBACK_ANY_PORT])
        if user is None or self.secrets_dir is None:
            return ZenohSettings(mode="client", connect=[self.endpoint])
        secret = str(self.secrets_dir / f"{user}.password")
        return ZenohSettings(
            mode="client", connect=[self.endpoint], user=user, password_file=secret
        )

    def expected(self) -> set[tuple[str, str]]:
        return {(n, str(w)) for n in self.services for w in range(self.workers.get(n, 1))}

    def __enter__(self) -> Launcher:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> None:
        unknown = set(self.services) - set(SERVICES)
        if unknown:
            raise ValueError(f"unknown services {sorted(unknown)}; known: {', '.join(SERVICES)}")
        self.port = self.port or free_port()
        self._open_router()
        for name in self.services:
            for worker in range(self.workers.get(name, 1)):
                self.spawn(name, str(worker))

    def _open_router(self) -> None:
        self.router = zenoh.open(self._router_config())
        self._liveliness = self.router.liveliness().declare_subscriber(
            Keys(self.robot_id).key("alive", "**"), self._on_token, history=True
        )

    def _close_router(self) -> None:
        if self.router is not None:
            self._liveliness.undeclare()
            self.router.close()
            self.router = None

    def cut_router(self) -> None:
        """Take the router away (fault tests): every session loses the network."""
        self._close_router()
        with self._lock:
            self._alive.clear()

    def restore_router(self) -> None:
        """Bring the router back on the same endpoints; the clients reconnect by themselves."""
        self._open_router()

    def _router_config(self) -> zenoh.Config:
        if self.router_config_path is None:
            return ZenohSettings(mode="router", connect=[], listen=[self.endpoint]).to_zenoh()
        local = Localisation(self.secrets_dir, self.certs_dir, PROFILE_DICTIONARY.get(self.profile))
        listen = self.listen
        if listen is None:  # the file's endpoints, its tcp ones on this launcher's port
            cfg = router_config(self.router_config_path, local=local)
            listen = [
                _with_port(e, self.port) for e in json.loads(cfg.get_json("listen/endpoints"))
            ]
        return router_config(
            self.router_config_path, local=local, listen=listen, connect=self.connect
        )

    def spawn(self, name: str, worker: str = "0") -> None:
        env = dict(os.environ)
        env.update(self.extra_env)
        env["NAVPATCH_ZENOH__MODE"] = self.zenoh_mode
        env["NAVPATCH_ZENOH__CONNECT"] = json.dumps([self.endpoint])
        if self.zenoh_mode == "peer":
            env["NAVPATCH_ZENOH__LISTEN"] = json.dumps([LOOPBACK_ANY_PORT])
        env["NAVPATCH_ROBOT_ID"] = self.robot_id
        if self.secrets_dir is not None:
            env["NAVPATCH_ZENOH__USER"] = name
            env["NAVPATCH_ZENOH__PASSWORD_FILE"] = str(self.secrets_dir / f"{name}.password")
        cmd = [sys.executable, "-m", f"navpatch.services.{name}", "--worker", worker]
        if self.config_path:
            cmd += ["--config", str(self.config_path)]
        self.popen(name, worker, cmd, env)

    def popen(self, name: str, worker: str, cmd: list[str], env: dict[str, str]) -> Child:
        """Start one child: its own process group, bound to this launcher, its log file."""
        cid = child_id(name, worker)
        env = {**env, **launcher_env()}
        out, log_path = subprocess.DEVNULL, None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log_path = self.log_dir / f"{cid}.log"
            out = open(log_path, "ab")  # noqa: SIM115 - owned by the child
        try:
            proc = subprocess.Popen(
                cmd, env=env, stdout=out, stderr=subprocess.STDOUT, process_group=0
            )
        finally:
            if out is not subprocess.DEVNULL:
                out.close()  # the child has its own descriptor
        child = self.children[cid] = Child(name, proc, worker, log_path=log_path)
        log.info("started %s (pid %d)", cid, proc.pid)
        return child

    def kill(self, cid: str, sig: int = signal.SIGKILL, timeout_s: float = 10.0) -> None:
        """Send ``sig`` to one child (``child_id`` naming): SIGKILL, SIGSTOP, SIGCONT...

        After SIGKILL or SIGTERM, waits for the process to end and its liveliness token to go,
        so that a ``wait_ready`` after ``restart`` waits for the new process, not the old token.
        """
        child = self.children[cid]
        child.proc.send_signal(sig)
        if sig not in (signal.SIGKILL, signal.SIGTERM):
            return
        child.proc.wait(timeout_s)
        child.reported = True  # an intended death is not reported by check()
        deadline = time.monotonic() + timeout_s
        while (child.name, child.worker) in self.alive_workers():
            if time.monotonic() > deadline:
                raise TimeoutError(f"the liveliness token of {cid} outlived its process")
            time.sleep(0.02)

    def restart(self, cid: str) -> None:
        """Start a child again (after ``kill``) with the same service and worker."""
        child = self.children[cid]
        if child.proc.poll() is None:
            raise RuntimeError(f"{cid} is still running")
        self.spawn(child.name, child.worker)

    def _on_token(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        member = (parts[3], parts[4] if len(parts) > 4 else "0")
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(member)
            else:
                self._alive.discard(member)

    def alive(self) -> set[str]:
        """Services with at least one live worker (by their liveliness tokens)."""
        with self._lock:
            return {service for service, _ in self._alive}

    def alive_workers(self) -> set[tuple[str, str]]:
        with self._lock:
            return set(self._alive)

    def wait_ready(
        self,
        timeout_s: float = 30.0,
        *,
        members: set | None = None,
        cancel: threading.Event | None = None,
    ) -> None:
        """Block until every service (each worker) has declared its liveliness token; raise
        ``ServiceDied`` at once when a child dies first, ``StartCancelled`` on ``cancel``."""
        want = members if members is not None else self.expected()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for cid in self.check():
                child = self.children[cid]
                line = last_error_line(child.log_path)
                raise ServiceDied(cid, child.proc.returncode, line, child.log_path)
            if want <= self.alive_workers():
                return
            if cancel is not None and cancel.is_set():
                raise StartCancelled("start cancelled")
            time.sleep(0.05)
        missing = sorted(want - self.alive_workers())
        raise TimeoutError(f"services not up after {timeout_s:.0f} s: {missing}")

    def check(self) -> list[str]:
        """Names of services that died since the last check (each reported once)."""
        dead = []
        for cid, child in self.children.items():
            rc = child.proc.poll()
            if rc is not None and not child.reported:
                child.reported = True
                dead.append(cid)
                if rc == 0:  # a clean exit is news, not an error
                    log.info("service %s exited cleanly", cid)
                else:
                    log.error("service %s exited with code %s", cid, rc)
        return dead

    def stop(self, grace_s: float = 5.0) -> dict[str, int | None]:
        """SIGTERM every child, SIGKILL stragglers, close the router; the exit codes."""
        for child in self.children.values():
            if child.proc.poll() is None:
                child.proc.send_signal(signal.SIGCONT)  # a stopped child cannot handle SIGTERM
                child.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for cid, child in self.children.items():
            try:
                child.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.error("service %s ignored SIGTERM; killing it", cid)
                child.proc.kill()
                child.proc.wait()
        codes = {cid: c.proc.returncode for cid, c in self.children.items()}
        self._close_router()
        return codes


def _with_port(endpoint: str, port: int) -> str:
    """``tcp/host:p`` -> ``tcp/host:port``; other endpoints unchanged."""
    if not endpoint.startswith("tcp/"):
        return endpoint
    host = endpoint[len("tcp/") :].rsplit(":", 1)[0]
    return f"tcp/{host}:{port}"
