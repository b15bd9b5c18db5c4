"""The paper's ablation in simulation: every (layout, configuration, trial) run, then one report.

The grid is layouts x configurations x trial indices. A trial's seed is ``trial_seed`` of the
layout's name and the trial index, so the configurations run on paired trials (same layout,
same seed, only the configuration differs). Trials run in spawned worker processes
(``navpatch.sim.pool``). A trial that raises is recorded as a failed trial with its error text
(not a success, nothing seen: it counts in SR's denominator only), and the run goes on. The
report is ``write_report``'s (with the effective configuration and the error models) plus an
``ablation`` section: the grid, the crashed trials, wall and sim time per run; every result is
also appended to ``trials.jsonl`` as it comes in.

Our choices: ``seed`` replaces the error models' evaluation seed base (default: the file's), so
another seed gives another set of paired trials; ``timeout_s`` is sim time (``TrialSpec``); the
optional ``wall_limit_s`` guards against a hung trial.
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from navpatch.plots import ablation_png, optional

from . import BENCH_TIMEOUT_S
from .error_models import ErrorModels, load_error_models, trial_seed
from .layout import load_layout, shipped_layouts
from .pool import (  # noqa: F401 - re-exported: the ablation's public names
    MAX_ATTEMPTS,
    Result,
    TrialTask,
    WallLimitExceeded,
    progress_bar,
    record_from_dict,
    record_to_dict,
    result_record,
    run_pool,
    run_task,
)
from .report import layout_key, write_report
from .trial import CONFIGURATIONS, TrialSpec
from .trialspec import KNOWN_CONFIGURATIONS

DEFAULT_TIMEOUT_S = BENCH_TIMEOUT_S  # sim seconds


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
    unknown = [c for c in configurations if c not in KNOWN_CONFIGURATIONS]
    if unknown or not configurations:
        raise ValueError(
            f"configurations {unknown or '[]'}: choose from {', '.join(KNOWN_CONFIGURATIONS)}"
        )
    if trials < 1:
        raise ValueError("trials must be >= 1")
    return [
        TrialTask(str(path), name, cfg, i, trial_seed(params, name, i), timeout_s)
        for i in range(trials)
        for name, path in layouts.items()
        for cfg in configurations
    ]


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
    """Run the grid, write ``ablation.json``, ``ablation.md`` and ``ablation.png`` into
    ``out_dir``, and return the report as written (``write_report``'s plus the ``ablation``
    section)."""
    params = load_error_models()
    if seed is not None:
        params = params.with_values({"seeds.evaluation_base": seed})
    chosen = resolve_layouts(layouts, layouts_dir)
    tasks = plan_trials(chosen, configurations, trials, params, timeout_s)
    workers = max(1, min(workers or os.cpu_count() or 1, len(tasks)))
    config = effective_configuration(next(iter(chosen.values())), configurations)
    t0 = time.perf_counter()
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    log_path = Path(out_dir) / "trials.jsonl"
    log_path.unlink(missing_ok=True)
    title = f"ablation ({workers} workers)"
    with progress_bar(len(tasks), title, progress, log_path) as on_done:
        results = run_pool(tasks, workers, wall_limit_s, on_done)
    records = [result_record(r) for r in results]
    paths = write_report(out_dir, records, config=config, error_models=params)
    meta = {"trials_per_cell": trials, "layouts": {n: str(p) for n, p in chosen.items()}}
    meta |= {"configurations": list(configurations), "timeout_s": timeout_s}
    meta |= {"wall_limit_s": wall_limit_s, "workers": workers, "start_method": "spawn"}
    report = annotate_report(*paths, results, meta | {"wall_time_s": time.perf_counter() - t0})
    optional(ablation_png, paths[0])  # ablation.png beside it; a line, not a figure, without view
    return report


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
