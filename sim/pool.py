"""Trials in a pool of spawned worker processes: the task, the worker, the pool, the progress.

A task is one trial of the grid (``TrialTask``: a plain, picklable description); a worker runs
it with ``run_trial`` in a temporary folder and sends back a plain dict of the record
(``record_to_dict``), turned back into a ``TrialRecord`` here. Workers are started with
``spawn``, never ``fork``: a forked child would inherit the parent's MuJoCo and Zenoh state
(threads, sockets) half-copied. A trial that raises comes back with its error text; a worker
process that dies takes its in-flight trials with it, which run once more in a fresh pool, then
count as crashed. An optional wall-clock limit per trial guards against a hung one.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from .metrics import EventView, GroundTruthObject, TrialRecord
from .trialspec import TrialSpec

MAX_ATTEMPTS = 2  # runs of a trial whose worker process died, before it counts as crashed
Result = dict[str, Any]  # what a worker sends back: task, record (or None), error, times


@dataclass(frozen=True)
class TrialTask:
    """One cell of the grid: the layout's file and name, the configuration, trial and seed."""

    source: str  # a layout YAML path, read by ``load_layout`` in the worker
    layout: str  # the layout's name (``Layout.name``), which seeds and reports use
    configuration: str
    index: int
    seed: int
    timeout_s: float
    overrides: tuple[tuple[str, float], ...] = ()  # error-model values (the calibration grid)


def record_to_dict(record: TrialRecord) -> dict[str, Any]:
    """A record as plain values: events as ``EventView`` fields, footprints as lists."""
    d = {f.name: getattr(record, f.name) for f in fields(TrialRecord)}
    d["events"] = [
        asdict(ev) | {"kind": ev.kind.value, "action": ev.action.value}
        for ev in map(EventView.of, record.events)
    ]
    d["objects"] = [
        asdict(o) | {"action": o.action.value, "footprint": o.footprint.tolist()}
        for o in record.objects
    ]
    d["stage_ms"] = {k: [float(x) for x in v] for k, v in record.stage_ms.items()}
    return d


def record_from_dict(d: dict[str, Any]) -> TrialRecord:
    """The inverse of ``record_to_dict``."""
    objects = tuple(GroundTruthObject(**o) for o in d["objects"])
    return TrialRecord(**(d | {"events": tuple(d["events"]), "objects": objects}))


def result_record(r: Result) -> TrialRecord:
    """A result's record; a crashed trial's is a failure with nothing observed."""
    if r["record"] is not None:
        return record_from_dict(r["record"])
    t = r["task"]
    return TrialRecord(t["layout"], t["configuration"], t["seed"], reached_goal=False)


def _worker_init() -> None:
    """Quiet the services' logs in a worker, so that the progress bar stays readable."""
    import logging

    logging.basicConfig(level=logging.ERROR)


class WallLimitExceeded(BaseException):
    """Raised by the second alarm in a trial that did not stop at the first one.

    A ``BaseException``, so that the services' own ``except Exception`` guards (which keep a
    node alive through a handler bug) cannot swallow it and let the trial run on.
    """


HARD_LIMIT_GRACE_S = 10.0
"""Wall seconds between the soft stop and the hard one (see ``run_task``)."""


def _arm_wall_limit(wall_limit_s: float, stop: threading.Event) -> None:
    """At the limit, ask the trial to stop at its next step (``stop``); if it is still running
    ``HARD_LIMIT_GRACE_S`` later, raise ``WallLimitExceeded`` wherever the main thread is.

    Raising at the first alarm lost trials: the signal lands in whatever code the main thread
    runs, and when that is a node's handler task, asyncio stores the exception in that task
    (only KeyboardInterrupt and SystemExit propagate out of a task), the bus then waits for the
    dead inbox for ever and the worker hangs. The soft stop ends the trial loop itself.
    """

    def on_alarm(signum, frame):
        if not stop.is_set():
            stop.set()
            signal.setitimer(signal.ITIMER_REAL, HARD_LIMIT_GRACE_S)
            return
        raise WallLimitExceeded("trial exceeded its wall-clock limit")

    signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, wall_limit_s)


