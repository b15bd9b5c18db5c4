"""The calibration protocol's arithmetic: the grid, the score, the choice, the file edit."""

import math
import re

import pytest

from navpatch.sim.calibration import (
    choose,
    current_values,
    grid_points,
    plan_calibration,
    score,
    write_calibration,
)
from navpatch.sim.error_models import DEFAULT_PATH, load_error_models, trial_seed
from navpatch.sim.layout import shipped_layouts

AREA, SCALE = "grounding.recall.area50_px", "grounding.false_positives.scale"


@pytest.fixture(scope="module")
def params():
    return load_error_models()


def test_grid_is_the_files_product(params):
    points = grid_points(params)
    assert len(points) == 16
    assert points[0] == {AREA: 100, SCALE: 0.5} and points[-1] == {AREA: 340, SCALE: 4.0}


def test_score_sums_percentage_points(params):
    # FCR 60 % vs 68.4 %: 8.4 pp; MCR 30 % vs 22.4 %: 7.6 pp -> 16.0 pp; SR is not fitted
    assert score({"sr": 0.0, "fcr": 0.60, "mcr": 0.30}, params) == pytest.approx(16.0)
    assert score({"fcr": None, "mcr": 0.2}, params) == math.inf


def test_ties_go_to_the_point_nearest_the_reasoned_values(params):
    ref = {AREA: 150.0, SCALE: 1.0}  # the file's values before its calibration
    assert current_values(params) == params.calibration.record["values"]
    rows = [
        {"point": {AREA: 340, SCALE: 4.0}, "score_pp": 5.0},
        {"point": {AREA: 225, SCALE: 1.0}, "score_pp": 5.0},
        {"point": {AREA: 100, SCALE: 0.5}, "score_pp": 7.0},
    ]
    assert choose(rows, ref)["point"] == {AREA: 225, SCALE: 1.0}


def test_every_point_runs_the_same_calibration_trials(params):
    layouts = dict(list(shipped_layouts().items())[:2])
    tasks = plan_calibration(params, {p.stem: p for p in layouts.values()}, 2, 60.0)
    assert len(tasks) == 16 * 2 * 2
    assert {t.configuration for t in tasks} == {"frame-wise"}
    per_point: dict = {}
    for t in tasks:
        per_point.setdefault(t.overrides, set()).add((t.layout, t.seed))
    assert len(set(map(frozenset, per_point.values()))) == 1  # identical trials per point
    evaluation = {trial_seed(params, t.layout, t.index) for t in tasks}
    assert evaluation.isdisjoint({t.seed for t in tasks})


def test_write_keeps_comments_and_loads_calibrated(tmp_path):
    # the shipped file as it was before its calibration: status uncalibrated, no record
    path = tmp_path / "error_models.yaml"
    text = re.sub(r"(?m)^(\s*status:\s*)calibrated", r"\1uncalibrated", DEFAULT_PATH.read_text())
    path.write_text(re.sub(r"(?m)^(\s*record:\s*)\{.*$", r"\1null", text))
    assert load_error_models(path).calibration.status == "uncalibrated"
    report = {
        "chosen": {"point": {AREA: 225, SCALE: 2.0}, "rates": {"fcr": 0.7, "mcr": 0.2}}
        | {"score_pp": 4.0},
        "git_commit": "abc",
        "date": "2026-12-14",
        "trials_per_layout_and_point": 2,
        "within_acceptance": True,
    }
    write_calibration(report, path)
    params = load_error_models(path)
    assert current_values(params) == {AREA: 225.0, SCALE: 2.0}
    assert params.calibration.status == "calibrated"
    assert params.calibration.record["values"] == {AREA: 225, SCALE: 2.0}
    text = path.read_text()
    assert "# calibrated (reasoned 150" in text  # the reason stays beside the value
    assert text.count("\n") == DEFAULT_PATH.read_text().count("\n")
    assert "# written by navpatch bench calibrate" in text
    with pytest.raises(ValueError, match="not uncalibrated"):
        write_calibration(report, path)
