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
    assert len(points) == 15  # v2: 3 recall sizes x 5 false-positive scales
    assert points[0] == {AREA: 75, SCALE: 0.25} and points[-1] == {AREA: 300, SCALE: 4.0}


def test_score_sums_percentage_points(params):
    # v2 fits FCR per patch and MCR: 60 % vs 68.4 %: 8.4 pp; 30 % vs 22.4 %: 7.6 pp -> 16.0 pp;
    # FCR per event and SR are not fitted
    rates = {"sr": 0.0, "fcr": 0.99, "fcr_patch": 0.60, "mcr": 0.30}
    assert score(rates, params) == pytest.approx(16.0)
    assert score({"fcr_patch": None, "fcr": 0.5, "mcr": 0.2}, params) == math.inf


def test_ties_go_to_the_point_nearest_the_reasoned_values(params):
    ref = {AREA: 150.0, SCALE: 1.0}  # the file's values before its calibration
    cal = params.calibration
    expected = cal.record["values"] if cal.status == "calibrated" else ref
    assert current_values(params) == expected
    rows = [
        {"point": {AREA: 300, SCALE: 4.0}, "score_pp": 5.0},
        {"point": {AREA: 150, SCALE: 2.0}, "score_pp": 5.0},
        {"point": {AREA: 75, SCALE: 0.25}, "score_pp": 7.0},
    ]
    assert choose(rows, ref)["point"] == {AREA: 150, SCALE: 2.0}


def test_every_point_runs_the_same_calibration_trials(params):
    layouts = dict(list(shipped_layouts().items())[:2])
    tasks = plan_calibration(params, {p.stem: p for p in layouts.values()}, 2, 60.0)
    assert len(tasks) == 15 * 2 * 2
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
        "chosen": {"point": {AREA: 300, SCALE: 2.0}, "rates": {"fcr_patch": 0.7, "mcr": 0.2}}
        | {"score_pp": 4.0},
        "git_commit": "abc",
        "date": "2026-12-14",
        "trials_per_layout_and_point": 2,
        "within_acceptance": True,
    }
    write_calibration(report, path)
    params = load_error_models(path)
    assert current_values(params) == {AREA: 300.0, SCALE: 2.0}
    assert params.calibration.status == "calibrated"
    assert params.calibration.record["values"] == {AREA: 300, SCALE: 2.0}
    text = path.read_text()
    assert "area50_px: 300  # free (calibration): reasoned" in text  # the reason stays
    assert text.count("\n") == DEFAULT_PATH.read_text().count("\n")
    assert "# written by navpatch bench calibrate" in text
    with pytest.raises(ValueError, match="not uncalibrated"):
        write_calibration(report, path)
