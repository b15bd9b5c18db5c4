"""How a service process lives and ends: with its launcher, with its router, alone under its id.

Three rules, so that a graph never runs twice and never outlives the command that started it:

* A service started by a launcher (``navpatch up``, the pipelines, the simulator) dies with it.
  The launcher names itself in ``$NAVPATCH_LAUNCHER_PID``; the service arms Linux's parent-death
  signal (``prctl(PR_SET_PDEATHSIG, SIGTERM)``) at the very start of its entry point when the
  launcher spawned it from its main thread (the signal follows the *thread* that forked, so a
  launcher thread that ends would stop healthy children), then checks ``getppid()`` for a
  launcher that died before the signal was armed, and watches ``getppid()`` on a thread in every
  case: reparented means the launcher is gone, and the service stops (SIGTERM to itself, its
  clean path), forced out after a grace period if that hangs.
* A service whose router is gone for good leaves (``watch_router``): no router in its session's
  view for ``service.router_lost_exit_s`` seconds ends it with status 1, so a supervisor (Docker's
  restart policy) starts it again; a short cut (a router restart) is ridden out.
* A worker whose id is already live on the bus refuses to start (``refuse_duplicate``): it asks
  for the liveliness token it is about to declare, and any reply means another process holds it.
  Two processes starting in the same instant can both see none; the check is for the mistake of
  starting a second ``navpatch run fusion`` beside a running graph.

The launcher's side lives here too: the environment it gives a child, its default log folder,
and the last error line of a child's log (what ``up`` shows when a service dies at start).
"""

from __future__ import annotations

import asyncio
import ctypes
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

log = logging.getLogger(__name__)

LAUNCHER_PID_ENV = "NAVPATCH_LAUNCHER_PID"
PDEATHSIG_ENV = "NAVPATCH_PDEATHSIG"
PR_SET_PDEATHSIG = 1


class ServiceRefused(RuntimeError):
    """A service will not start (its worker id is live elsewhere); the message is one line."""


class ServiceDied(RuntimeError):
    """A child exited before the graph was ready; the message ends with its last error line."""

    def __init__(self, cid: str, code: int | None, line: str | None, log_path: Path | None):
        where = f" (log: {log_path})" if log_path is not None else ""
        super().__init__(f"service {cid} exited with code {code} at start: {line or '?'}{where}")
        self.cid, self.code, self.line, self.log_path = cid, code, line, log_path


class StartCancelled(RuntimeError):
    """``wait_ready`` was cancelled (Ctrl-C during start)."""


# the launcher's side -------------------------------------------------------------------------


def launcher_env() -> dict[str, str]:
    """What a launcher adds to a child's environment so that the child dies with it."""
    env = {LAUNCHER_PID_ENV: str(os.getpid())}
    if threading.current_thread() is threading.main_thread():
        env[PDEATHSIG_ENV] = "1"
    return env


def default_log_dir(now: float | None = None) -> Path:
    """``$XDG_STATE_HOME/navpatch/logs/up-<UTC time>`` (``~/.local/state`` without it): a new
    folder per ``navpatch up``, outside the working tree, kept after the run."""
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(now))
    return Path(base) / "navpatch" / "logs" / f"up-{stamp}-{os.getpid()}"


ERROR_WORDS = ("error", "exception", "critical", "traceback", "failed", "refused")


def last_error_line(path: Path | None, tail_bytes: int = 65536) -> str | None:
    """The last line of a log that reads like an error (an exception's line ends a traceback),
    else its last non-empty line; None without a log."""
    if path is None or not path.exists():
        return None
    with path.open("rb") as f:
        f.seek(max(0, path.stat().st_size - tail_bytes))
        lines = [ln.strip() for ln in f.read().decode("utf-8", "replace").splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith(("File ", "^", "~"))]
    for line in reversed(lines):
        low = line.lower()
        if any(w in low for w in ERROR_WORDS) and not low.startswith("traceback"):
            return line
    return lines[-1] if lines else None


def sigint_event() -> threading.Event:
    """An event the first SIGINT sets (a command stops cleanly at its next step); a second
    SIGINT raises ``KeyboardInterrupt`` as usual (the user insists)."""
    event = threading.Event()

    def on_sigint(signum, frame) -> None:
        if event.is_set():
            raise KeyboardInterrupt
        event.set()

    signal.signal(signal.SIGINT, on_sigint)
    return event


_BOUND_EXEC = f"""
import ctypes, os, signal, sys
try:  # PR_SET_PDEATHSIG survives the exec below
    ctypes.CDLL(None).prctl({PR_SET_PDEATHSIG}, signal.SIGTERM, 0, 0, 0)
except (OSError, AttributeError):  # not Linux: no death signal
    pass
if os.getppid() != int(sys.argv[1]):  # the parent died before the signal was armed
    sys.exit(1)
os.execv(sys.argv[2], sys.argv[2:])
"""


def bound_command(cmd: list[str]) -> list[str]:
    """``cmd`` (an executable's path, then its arguments) run so that it dies with this process.

    For a child that is not Python and never watches its parent, such as the Rerun server of
    ``navpatch view --web``: a tiny interpreter arms the Linux parent-death signal (SIGTERM) and
    execs ``cmd``, so the child goes when this process does, even under SIGKILL. The signal
    follows the thread that starts the child: start it from the main thread. No ``preexec_fn``:
    a fork after a Zenoh session has opened is not safe; ``subprocess`` spawns this without one.
    """
    return [sys.executable, "-c", _BOUND_EXEC, str(os.getpid()), *cmd]


# the service's side --------------------------------------------------------------------------


def _set_pdeathsig(sig: int) -> bool:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):  # not Linux
        return False


def bind_to_launcher(period_s: float = 0.2, grace_s: float = 5.0) -> None:
    """Die with the launcher named by ``$NAVPATCH_LAUNCHER_PID`` (nothing without it)."""
    named = os.environ.get(LAUNCHER_PID_ENV, "")
    if not named.isdigit():
        return
    launcher = int(named)
    if os.environ.get(PDEATHSIG_ENV) == "1":
        _set_pdeathsig(signal.SIGTERM)
    if os.getppid() != launcher:  # it died before the signal was armed
        sys.stderr.write(f"error: launcher (pid {launcher}) is gone; not starting\n")
        os._exit(1)

    def watch() -> None:
        while os.getppid() == launcher:
            time.sleep(period_s)
        log.error("launcher (pid %d) is gone; stopping", launcher)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(grace_s)
        os._exit(1)  # the clean stop hung

    threading.Thread(target=watch, name="launcher-watch", daemon=True).start()


async def watch_router(
    has_router: Callable[[], bool],
    lost_s: float,
    on_lost: Callable[[], None],
    period_s: float = 0.5,
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Call ``on_lost()`` once ``has_router()`` has been false for ``lost_s`` seconds of
    ``clock``, polling every ``period_s``."""
    lost_since: float | None = None
    while True:
        await asyncio.sleep(period_s)
        if has_router():
            lost_since = None
            continue
        now = clock()
        lost_since = now if lost_since is None else lost_since
        if now - lost_since >= lost_s:
            on_lost()
            return


def refuse_duplicate(session, key: str, who: str, timeout_s: float = 2.0) -> None:
    """Raise ``ServiceRefused`` when the liveliness token ``key`` is already declared."""
    replies = session.liveliness().get(key, timeout=timeout_s)
    if any(r.ok is not None for r in replies):
        raise ServiceRefused(
            f"{who} is already running (liveliness token {key} is live); stop it first "
            "or start this one with another --worker"
        )
