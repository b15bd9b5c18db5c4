"""The lifecycle helpers that need no process: a log's last error line, the router watch's rule,
the default log folder."""

import asyncio
import contextlib

from navpatch.lifecycle import default_log_dir, last_error_line, watch_router

TRACEBACK_LOG = """\
2026-12-18 03:51:40,001 INFO navpatch: effective configuration of fusion:
{
  "robot_id": "robot0"
}
Traceback (most recent call last):
  File "/x/navpatch/services/fusion/node.py", line 40, in __init__
    grid = load_map(cfg.map_yaml)
           ^^^^^^^^^^^^^^^^^^^^^^
ValueError: cannot read map YAML /nowhere/map.yaml: [Errno 2] No such file or directory
"""


def test_the_exception_line_ends_a_traceback(tmp_path):
    log = tmp_path / "fusion.log"
    log.write_text(TRACEBACK_LOG)
    assert last_error_line(log) == (
        "ValueError: cannot read map YAML /nowhere/map.yaml: [Errno 2] No such file or directory"
    )


def test_an_error_line_wins_over_later_info_lines(tmp_path):
    log = tmp_path / "vlm.log"
    log.write_text(
        "t INFO vlm: starting\nt ERROR vlm: script /s.yaml not found\nt INFO vlm: stopped\n\n"
    )
    assert last_error_line(log) == "t ERROR vlm: script /s.yaml not found"


def test_without_an_error_word_the_last_line_is_shown(tmp_path):
    log = tmp_path / "a.log"
    log.write_text("one\ntwo\n")
    assert last_error_line(log) == "two"
    assert last_error_line(tmp_path / "none.log") is None
    assert last_error_line(None) is None


def test_default_log_dir_is_under_the_state_folder(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    path = default_log_dir(now=0.0)  # 1970-01-01 00:00:00 UTC
    assert path.parent == tmp_path / "navpatch" / "logs"
    assert path.name.startswith("up-19700101T000000Z-")


class _Enough(Exception):
    """Ends a watch that has run for the time a test asked."""


def run_watch(pattern, lost_s: float, step_s: float = 0.125, until_s: float = 4.0):
    """Feed ``watch_router`` a router that is there per ``pattern(t)``, polled every ``step_s``
    of a fake clock (no real waiting) until ``until_s``; the clock times it gave up at."""
    polls, called = [0], []

    def now() -> float:
        return polls[0] * step_s  # steps of 1/8 s: exact, so the times compare exactly

    def has_router() -> bool:
        polls[0] += 1
        if now() > until_s:
            raise _Enough
        return pattern(now())

    with contextlib.suppress(_Enough):
        asyncio.run(watch_router(has_router, lost_s, lambda: called.append(now()), 0.0, now))
    return called


def test_a_short_cut_is_ridden_out():
    assert run_watch(lambda t: not (1.0 <= t < 2.0), lost_s=2.5) == []


def test_a_router_gone_for_good_ends_the_service_once():
    # gone from 1.0 s on, given up 1.5 s later, at the first poll that reaches it
    assert run_watch(lambda t: t < 1.0, lost_s=1.5) == [2.5]
    assert run_watch(lambda t: t < 1.0, lost_s=1.45) == [2.5]
