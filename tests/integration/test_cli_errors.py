"""Every bad input a newcomer makes gets one line, ``error: <file>:<field or line>: <what>``.

Table-driven: each case writes its input files, runs the ``navpatch`` app as the console script
does (in this process: ``app(args)``, which is what the script calls; a subprocess where the
entry point itself is under test, for ``run``, ``--debug`` and Ctrl-C) and asserts the exit
status (1 for a user's mistake, 2 for usage, 130 for Ctrl-C), the one line naming the file and
the field, no traceback, and no output folder left by a run refused at its start.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh

from navpatch.cli import app
from navpatch.cli_errors import App
from navpatch.shared.zenoh_bus import ZenohSettings
from navpatch.sim.layout import LAYOUT_DIR


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def mixed_a(edit) -> str:
    return edit((LAYOUT_DIR / "mixed_a.yaml").read_text())


def colour_typo(text: str) -> str:  # a typo'd key on the second object (list index 1)
    head = "  - name: cone_2\n"
    return text.replace(head, head + "    colour_rgb: [1, 2, 3]\n")


def goal_in_wall(text: str) -> str:
    return text.replace("goal: {x_m: 9.0, y_m: 2.5", "goal: {x_m: 6.0, y_m: 0.95")


@dataclass
class Case:
    id: str
    args: list[str]
    status: int
    expect: list[str]
    files: dict[str, str] = field(default_factory=dict)
    env: dict[str, str] = field(default_factory=dict)
    absent: str | None = None  # a path the refused run must not have made


NO_ROUTER = f"tcp/127.0.0.1:{free_port()}"
# fmt: off
CASES = [  # id, arguments, exit status, what the one line holds, files, environment, absent
    Case("typo'd key", ["config", "-c", "c.yaml"], 1, ["c.yaml:patches.bogus: unknown key"],
         {"c.yaml": "patches:\n  bogus: 1\n"}),
    Case("typo'd key, a close one", ["config", "-c", "c.yaml"], 1,
         ["c.yaml:geometry.cluster_distanse_m: unknown key (did you mean cluster_distance_m?)"],
         {"c.yaml": "geometry:\n  cluster_distanse_m: 0.2\n"}),
    Case("wrong type", ["config", "-c", "c.yaml"], 1,
         ["c.yaml:patches.lifetime_s: Input should be a valid number", "'abc'"],
         {"c.yaml": "patches:\n  lifetime_s: abc\n"}),
    Case("negative rate", ["config", "-c", "c.yaml"], 1,
         ["c.yaml:fusion.publish_rate_hz: Input should be greater than 0, got -5"],
         {"c.yaml": "fusion:\n  publish_rate_hz: -5\n"}),
    Case("YAML syntax", ["config", "-c", "c.yaml"], 1, ["c.yaml:3:1: YAML syntax"],
         {"c.yaml": "patches:\n  lifetime_s: [1,\n"}),
    Case("not a mapping", ["config", "-c", "c.yaml"], 1, ["c.yaml: a configuration file must"],
         {"c.yaml": "- 1\n"}),
    Case("NAVPATCH_CONFIG missing", ["config"], 1,
         ["missing.yaml: no such configuration file (NAVPATCH_CONFIG)"],
         env={"NAVPATCH_CONFIG": "missing.yaml"}),
    Case("NAVPATCH_CONFIG a folder", ["config"], 1, ["is a folder, not a configuration file"],
         env={"NAVPATCH_CONFIG": "."}),
    Case("bad environment value", ["config"], 1,
         ["environment (NAVPATCH_FUSION__PUBLISH_RATE_HZ):fusion.publish_rate_hz"],
         env={"NAVPATCH_FUSION__PUBLISH_RATE_HZ": "-1"}),
    Case("--config a folder", ["config", "-c", "."], 2, ["--config/-c: file '.' is a directory"]),
    Case("layout object by name", ["sim", "demo", "--out", "o", "--layout", "l.yaml"], 1,
         ["l.yaml:objects.cone_2.colour_rgb: unknown key (did you mean color_rgb?)"],
         {"l.yaml": mixed_a(colour_typo)},
         absent="o"),
    Case("goal inside a wall", ["sim", "demo", "--out", "o", "--layout", "l.yaml"], 1,
         ["l.yaml: layout Mixed-A: goal lies inside partition_south"],
         {"l.yaml": mixed_a(goal_in_wall)}, absent="o"),
    Case("layout YAML syntax", ["sim", "demo", "--out", "o", "--layout", "l.yaml"], 1,
         ["l.yaml:2:1: YAML syntax"], {"l.yaml": "name: [\n"}, absent="o"),
    Case("negative --timeout-s", ["sim", "demo", "--out", "o", "--timeout-s", "-5"], 2,
         ["--timeout-s: -5 s: a trial needs a positive timeout"], absent="o"),
    Case("--out is a file", ["replay", "--synthetic", "--out", "f.txt"], 1,
         ["f.txt: --out must be a folder"], {"f.txt": "x"}),
    Case("--out under a file", ["replay", "--synthetic", "--out", "f.txt/run"], 1,
         ["f.txt/run: --out: f.txt is a file"], {"f.txt": "x"}),
    Case("bench --out is a file", ["bench", "latency", "--out", "f.txt"], 1,
         ["f.txt: --out must be a folder"], {"f.txt": "x"}),
    Case("--out unwritable", ["replay", "--synthetic", "--out", "/proc/navpatch_out"], 1,
         ["/proc/navpatch_out: --out: cannot write in /proc"]),
    Case("unknown --transport", ["replay", "--synthetic", "--out", "o", "--transport", "tcp"],
         2, ["--transport: 'tcp' is not one of 'zenoh', 'inproc'"], absent="o"),
    Case("unknown --strategy", ["up", "--strategy", "best"], 2,
         ["--strategy: 'best' is not one of 'frame-wise'", "'navpatch-plus'"]),
    Case("unknown --perception", ["up", "--perception", "gpt"], 2,
         ["--perception: 'gpt' is not one of 'scripted', 'real'"]),
    Case("unknown --profile", ["up", "--profile", "laptop"], 2,
         ["--profile: 'laptop' is not one of 'all', 'robot', 'edge'"]),
    Case("garbage MCAP", ["replay", "bad.mcap", "--out", "o"], 1,
         ["bad.mcap: not a readable rosbag2 or MCAP"], {"bad.mcap": "garbage"}, absent="o"),
    Case("garbage bag folder", ["replay", "bag", "--out", "o"], 1,
         ["bag: not a readable rosbag2 or MCAP"], {"bag/metadata.yaml": "rosbag2: 7\n"},
         absent="o"),
    Case("record: no router", ["record", "--out", "r.mcap", "--duration", "1"], 1,
         [f"{NO_ROUTER}: no Zenoh router answers; start one (navpatch up)"],
         env={"NAVPATCH_ZENOH__CONNECT": f'["{NO_ROUTER}"]'}, absent="r.mcap"),
    Case("no such command", ["fly"], 2, ["No such command 'fly'"]),
    Case("view: --save not .rrd", ["view", "--save", "v.txt"], 2,
         ["--save: must name a .rrd file"], absent="v.txt"),
    Case("view: --save and --web", ["view", "--save", "v.rrd", "--web"], 2,
         ["--save: records without a viewer; give --save or --web"], absent="v.rrd"),
    Case("view: --save exists", ["view", "--save", "v.rrd"], 2, ["--save: v.rrd exists already"],
         {"v.rrd": "x"}),
    Case("view: no router", ["view", "--save", "v.rrd", "--duration", "1"], 1,
         [f"{NO_ROUTER}: no Zenoh router answers; start one (navpatch up)"],
         env={"NAVPATCH_ZENOH__CONNECT": f'["{NO_ROUTER}"]'}, absent="v.rrd"),
    Case("replay: --rerun not .rrd", ["replay", "--synthetic", "--out", "o", "--rerun", "r.txt"],
         2, ["--rerun: must name a .rrd file"], absent="o"),
    Case("sim demo: --rerun under a file", ["sim", "demo", "--out", "o", "--rerun", "f.txt/r.rrd"],
         1, ["f.txt: --rerun must be a folder"], {"f.txt": "x"}, absent="o"),
]
# fmt: on


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("NAVPATCH_CONFIG", raising=False)
    monkeypatch.setattr(App, "debug", False)
    return tmp_path


def run_app(args: list[str]) -> int:
    with pytest.raises(SystemExit) as exit_:
        app(args, prog_name="navpatch")
    return exit_.value.code


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_line(case: Case, in_tmp: Path, monkeypatch, capsys):
    for name, text in case.files.items():
        (in_tmp / name).parent.mkdir(parents=True, exist_ok=True)
        (in_tmp / name).write_text(text)
    for key, val in case.env.items():
        monkeypatch.setenv(key, val)
    status = run_app(case.args)
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("error: ")]
    assert (status, len(errors)) == (case.status, 1), err
    assert err.splitlines()[-1] == errors[0] and "Traceback" not in err, err
    for text in case.expect:
        assert text in errors[0], err
    if case.absent:
        assert not (in_tmp / case.absent).exists()


def test_port_taken_names_port_option(in_tmp: Path, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        status = run_app(["up", "--port", str(port)])
    err = capsys.readouterr().err
    assert status == 1 and err.count("\n") == 1, err
    assert f"error: 127.0.0.1:{port}: port {port} is taken" in err and "--port N" in err


def test_record_without_messages_fails_and_leaves_no_file(in_tmp: Path, monkeypatch, capsys):
    port = free_port()
    settings = ZenohSettings(mode="router", connect=[], listen=[f"tcp/127.0.0.1:{port}"])
    router = zenoh.open(settings.to_zenoh())  # a router with nothing publishing
    try:
        monkeypatch.setenv("NAVPATCH_ZENOH__CONNECT", f'["tcp/127.0.0.1:{port}"]')
        status = run_app(["record", "--out", "r.mcap", "--duration", "0.3"])
    finally:
        router.close()
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert status == 1 and err.startswith("error: r.mcap: no message arrived"), err
    assert not (in_tmp / "r.mcap").exists()


def test_view_without_messages_fails_and_leaves_no_file(in_tmp: Path, monkeypatch, capsys):
    port = free_port()
    settings = ZenohSettings(mode="router", connect=[], listen=[f"tcp/127.0.0.1:{port}"])
    router = zenoh.open(settings.to_zenoh())  # a router with nothing publishing
    try:
        monkeypatch.setenv("NAVPATCH_ZENOH__CONNECT", f'["tcp/127.0.0.1:{port}"]')
        status = run_app(["view", "--save", "v.rrd", "--duration", "0.3"])
    finally:
        router.close()
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert status == 1 and err.startswith("error: v.rrd: no message arrived"), err
    assert not (in_tmp / "v.rrd").exists()


def test_view_without_a_display_says_what_to_use(in_tmp: Path, monkeypatch, capsys):
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    status = run_app(["view", "--connect", NO_ROUTER])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1 and len(err) == 1, err
    assert (
        err[0] == "error: no display for the native viewer; use --web (a browser) or --save F.rrd"
    )


def navpatch(args: list[str], cwd: Path, **env: str) -> subprocess.Popen:
    full = {**os.environ, "NAVPATCH_CONFIG": "", **env}
    cmd = [sys.executable, "-c", "from navpatch.cli import app; app(prog_name='navpatch')", *args]
    return subprocess.Popen(cmd, cwd=cwd, env=full, stderr=subprocess.PIPE, text=True)


def test_entry_point_run_without_router_and_debug(tmp_path: Path):
    (tmp_path / "c.yaml").write_text("patches: {lifetime_s: [1,\n")
    connect = {"NAVPATCH_ZENOH__CONNECT": f'["{NO_ROUTER}"]'}
    runs = {
        "run": navpatch(["run", "fusion"], tmp_path, **connect),
        "plain": navpatch(["config", "-c", "c.yaml"], tmp_path),
        "debug": navpatch(["--debug", "config", "-c", "c.yaml"], tmp_path),
    }
    out = {k: (p.wait(60), p.stderr.read()) for k, p in runs.items()}
    status, err = out["run"]
    assert status == 1 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith(f"error: {NO_ROUTER}: no Zenoh router")
    assert out["plain"] == (
        1,
        "error: c.yaml:2:1: YAML syntax: did not find expected node content\n",
    )
    status, err = out["debug"]
    assert status == 1 and "Traceback (most recent call last)" in err and "UserError" in err


def test_ctrl_c_exits_130(tmp_path: Path):
    fifo = tmp_path / "c.yaml"
    os.mkfifo(fifo)  # reading it blocks: the command waits as a long one would
    proc = navpatch(["config", "-c", str(fifo)], tmp_path)
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(30) == 130
    assert "Traceback" not in proc.stderr.read()


def test_choices_match_their_sources():
    from navpatch.launcher import PROFILES
    from navpatch.options import Perception, Profile, Strategy
    from navpatch.perception_mode import PERCEPTION
    from navpatch.services.patches.config import STRATEGY_NAMES

    assert [p.value for p in Profile] == list(PROFILES)
    assert [p.value for p in Perception] == list(PERCEPTION)
    assert [s.value for s in Strategy] == list(STRATEGY_NAMES)
