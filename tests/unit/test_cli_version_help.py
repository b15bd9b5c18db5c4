"""``navpatch --version`` prints the package's version; ``-h`` is ``--help`` on every command."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import version

import pytest


def navpatch(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "navpatch.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


def test_version():
    done = navpatch("--version")
    assert done.returncode == 0
    assert done.stdout.strip() == f"navpatch {version('navpatch')}"


@pytest.mark.parametrize(
    "command", [[], ["replay"], ["record"], ["up"], ["sim", "demo"], ["bench", "grounding"]]
)
def test_short_help(command):
    done = navpatch(*command, "-h")
    assert done.returncode == 0, done.stderr
    assert "Usage: " in done.stdout and "--help" in done.stdout
