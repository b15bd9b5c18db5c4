"""``navpatch up --config deploy/navpatch.example.yaml`` (from the repository root, as the README
says): every service reaches ready on the example's files, and Ctrl-C stops them with status 0."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from test_up import read_until
from testkit import reader

from navpatch.launcher import free_port

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


def test_up_with_the_example_config(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("NAVPATCH_")}
    cmd = [sys.executable, "-m", "navpatch.cli", "up", "--config", "deploy/navpatch.example.yaml"]
    cmd += ["--port", str(free_port()), "--log-dir", str(tmp_path)]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
    seen: list[str] = []
    try:
        read_until(reader(proc), r"\bup\b.*Ctrl-C", 90, seen)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0, "".join(seen)
    finally:
        if proc.poll() is None:
            proc.kill()
    for name in ("vlm", "fusion"):  # the two that died on the example's former paths
        assert f"{name}[0] up" in (tmp_path / f"{name}.log").read_text()
