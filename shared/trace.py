"""Opt-in timestamps of each message's way through a service process (``bench latency``'s steps).

Where detection-to-commit time goes across processes is what ``navpatch bench latency`` reports
as ``detection_to_commit_steps_ms``; this module is the recorder behind it. With
``NAVPATCH_TRACE_DIR`` set in a process's environment when it starts, the bus and the service
shell record, on ``time.perf_counter`` (CLOCK_MONOTONIC: one clock for every process on Linux):

* ``handle``: each message a ``Service`` handler processed: its key and stamp, its arrival (the
  entry of its Zenoh sample's callback, on Zenoh's thread, before anything else is done with it;
  NaN for a bus without arrival times, such as the in-process one), the handler's start (after the
  hand-over into the loop and the inbox), the end of the message's decoding and validation, and
  the handler's end;
* ``put``: each ``Service`` output: key and stamp, before encoding and after the put returned,
  and the message's ``kind`` where it has one (a patch event's COMMIT, REPLACE or REVOKE).

At exit the records go to ``$NAVPATCH_TRACE_DIR/trace-<pid>.json`` with the process's argv.
Without the variable every hook is one read of a module constant, and nothing is kept. Memory is
bounded (the newest ``MAX_RECORDS`` records; arrivals not handled, such as a payload a
latest-only inbox dropped, are forgotten beyond ``MAX_PENDING``).
"""

from __future__ import annotations

import atexit
import json
import math
import os
import sys
import time
from collections import deque
from pathlib import Path

ENV = "NAVPATCH_TRACE_DIR"
ENABLED = bool(os.environ.get(ENV))
MAX_RECORDS = 200_000
MAX_PENDING = 10_000

_records: deque[list] = deque(maxlen=MAX_RECORDS)
_pending: dict[int, float] = {}
"""id(payload) -> its arrival time; a payload's bytes live until it is handled or dropped, so an
id cannot be reused while its entry is pending for it."""


def arrived(payload: bytes) -> None:
    """A sample's payload came off the transport (call on the transport's thread)."""
    if len(_pending) >= MAX_PENDING:
        _pending.clear()
    _pending[id(payload)] = time.perf_counter()


def handled(key: str, payload: bytes, stamp: float, start: float, decoded: float) -> None:
    """A handler that started at ``start`` and had decoded by ``decoded`` has processed
    ``payload``'s message, now."""
    arrival = _pending.pop(id(payload), math.nan)
    _records.append(["handle", key, float(stamp), arrival, start, decoded, time.perf_counter()])


def put(key: str, stamp: float, start: float, kind: str | None = None) -> None:
    """An output put of a message stamped ``stamp`` that began (encoding) at ``start``."""
    _records.append(["put", key, float(stamp), start, time.perf_counter(), kind])


def records() -> list[list]:
    """What this process recorded so far, oldest first."""
    return list(_records)


def dump(directory: str | os.PathLike) -> Path:
    """Write this process's records as ``trace-<pid>.json`` in ``directory``."""
    path = Path(directory) / f"trace-{os.getpid()}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"argv": sys.argv, "records": records()}))
    return path


if ENABLED:
    atexit.register(dump, os.environ[ENV])
