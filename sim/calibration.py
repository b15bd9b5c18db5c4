"""The error models' calibration, run exactly as ``error_models.yaml`` states its protocol.

Only the file's ``calibration.free_parameters`` move, only over ``calibration.grid``; only the
``calibration.target`` configuration runs (frame-wise), on the calibration seeds (disjoint from
the evaluation seeds, so no evaluated trial is ever fitted); every grid point runs the same
trials (same layouts, same seeds), so points differ by their parameter values alone. A point's
score is the sum over ``fitted_metrics`` of |pooled rate - paper's rate| in percentage points;
the smallest wins, ties going to the point nearest the file's reasoned values (in log space,
the grid being geometric). ``write_calibration`` then writes the chosen values, the status and
the record into the YAML file in place, leaving its comments as they are.

Our choice, forced by the machine: the protocol's trial count per layout and grid point is a
parameter (``trials``), and the default is what fits a 2-core budget, not the paper's 10.
"""

from __future__ import annotations

import datetime
import itertools
import json
import math
import os
import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from . import BENCH_TIMEOUT_S
from .ablation import TrialTask, progress_bar, resolve_layouts, result_record, run_pool
from .error_models import DEFAULT_PATH, ErrorModels, load_error_models, trial_seed
from .metrics import Counts, pool, trial_counts
from .report import provenance

DEFAULT_TRIALS = 2
"""Trials per layout and grid point (10 per point over the five layouts)."""
DEFAULT_TIMEOUT_S = BENCH_TIMEOUT_S  # sim seconds


def grid_points(params: ErrorModels) -> list[dict[str, float]]:
    """Every combination of the grid's values, in the file's order."""
    grid = params.calibration.grid
    names = list(grid)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*grid.values())]


def current_values(params: ErrorModels) -> dict[str, float]:
    """The free parameters' values in ``params`` (before calibration: the reasoned ones)."""
    data = params.model_dump(mode="json")
    out = {}
    for path in params.calibration.free_parameters:
        node: Any = data
        for part in path.split("."):
            node = node[part]
        out[path] = float(node)
    return out


def score(rates: dict[str, float | None], params: ErrorModels) -> float:
    """Sum over the fitted metrics of |rate - target| in percentage points (inf if undefined)."""
    cal = params.calibration
    total = 0.0
    for metric in cal.fitted_metrics:
        rate = rates.get(metric.lower())
        if rate is None:
            return math.inf
        total += abs(100.0 * rate - cal.target_row[metric])
    return total


def log_distance(point: dict[str, float], reference: dict[str, float]) -> float:
    """Distance between two points of the geometric grid, in log space."""
    return math.sqrt(sum(math.log(point[k] / reference[k]) ** 2 for k in point))


def choose(rows: Sequence[dict[str, Any]], reference: dict[str, float]) -> dict[str, Any]:
    """The row with the smallest score; ties go to the point nearest ``reference``."""
    return min(rows, key=lambda r: (round(r["score_pp"], 9), log_distance(r["point"], reference)))


def plan_calibration(
    params: ErrorModels, layouts: dict[str, Path], trials: int, timeout_s: float
) -> list[TrialTask]:
    """The same calibration trials for every grid point, grid point outermost."""
    target = params.calibration.target
    return [
        TrialTask(
            str(path),
            name,
            target,
            i,
            trial_seed(params, name, i, calibration=True),
            timeout_s,
            tuple(point.items()),
        )
        for point in grid_points(params)
        for i in range(trials)
        for name, path in layouts.items()
    ]


