"""The one-way layers of pyproject.toml's ``[tool.importlinter]`` contract hold, and break on a
violation.

``navpatch.services``, ``navpatch.shared`` and ``navpatch.sim`` live in top-level folders mapped
by ``package-dir``; import-linter (grimp) finds a package's modules by walking its one folder, so
``lint-imports`` runs here on a view of the package in one tree: ``navpatch/`` whose entries are
symbolic links to the real files and folders, with ``services``, ``shared`` and ``sim`` beside
them. A violation is checked by copying one real module into the view with an import appended.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGE = {
    **{p.name: p for p in (REPO / "navpatch").iterdir() if p.name != "__pycache__"},
    "services": REPO / "services",
    "shared": REPO / "shared",
    "sim": REPO / "sim",
}
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def mirror(entries: dict[str, Path], dst: Path, append: dict[str, str], rel: str = "") -> None:
    """``dst`` holding links to ``entries``; a file named in ``append`` (path in the package)
    is copied instead with that line added, and the folders above it are mirrored."""
    dst.mkdir()
    for name, src in entries.items():
        path = f"{rel}{name}"
        if not any(a == path or a.startswith(f"{path}/") for a in append):
            (dst / name).symlink_to(src, target_is_directory=src.is_dir())
        elif src.is_dir():
            children = {p.name: p for p in src.iterdir() if p.name != "__pycache__"}
            mirror(children, dst / name, append, f"{path}/")
        else:
            (dst / name).write_text(f"{src.read_text()}\n{append[path]}\n")


def lint_imports(tmp: Path, append: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """``lint-imports`` with the repository's contract on a view of the package in ``tmp``."""
    mirror(PACKAGE, tmp / "navpatch", append or {})
    env = {**os.environ, "PYTHONPATH": str(tmp)}  # the view before the editable install's finder
    cmd = [str(LINT_IMPORTS), str(REPO / "pyproject.toml"), "--no-cache"]
    return subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=120)


def test_the_layers_hold(tmp_path):
    run = lint_imports(tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "2 kept, 0 broken" in run.stdout  # the layers, and no rerun in the pipeline
    assert "Analyzed" in run.stdout and "services" not in run.stderr


@pytest.mark.parametrize(
    ("module", "line", "broken"),
    [
        # a service starting from the CLI instead of the runtime
        ("services/vlm/__main__.py", "import navpatch.cli", "navpatch.services.vlm.__main__ ->"),
        # the production node factory loading the simulator's backends
        ("nodes.py", "import navpatch.sim.backends", "navpatch.nodes -> navpatch.sim"),
        # a service reading the test world, the scripted backends included (no exception left)
        ("services/grounding/core.py", "import navpatch.synthetic", "navpatch.services.grounding"),
        (
            "services/vlm/scripted.py",
            "import navpatch.synthetic.scenario",
            "navpatch.services.vlm.scripted -> navpatch.synthetic.scenario",
        ),
        ("shared/bus.py", "import navpatch.services.vlm.core", "navpatch.shared.bus ->"),
        ("runtime.py", "import navpatch.replay", "navpatch.runtime -> navpatch.replay"),
        # the figures reading the simulator's tables instead of the JSON they draw
        ("plots.py", "import navpatch.sim.paper", "navpatch.plots -> navpatch.sim.paper"),
        # the Rerun view below the tools that hook it in
        ("view/sink.py", "import navpatch.replay", "navpatch.view.sink -> navpatch.replay"),
        # rerun (the view extra) in a service, the shared layer or the runtime
        ("shared/bus.py", "import rerun", "navpatch.shared.bus -> rerun"),
        ("services/fusion/core.py", "import rerun", "navpatch.services.fusion.core -> rerun"),
        ("runtime.py", "import rerun.blueprint", "navpatch.runtime -> rerun"),
    ],
)
def test_a_violation_breaks_the_contract(tmp_path, module, line, broken):
    run = lint_imports(tmp_path, {module: line})
    assert run.returncode == 1, run.stdout + run.stderr
    kept, n_broken = map(int, re.search(r"(\d+) kept, (\d+) broken", run.stdout).groups())
    # of the two contracts, one or both: an upward import may also reach rerun through the view
    assert n_broken >= 1 and kept + n_broken == 2, run.stdout
    assert broken in run.stdout
