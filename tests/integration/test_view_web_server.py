"""``navpatch view --web``'s Rerun server goes with the view, even when the view is SIGKILLed.

The server is Rerun's own binary, which never watches its parent: without the parent-death
signal armed for it (``navpatch.lifecycle.bound_command``) a killed view left it serving, with
its ports taken. Needs no browser: the server's process is found among the view's children.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh
from testkit import gone, poll

from navpatch.launcher import free_port
from navpatch.shared.zenoh_bus import ZenohSettings

pytestmark = pytest.mark.integration
NAVPATCH = str(Path(sys.executable).with_name("navpatch"))


def children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc, every thread's list)."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(c) for c in (task / "children").read_text().split()]
    return found


def exe(pid: int) -> str:
    try:
        return os.readlink(f"/proc/{pid}/exe")
    except OSError:
        return ""


def test_sigkill_of_the_view_takes_its_web_server_along(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router_cfg = ZenohSettings(mode="router", connect=[], listen=[endpoint]).to_zenoh()
    log = tmp_path / "view.log"
    with zenoh.open(router_cfg), log.open("w") as err:
        cmd = [NAVPATCH, "view", "--web", "--connect", endpoint]
        cmd += ["--web-port", str(free_port()), "--grpc-port", str(free_port())]
        view = subprocess.Popen(cmd, stderr=err)
        server = None
        try:
            assert poll(lambda: "web viewer: " in log.read_text(), 60), log.read_text()
            servers = [c for c in children(view.pid) if Path(exe(c)).name == "rerun"]
            assert len(servers) == 1, (children(view.pid), log.read_text())
            server = servers[0]
            view.send_signal(signal.SIGKILL)
            view.wait(10)
            assert poll(lambda: gone(server), 10), f"the Rerun server {server} outlived the view"
        finally:
            if view.poll() is None:
                view.kill()
                view.wait()
            if server is not None and not gone(server):
                os.kill(server, signal.SIGKILL)
