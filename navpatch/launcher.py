"""``navpatch up``: every service as its own process on loopback, around an in-process router.

The launcher opens a Zenoh router session in its own process (no zenohd binary needed), then
starts each service as a fresh interpreter (``python -m navpatch.services.<name>``: never a fork
of a process holding a session) connected to it as a client. It waits for every service's
liveliness token, reports a service that dies, and on stop sends SIGTERM, then SIGKILL to what
is still running after a grace period, and closes the router session last.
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

from navpatch.nodes import SERVICES
from navpatch.shared.keys import Keys
from navpatch.shared.zenoh_bus import ZenohSettings

log = logging.getLogger(__name__)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    reported: bool = False


@dataclass
class Launcher:
    """Starts a router and the services; use as a context manager."""

    config_path: str | None = None
    services: Sequence[str] = SERVICES
    robot_id: str = "robot0"
    port: int = 0
    log_dir: Path | None = None
    extra_env: dict[str, str] = field(default_factory=dict)
    children: dict[str, Child] = field(default_factory=dict)
    router: zenoh.Session | None = None
    _alive: set[str] = field(default_factory=set)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def client_settings(self) -> ZenohSettings:
        return ZenohSettings(mode="client", connect=[self.endpoint])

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
        router_cfg = ZenohSettings(mode="router", connect=[], listen=[self.endpoint])
        self.router = zenoh.open(router_cfg.to_zenoh())
        keys = Keys(self.robot_id)
        self._liveliness = self.router.liveliness().declare_subscriber(
            keys.key("alive", "**"), self._on_token, history=True
        )
        for name in self.services:
            self.spawn(name)

    def spawn(self, name: str, worker: str = "0") -> None:
        env = dict(os.environ)
        env.update(self.extra_env)
        env["NAVPATCH_ZENOH__MODE"] = "client"
        env["NAVPATCH_ZENOH__CONNECT"] = json.dumps([self.endpoint])
        env["NAVPATCH_ROBOT_ID"] = self.robot_id
        cmd = [sys.executable, "-m", f"navpatch.services.{name}", "--worker", worker]
        if self.config_path:
            cmd += ["--config", str(self.config_path)]
        out = subprocess.DEVNULL
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self.log_dir / f"{name}.log", "ab")  # noqa: SIM115 - owned by the child
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
        self.children[name] = Child(name, proc)
        log.info("started %s (pid %d)", name, proc.pid)

    def _on_token(self, sample: zenoh.Sample) -> None:
        service = str(sample.key_expr).split("/")[3]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(service)
            else:
                self._alive.discard(service)

    def alive(self) -> set[str]:
        with self._lock:
            return set(self._alive)

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        """Block until every service has declared its liveliness token."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.check()
            if set(self.services) <= self.alive():
                return
            time.sleep(0.05)
        missing = sorted(set(self.services) - self.alive())
        raise TimeoutError(f"services not up after {timeout_s:.0f} s: {missing}")

    def check(self) -> list[str]:
        """Names of services that died since the last check (each reported once)."""
        dead = []
        for child in self.children.values():
            rc = child.proc.poll()
            if rc is not None and not child.reported:
                child.reported = True
                dead.append(child.name)
                log.error("service %s exited with code %s", child.name, rc)
        return dead

    def stop(self, grace_s: float = 5.0) -> dict[str, int | None]:
        """SIGTERM every child, SIGKILL stragglers, close the router; the exit codes."""
        for child in self.children.values():
            if child.proc.poll() is None:
                child.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for child in self.children.values():
            try:
                child.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.error("service %s ignored SIGTERM; killing it", child.name)
                child.proc.kill()
                child.proc.wait()
        codes = {c.name: c.proc.returncode for c in self.children.values()}
        if self.router is not None:
            self._liveliness.undeclare()
            self.router.close()
            self.router = None
        return codes
