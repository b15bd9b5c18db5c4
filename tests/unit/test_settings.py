"""Settings: SPEC defaults, YAML file, environment precedence, unknown keys refused."""

import json
import os
from concurrent.futures import ThreadPoolExecutor

import pytest

from navpatch.errors import UserError
from navpatch.settings import NavPatchSettings, effective_config, load_settings


def test_defaults_are_specs_numbers():
    s = load_settings()
    assert s.vlm.period_s == 5.0 and s.vlm.confidence_threshold == 0.65
    assert s.geometry.cluster_distance_m == 0.12 and s.geometry.q_min == 0.40
    assert s.geometry.border_band_px == 8 and s.geometry.n_ref_lidar == 16
    assert (s.geometry.extent_small_m, s.geometry.extent_medium_m, s.geometry.extent_large_m) == (
        0.30,
        0.80,
        1.50,
    )
    assert s.patches.evidence_window_s == 1.5 and s.patches.evidence_spacing_s == 0.20
    assert s.patches.commit_evidence == 1.0 and s.patches.lifetime_s == 20.0
    assert (s.patches.replace_centroid_m, s.patches.replace_area_ratio, s.patches.replace_iou) == (
        0.20,
        0.50,
        0.35,
    )
    assert s.fusion.publish_rate_hz == 5.0 and s.fusion.inflation_radius_m == 0.05


def test_yaml_then_environment(tmp_path, monkeypatch):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("patches:\n  strategy: frame-wise\n  lifetime_s: 12\nrobot_id: r7\n")
    s = load_settings(cfg)
    assert (s.patches.strategy, s.patches.lifetime_s, s.robot_id) == ("frame-wise", 12, "r7")
    monkeypatch.setenv("NAVPATCH_PATCHES__STRATEGY", "temporal-only")
    monkeypatch.setenv("NAVPATCH_ZENOH__CONNECT", '["tcp/127.0.0.1:9000"]')
    s = load_settings(cfg)
    assert s.patches.strategy == "temporal-only" and s.patches.lifetime_s == 12
    assert s.zenoh.connect == ["tcp/127.0.0.1:9000"]
    assert json.loads(effective_config(s))["patches"]["strategy"] == "temporal-only"


def test_the_file_reaches_only_its_own_load(tmp_path, monkeypatch):
    """The file's content goes to the one construction load_settings makes: not to a load beside
    it in another thread, not to a later one, not even after an error."""
    for key in [k for k in os.environ if k.startswith("NAVPATCH_")]:
        monkeypatch.delenv(key)
    files = {}
    for n in range(8):
        files[n] = tmp_path / f"c{n}.yaml"
        files[n].write_text(f"robot_id: r{n}\npatches:\n  lifetime_s: {n + 1}\n")
    with ThreadPoolExecutor(8) as pool:
        loaded = list(pool.map(lambda n: load_settings(files[n]), [*files] * 4))
    assert [(s.robot_id, s.patches.lifetime_s) for s in loaded] == [
        (f"r{n}", n + 1) for n in [*files] * 4
    ]
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot_id: r9\npatches:\n  strategy: best\n")
    with pytest.raises(UserError):
        load_settings(bad)
    assert load_settings().robot_id == "robot0" and NavPatchSettings().robot_id == "robot0"
    # the keyword arguments stay above the file
    assert load_settings(files[3], robot_id="kw").robot_id == "kw"


def test_unknown_keys_and_bad_values_are_errors(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("geometry:\n  cluster_distanse_m: 0.2\n")
    with pytest.raises(UserError, match=r"c\.yaml:geometry\.cluster_distanse_m: unknown key"):
        load_settings(cfg)  # the file and the field named, as the CLI prints them
    cfg.write_text("patches:\n  strategy: best\n")
    with pytest.raises(UserError, match=r"c\.yaml:patches\.strategy: unknown strategy 'best'"):
        load_settings(cfg)
    cfg.write_text("- a list\n")
    with pytest.raises(ValueError, match="mapping"):
        load_settings(cfg)


def test_the_example_deployment_config_loads():
    from pathlib import Path

    s = load_settings(Path(__file__).parents[2] / "deploy" / "navpatch.example.yaml")
    assert s.patches.strategy == "navpatch" and s.zenoh.mode == "client"
