"""The paper's ablation in simulation: every (layout, configuration, trial) run, then one report.

The grid is layouts x configurations x trial indices. A trial's seed is ``trial_seed`` of the
layout's name and the trial index, so the configurations run on paired trials (same layout,
same seed, only the configuration differs). Trials run in a pool of worker processes started
with ``spawn``, never ``fork``: a forked child would inherit the parent's MuJoCo and Zenoh state
(threads, sockets) half-copied. Each worker runs ``run_trial`` in a temporary folder and sends
back a plain dict of the record (``record_to_dict``), turned back into a ``TrialRecord`` here.

A trial that raises is recorded as a failed trial with its error text (not a success, nothing
seen: it counts in SR's denominator only), and the run goes on. A worker process that dies
takes its in-flight trials with it; those run once more in a fresh pool, then count as crashed.
The report is ``write_report``'s (with the effective configuration and the error models) plus
an ``ablation`` section: the grid, the crashed trials, wall and sim time per run.

Our choices: ``seed`` replaces the error models' evaluation seed base (default: the file's), so
another seed gives another set of paired trials; ``timeout_s`` is sim time (``TrialSpec``); the
optional ``wall_limit_s`` guards against a hung trial.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import statistics
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from .error_models import ErrorModels, load_error_models, trial_seed
from .layout import load_layout, shipped_layouts
from .metrics import EventView, GroundTruthObject, TrialRecord
from .report import layout_key, write_report
from .trial import CONFIGURATIONS, TrialSpec

DEFAULT_TIMEOUT_S = TrialSpec.timeout_s  # sim seconds, the trial runner's default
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


def resolve_layouts(
    names: Sequence[str] | None = None, layouts_dir: str | Path | None = None
) -> dict[str, Path]:
    """Layout name -> YAML path: the shipped layouts (or every ``*.yaml`` in ``layouts_dir``),
    filtered by ``names`` (a file stem, a layout name in any spelling, or a file's path)."""
    if layouts_dir is not None and not Path(layouts_dir).is_dir():
        raise ValueError(f"layouts folder {layouts_dir} does not exist")
    files = sorted(Path(layouts_dir).glob("*.yaml")) if layouts_dir else shipped_layouts().values()
    catalog: dict[str, Path] = {}
    for path in files:
        name = load_layout(path).name
        if name in catalog:
            raise ValueError(f"layout name {name!r} in both {catalog[name]} and {path}")
        catalog[name] = Path(path)
    if not names:
        if not catalog:
            raise ValueError(f"no layout files (*.yaml) in {layouts_dir}")
        return catalog
    chosen: dict[str, Path] = {}
    for want in names:
        if Path(want).is_file():
            chosen[load_layout(want).name] = Path(want)
            continue
        key = layout_key(want)
        hit = next(
            (n for n, p in catalog.items() if key in (layout_key(n), layout_key(p.stem))), None
        )
        if hit is None:
            raise ValueError(f"unknown layout {want!r}; known: {', '.join(catalog)}")
        chosen[hit] = catalog[hit]
    return chosen


def plan_trials(
    layouts: dict[str, Path],
    configurations: Sequence[str],
    trials: int,
    params: ErrorModels,
    timeout_s: float = DEFAULT_TIMEOUT_S,
) -> list[TrialTask]:
    """The grid, trial index outermost so that a partial run covers every cell evenly."""
    unknown = [c for c in configurations if c not in CONFIGURATIONS]
    if unknown or not configurations:
        raise ValueError(
            f"configurations {unknown or '[]'}: choose from {', '.join(CONFIGURATIONS)}"
        )
    if trials < 1:
        raise ValueError("trials must be >= 1")
    return [
        TrialTask(str(path), name, cfg, i, trial_seed(params, name, i), timeout_s)
        for i in range(trials)
        for name, path in layouts.items()
        for cfg in configurations
    ]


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
    """Raised by the alarm in a trial that ran past its wall-clock limit.

    A ``BaseException``, so that the services' own ``except Exception`` guards (which keep a
    node alive through a handler bug) cannot swallow it and let the trial run on.
    """


def _on_alarm(signum, frame):
    raise WallLimitExceeded("trial exceeded its wall-clock limit")


def run_task(task: TrialTask, wall_limit_s: float | None = None) -> Result:
    """Run one trial (in a worker); never raises: an error comes back as ``error`` text."""
    from .trial import run_trial

    t0, c0 = time.perf_counter(), time.process_time()
    out: Result = {"task": asdict(task), "record": None, "error": None, "sim_time_s": None}
    if wall_limit_s and wall_limit_s > 0:
        signal.signal(signal.SIGALRM, _on_alarm)
        signal.setitimer(signal.ITIMER_REAL, wall_limit_s)
    try:
        with tempfile.TemporaryDirectory(prefix="navpatch-trial-") as tmp:
            same = {k: getattr(task, k) for k in ("configuration", "seed", "timeout_s")}
            spec = TrialSpec(layout=task.source, error_overrides=dict(task.overrides), **same)
            result = run_trial(spec, Path(tmp))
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
def progress_bar(total: int, title: str, enabled: bool = True):
    """A rich progress bar on stderr; yields the callback that advances it by one result."""
    from rich import progress as rp
    from rich.console import Console

    columns = (rp.TextColumn("{task.description}"), rp.BarColumn(), rp.MofNCompleteColumn())
    columns += (rp.TimeElapsedColumn(), rp.TimeRemainingColumn(), rp.TextColumn("{task.fields[x]}"))
    with rp.Progress(*columns, console=Console(stderr=True), disable=not enabled) as bar:
        job = bar.add_task(title, total=total, x="")

        def on_done(r: Result) -> None:
            t, what = r["task"], r["error"] or result_record(r).failure or "success"
            bar.update(job, advance=1, x=f"{t['layout']}/{t['configuration']}: {what[:50]}")

        yield on_done


def effective_configuration(layout: Path, configurations: Sequence[str]) -> dict[str, Any]:
    """The pipeline's effective settings in a trial, and what each configuration changes."""
    from navpatch.settings import effective_config

    from .trial import trial_settings

    def settings(cfg: str, tmp: str) -> dict[str, Any]:
        spec = TrialSpec(layout=str(layout), configuration=cfg)
        _, s = trial_settings(spec, load_layout(layout), Path(tmp), "<per trial>")
        return json.loads(effective_config(s))

    with tempfile.TemporaryDirectory() as tmp:
        per_config = {cfg: settings(cfg, tmp) for cfg in configurations}
    return {
        "pipeline": per_config[configurations[0]],
        "per_trial": "vlm/grounding backend_options (truth, seed), fusion.map_yaml",
        "configurations": {
            c: {"patches.strategy": s["patches"]["strategy"]}
            | {"fusion.apply_patches": s["fusion"]["apply_patches"]}
            for c, s in per_config.items()
        },
    }


def run_ablation(
    out_dir: str | Path,
    trials: int = 10,
    *,
    layouts: Sequence[str] | None = None,
    layouts_dir: str | Path | None = None,
    configurations: Sequence[str] = CONFIGURATIONS,
    seed: int | None = None,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    workers: int | None = None,
    wall_limit_s: float | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the grid, write ``ablation.json`` and ``ablation.md`` into ``out_dir``, and return
    the report as written (``write_report``'s plus the ``ablation`` section)."""
    params = load_error_models()
    if seed is not None:
        params = params.with_values({"seeds.evaluation_base": seed})
    chosen = resolve_layouts(layouts, layouts_dir)
    tasks = plan_trials(chosen, configurations, trials, params, timeout_s)
    workers = max(1, min(workers or os.cpu_count() or 1, len(tasks)))
    config = effective_configuration(next(iter(chosen.values())), configurations)
    t0 = time.perf_counter()
    with progress_bar(len(tasks), f"ablation ({workers} workers)", progress) as on_done:
        results = run_pool(tasks, workers, wall_limit_s, on_done)
    records = [result_record(r) for r in results]
    paths = write_report(out_dir, records, config=config, error_models=params)
    meta = {"trials_per_cell": trials, "layouts": {n: str(p) for n, p in chosen.items()}}
    meta |= {"configurations": list(configurations), "timeout_s": timeout_s}
    meta |= {"wall_limit_s": wall_limit_s, "workers": workers, "start_method": "spawn"}
    return annotate_report(*paths, results, meta | {"wall_time_s": time.perf_counter() - t0})


def annotate_report(
    json_path: Path, md_path: Path, results: Sequence[Result], meta: dict[str, Any]
) -> dict[str, Any]:
    """Add the ``ablation`` section, and per run its trial index, wall, CPU and sim time,
    seconds per stage and crash text, to the report that ``write_report`` wrote."""
    report = json.loads(json_path.read_text())
    crashed = []
    for run, r in zip(report["runs"], results, strict=True):
        stages = (r["record"] or {}).get("stage_ms", {})
        run |= {"index": r["task"]["index"], "wall_time_s": r["wall_time_s"]}
        run |= {"cpu_time_s": r["cpu_time_s"], "sim_time_s": r["sim_time_s"]}
        run |= {"stage_total_s": {k: sum(v) / 1e3 for k, v in stages.items()}}
        if r["error"]:
            run |= {"failure": f"crashed: {r['error']}", "error": r.get("traceback", r["error"])}
            crashed.append(r["task"] | {"error": r["error"]})
    walls = [r["wall_time_s"] for r in results]
    meta |= {"trial_wall_time_s": {"median": statistics.median(walls), "max": max(walls)}}
    report["ablation"] = meta | {"crashed": crashed}
    json_path.write_text(json.dumps(report, indent=2) + "\n")
    lines = [
        f"Wall time {meta['wall_time_s']:.0f} s, {meta['workers']} worker processes; "
        f"{len(results)} trials, {len(crashed)} crashed (counted as failed trials).",
        "",
    ]
    lines += [
        f"- crashed: {c['layout']} / {c['configuration']} #{c['index']}: {c['error']}"
        for c in crashed
    ]
    md_path.write_text(md_path.read_text() + "\n" + "\n".join(lines) + "\n")
    return report
