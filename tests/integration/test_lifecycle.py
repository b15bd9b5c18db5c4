"""Service lifecycle: no orphans after SIGKILL, no duplicate workers, no stall at a dead start.

Each test runs the real command line (``navpatch up``, ``navpatch run``, ``navpatch sim demo``)
as separate processes over Zenoh on loopback, and checks what another process can see: pids
that are gone, exit statuses, the lines on stderr, the files written.
"""

import json
import os
import queue
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh
from test_up import read_until
from testkit import gone, reader

from navpatch.launcher import free_port
from navpatch.shared.zenoh_bus import ZenohSettings

pytestmark = pytest.mark.integration
NAVPATCH = [sys.executable, "-m", "navpatch.cli"]


def wait_gone(pids, timeout_s: float) -> list[int]:
    """The pids still alive after ``timeout_s`` (empty: all gone)."""
    deadline = time.monotonic() + timeout_s
    while (alive := [p for p in pids if not gone(p)]) and time.monotonic() < deadline:
        time.sleep(0.1)
    return alive


def start_up(tmp_path, *args, env=None):
    """``navpatch up`` with the state folder in ``tmp_path``; its stderr lines and the env."""
    env = {**os.environ, "XDG_STATE_HOME": str(tmp_path / "state"), **(env or {})}
    proc = subprocess.Popen([*NAVPATCH, "up", *args], stderr=subprocess.PIPE, text=True, env=env)
    return proc, reader(proc)


def started_pids(lines: queue.Queue, n: int, seen: list[str]) -> dict[str, int]:
    pids = {}
    for _ in range(n):
        m = read_until(lines, r"started (\S+) \(pid (\d+)\)", 30, seen)
        pids[m[1]] = int(m[2])
    return pids


def drain(lines: queue.Queue, seen: list[str]) -> str:
    time.sleep(0.2)
    while not lines.empty():
        seen.append(lines.get())
    return "".join(seen)


def test_sigkill_of_up_takes_its_services_along(tmp_path):
    port = free_port()
    proc, lines = start_up(tmp_path, "--port", str(port), "--services", "geometry,patches,fusion")
    seen: list[str] = []
    pids: dict[str, int] = {}
    try:
        pids = started_pids(lines, 3, seen)
        read_until(lines, r"up.*Ctrl-C", 60, seen)
        assert not any(gone(p) for p in pids.values())  # running while their launcher runs
        proc.kill()
        proc.wait(10)
        t0 = time.monotonic()
        assert wait_gone(pids.values(), 5.0) == []
        print(f"services gone {time.monotonic() - t0:.2f} s after SIGKILL of up")
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in pids.values():
            if not gone(pid):
                os.kill(pid, signal.SIGKILL)


def test_a_duplicate_worker_id_is_refused(tmp_path):
    port = free_port()
    proc, lines = start_up(tmp_path, "--port", str(port), "--services", "geometry")
    seen: list[str] = []
    env = {**os.environ, "NAVPATCH_ZENOH__CONNECT": json.dumps([f"tcp/127.0.0.1:{port}"])}
    try:
        pid = started_pids(lines, 1, seen)["geometry"]
        read_until(lines, r"up.*Ctrl-C", 60, seen)
        dup = subprocess.run(
            [*NAVPATCH, "run", "geometry"], env=env, capture_output=True, text=True, timeout=30
        )
        assert dup.returncode == 1
        last = dup.stderr.strip().splitlines()[-1]
        assert last.startswith("error: geometry[0] of robot0 is already running")
        assert "Traceback" not in dup.stderr
        assert not gone(pid)  # the graph's own geometry goes on
        other = subprocess.Popen(  # another worker id is welcome
            [*NAVPATCH, "run", "geometry", "--worker", "1"],
            env=env,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            read_until(reader(other), r"geometry\[1\] up", 30, [])
            other.send_signal(signal.SIGTERM)
            assert other.wait(15) == 0
        finally:
            if other.poll() is None:
                other.kill()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_service_dying_at_start_aborts_up_with_its_error_line(tmp_path):
    config = tmp_path / "bad_map.yaml"
    config.write_text(f"fusion:\n  map_yaml: {tmp_path / 'missing' / 'map.yaml'}\n")
    port = free_port()
    t0 = time.monotonic()
    proc, lines = start_up(
        tmp_path, "--port", str(port), "--services", "geometry,fusion", "--config", str(config)
    )
    seen: list[str] = []
    try:
        log_dir = Path(read_until(lines, r"service logs: (\S+)", 30, seen)[1])
        pids = started_pids(lines, 2, seen)
        assert proc.wait(45) == 1
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    text = drain(lines, seen)
    missing = str(tmp_path / "missing" / "map.yaml")
    error = next(ln for ln in text.splitlines() if ln.startswith("error: service fusion"))
    assert error.startswith("error: service fusion exited with code 1 at start: ")
    assert missing in error  # the service's own last error line names the missing map
    assert "Traceback" not in text
    assert log_dir.is_relative_to(tmp_path / "state" / "navpatch" / "logs")
    assert missing in (log_dir / "fusion.log").read_text()
    assert wait_gone(pids.values(), 5.0) == []  # geometry was stopped too
    print(f"up exited {took:.1f} s after it started")


def test_ctrl_c_during_start_stops_everything_with_130(tmp_path):
    proc, lines = start_up(tmp_path, "--port", str(free_port()), "--services", "geometry,fusion")
    seen: list[str] = []
    try:
        pids = started_pids(lines, 2, seen)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
    text = drain(lines, seen)
    assert "interrupted during start" in text and "Traceback" not in text
    assert wait_gone(pids.values(), 5.0) == []


def test_a_service_leaves_when_its_router_is_gone(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = zenoh.open(ZenohSettings(mode="router", connect=[], listen=[endpoint]).to_zenoh())
    env = {
        **os.environ,
        "NAVPATCH_ZENOH__CONNECT": json.dumps([endpoint]),
        "NAVPATCH_SERVICE__ROUTER_LOST_EXIT_S": "1.5",
    }
    proc = subprocess.Popen(
        [*NAVPATCH, "run", "geometry"], env=env, stderr=subprocess.PIPE, text=True
    )
    seen: list[str] = []
    try:
        lines = reader(proc)
        read_until(lines, r"geometry\[0\] up", 30, seen)
        time.sleep(0.5)
        assert proc.poll() is None  # with its router, it stays
    finally:
        router.close()
    t0 = time.monotonic()
    try:
        assert proc.wait(15) == 1
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "no router for 1.5 s" in drain(lines, seen)
    assert took >= 1.5
    print(f"geometry left {took:.1f} s after its router closed")


def test_ctrl_c_to_the_group_of_sim_demo_writes_an_interrupted_report(tmp_path):
    out = tmp_path / "demo"
    cmd = [*NAVPATCH, "sim", "demo", "--transport", "inproc", "--timeout-s", "60", "--out"]
    proc = subprocess.Popen(
        [*cmd, str(out)], stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    seen: list[str] = []
    lines = reader(proc)
    try:
        read_until(lines, r"Ctrl-C stops", 60, seen)
        time.sleep(3.0)  # into the trial
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal delivers Ctrl-C
        assert proc.wait(30) == 130
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    report = json.loads((out / "report.json").read_text())
    assert report["interrupted"] is True
    assert report["ended_by"] == "interrupted" and report["failure"] == "interrupted"
    assert report["timeout"] is False
    assert 0 <= report["sim_time_s"] < 60
    assert "Traceback" not in drain(lines, seen)
