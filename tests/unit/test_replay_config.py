"""``replay --synthetic --config F``: the file is applied under the scenario's own settings, and
an invalid file is refused before anything is written or started."""

from __future__ import annotations

import pytest
import yaml

from navpatch.replay import prepare


def test_config_file_applies_under_the_scenario(tmp_path):
    user = tmp_path / "mine.yaml"
    user.write_text(
        yaml.safe_dump(
            {
                "patches": {"lifetime_s": 7.0, "strategy": "temporal-only"},
                "fusion": {"map_yaml": "elsewhere.yaml", "inflation_radius_m": 0.1},
            }
        )
    )
    _, settings, _ = prepare(tmp_path / "out", base=user)
    assert settings.patches.lifetime_s == 7.0
    assert settings.patches.strategy == "temporal-only"
    assert settings.fusion.inflation_radius_m == 0.1
    assert settings.fusion.map_yaml == str(tmp_path / "out" / "static_map.yaml")  # the scenario's
    assert settings.vlm.backend == "scripted"
    # a strategy given on the command line (overrides) wins over the file
    _, settings, _ = prepare(tmp_path / "o2", overrides={"patches": {"strategy": "frame-wise"}},
                             base=user)  # fmt: skip
    assert (settings.patches.strategy, settings.patches.lifetime_s) == ("frame-wise", 7.0)


def test_invalid_config_file_is_refused_before_output(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"patches": {"lifetime_sec": 7.0}}))
    with pytest.raises(ValueError):
        prepare(tmp_path / "out", base=bad)
    assert not (tmp_path / "out").exists()


def test_cli_refuses_an_invalid_config_in_one_line(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.yaml"
    bad.write_text("patches:\n  lifetime_sec: 3\n")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "navpatch.cli", "replay", "--synthetic", "--config", str(bad)]
    done = subprocess.run([*cmd, "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()  # one line naming the file and the field
    assert len(lines) == 1 and lines[0].startswith(f"error: {bad}:patches.lifetime_sec: ")
    assert not out.exists()