def run_task(task: TrialTask, wall_limit_s: float | None = None) -> Result:
    """Run one trial (in a worker); never raises: an error comes back as ``error`` text."""
    from .trial import run_trial

    t0, c0 = time.perf_counter(), time.process_time()
    out: Result = {"task": asdict(task), "record": None, "error": None, "sim_time_s": None}
    stop = threading.Event()  # set by the wall-clock limit
    if wall_limit_s and wall_limit_s > 0:
        _arm_wall_limit(wall_limit_s, stop)
    try:
        with tempfile.TemporaryDirectory(prefix="navpatch-trial-") as tmp:
            same = {k: getattr(task, k) for k in ("configuration", "seed", "timeout_s")}
            overrides = dict(task.overrides)
            spec = TrialSpec(task.source, error_overrides=overrides, shade_rgb=False, **same)
            result = run_trial(spec, Path(tmp), stop=stop)
        if stop.is_set():
            raise WallLimitExceeded("trial exceeded its wall-clock limit (stopped at a step)")
        out |= {"record": record_to_dict(result.record), "sim_time_s": result.sim_time_s}
    except (Exception, WallLimitExceeded) as exc:  # a trial's crash is data, not the end
        out["error"] = "".join(traceback.format_exception_only(exc)).strip()
        out["traceback"] = traceback.format_exc()
    finally:
        if wall_limit_s and wall_limit_s > 0:
            signal.setitimer(signal.ITIMER_REAL, 0)
    out |= {"wall_time_s": time.perf_counter() - t0, "cpu_time_s": time.process_time() - c0}
    return out


def crashed_result(task: TrialTask, error: str) -> Result:
    """The result of a trial whose worker could not report one."""
    times = {"sim_time_s": None, "wall_time_s": 0.0, "cpu_time_s": 0.0}
    return {"task": asdict(task), "record": None, "error": error} | times


def run_pool(
    tasks: Sequence[TrialTask],
    workers: int,
    wall_limit_s: float | None = None,
    on_done: Callable[[Result], None] = lambda r: None,
) -> list[Result]:
    """Run ``tasks`` in ``workers`` spawned processes; the results in the order of ``tasks``.

    At most ``workers`` trials are in flight, so a dying worker breaks the pool for those only;
    they go back to the queue of a fresh pool, up to ``MAX_ATTEMPTS`` runs each.
    """
    results: dict[int, Result] = {}
    attempts = dict.fromkeys(range(len(tasks)), 0)
    queue = list(range(len(tasks)))
    ctx = mp.get_context("spawn")
    while queue:
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init) as pool:
            flying: dict[Future, int] = {}
            broken = False
            while (queue and not broken) or flying:
                while queue and not broken and len(flying) < workers:
                    i = queue.pop(0)
                    attempts[i] += 1
                    flying[pool.submit(run_task, tasks[i], wall_limit_s)] = i
                done, _ = wait(flying, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = flying.pop(fut)
                    try:
                        results[i] = fut.result()
                    except BrokenProcessPool as exc:
                        broken = True
                        if attempts[i] < MAX_ATTEMPTS:
                            queue.insert(0, i)
                            continue
                        results[i] = crashed_result(tasks[i], f"worker process died: {exc}")
                    except Exception as exc:  # e.g. a result that could not be sent back
                        results[i] = crashed_result(tasks[i], f"{type(exc).__name__}: {exc}")
                    on_done(results[i])
    return [results[i] for i in range(len(tasks))]


@contextmanager
def progress_bar(total: int, title: str, enabled: bool = True, log_path: Path | None = None):
    """A rich progress bar on stderr; yields the callback that advances it by one result.

    With ``log_path``, every result is also appended there as one JSON line as it comes in
    (task, outcome, wall and sim time): a long run can be followed, and what finished
    survives an interrupted one.
    """
    import json

    from rich import progress as rp
    from rich.console import Console

    columns = (rp.TextColumn("{task.description}"), rp.BarColumn(), rp.MofNCompleteColumn())
    columns += (rp.TimeElapsedColumn(), rp.TimeRemainingColumn(), rp.TextColumn("{task.fields[x]}"))
    with rp.Progress(*columns, console=Console(stderr=True), disable=not enabled) as bar:
        job = bar.add_task(title, total=total, x="")

        def on_done(r: Result) -> None:
            t, what = r["task"], r["error"] or result_record(r).failure or "success"
            bar.update(job, advance=1, x=f"{t['layout']}/{t['configuration']}: {what[:50]}")
            if log_path is not None:
                line = {"task": t, "outcome": what, "wall_time_s": r["wall_time_s"]}
                line |= {"sim_time_s": r["sim_time_s"]}
                with open(log_path, "a") as f:
                    f.write(json.dumps(line, default=list) + "\n")

        yield on_done
