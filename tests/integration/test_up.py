"""``navpatch up``: every service as its own process; a dead one is reported; Ctrl-C stops all."""

import os
import queue
import re
import signal
import subprocess
import sys
import time

import pytest
from testkit import reader

from navpatch.launcher import free_port

pytestmark = pytest.mark.integration


def read_until(lines: queue.Queue, pattern: str, timeout_s: float, seen: list[str]) -> re.Match:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.1)
        except queue.Empty:
            continue
        seen.append(line)
        m = re.search(pattern, line)
        if m:
            return m
    raise AssertionError(f"no {pattern!r} in:\n{''.join(seen)}")


def test_up_reports_a_dead_service_and_stops_cleanly(tmp_path):
    port = free_port()
    cmd = [
        sys.executable,
        "-m",
        "navpatch.cli",
        "up",
        "--port",
        str(port),
        "--log-dir",
        str(tmp_path),
    ]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    seen: list[str] = []
    lines = reader(proc)
    try:
        pids = {}
        for _ in range(6):
            m = read_until(lines, r"started (\w+) \(pid (\d+)\)", 30, seen)
            pids[m[1]] = int(m[2])
        read_until(lines, r"up.*Ctrl-C", 60, seen)
        os.kill(pids["geometry"], signal.SIGKILL)
        read_until(lines, r"service geometry died", 10, seen)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    for pid in pids.values():  # every child is gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    time.sleep(0.2)
    while not lines.empty():
        seen.append(lines.get())
    assert "stopped:" in "".join(seen)
    assert "geometry[0] up" in (tmp_path / "geometry.log").read_text()