def run_calibration(
    out_dir: str | Path,
    trials: int = DEFAULT_TRIALS,
    *,
    layouts: Sequence[str] | None = None,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    workers: int | None = None,
    wall_limit_s: float | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the grid and write ``calibration.json`` into ``out_dir``; return it."""
    params = load_error_models()
    prov = provenance()  # the code the workers load now, not whatever HEAD is at the end
    chosen_layouts = resolve_layouts(layouts)
    tasks = plan_calibration(params, chosen_layouts, trials, timeout_s)
    workers = max(1, min(workers or os.cpu_count() or 1, len(tasks)))
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "trials.jsonl"
    log_path.unlink(missing_ok=True)
    title = f"calibration ({workers} workers)"
    with progress_bar(len(tasks), title, progress, log_path) as on_done:
        results = run_pool(tasks, workers, wall_limit_s, on_done)
    by_point: dict[tuple, list[Counts]] = {}
    crashed = 0
    for r in results:
        key = tuple(tuple(kv) for kv in r["task"]["overrides"])
        by_point.setdefault(key, []).append(trial_counts(result_record(r)))
        crashed += r["error"] is not None
    rows = []
    for key, counts in by_point.items():
        rates = pool(counts).as_dict()
        total = sum(counts, Counts())
        rows.append(
            {"point": dict(key), "rates": rates, "counts": total.as_dict()}
            | {"score_pp": score(rates, params)}
        )
    reference = current_values(params)
    best = choose(rows, reference)
    cal = params.calibration
    within = all(
        best["rates"].get(m.lower()) is not None
        and abs(100 * best["rates"][m.lower()] - cal.target_row[m]) <= cal.acceptance_pp
        for m in cal.fitted_metrics
    )
    edges = [
        path
        for path, values in cal.grid.items()
        if len(values) > 1 and best["point"][path] in (min(values), max(values))
    ]
    report = {
        "target": cal.target,
        "target_row": cal.target_row,
        "fitted_metrics": cal.fitted_metrics,
        "acceptance_pp": cal.acceptance_pp,
        "trials_per_layout_and_point": trials,
        "layouts": list(chosen_layouts),
        "timeout_s": timeout_s,
        "reference_point": reference,
        "points": rows,
        "chosen": best,
        "within_acceptance": within,
        "on_grid_edge": edges,
        "crashed_trials": crashed,
        **prov,
        "date": datetime.date.today().isoformat(),
        "wall_time_s": time.perf_counter() - t0,
        "workers": workers,
    }
    (out / "calibration.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def write_calibration(report: dict[str, Any], path: str | Path = DEFAULT_PATH) -> None:
    """Write the chosen point, ``status: calibrated`` and the record into the YAML file.

    Edits the value lines in place (comments kept), then checks that the file still loads
    and now holds exactly the chosen values.
    """
    path = Path(path)
    text = path.read_text()
    for dotted, value in report["chosen"]["point"].items():
        leaf = dotted.rsplit(".", 1)[-1]
        section = dotted.split(".")[-2]
        # the leaf's first occurrence after its section header, up to its comment
        pattern = re.compile(
            rf"(^\s*{re.escape(section)}:[^\n]*\n(?:.*\n)*?\s*{re.escape(leaf)}:\s*)([^\s#]+)",
            re.M,
        )
        number = _yaml_number(value)
        text, n = pattern.subn(lambda m, number=number: m.group(1) + number, text, count=1)
        if n != 1:
            raise ValueError(f"cannot find {dotted} in {path}")
    text, n = re.subn(r"(^\s*status:\s*)uncalibrated", r"\1calibrated", text, count=1, flags=re.M)
    if n != 1:
        raise ValueError(f"{path} is not uncalibrated")
    chosen = report["chosen"]
    record = {
        "commit": report["git_commit"],
        "date": report["date"],
        "trials_per_layout_and_point": report["trials_per_layout_and_point"],
        "values": chosen["point"],
        "frame_wise_rates": {k: v for k, v in chosen["rates"].items() if v is not None},
        "score_pp": round(chosen["score_pp"], 2),
        "within_acceptance": report["within_acceptance"],
        "on_grid_edge": report.get("on_grid_edge", []),
    }
    text, n = re.subn(
        r"(^\s*record:\s*)null.*$",
        lambda m: m.group(1) + json.dumps(record) + "  # written by navpatch bench calibrate",
        text,
        count=1,
        flags=re.M,
    )
    if n != 1:
        raise ValueError(f"no 'record: null' line in {path}")
    params = ErrorModels.model_validate(yaml.safe_load(text))
    if current_values(params) != {k: float(v) for k, v in chosen["point"].items()}:
        raise ValueError("the written file does not hold the chosen values")
    path.write_text(text)


def _yaml_number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() and abs(value) >= 1 else repr(float(value))
