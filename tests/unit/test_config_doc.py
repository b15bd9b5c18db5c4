"""``docs/configuration.md`` is generated from the settings models and cannot drift from them:
the committed page equals a fresh generation, every field of the settings is on it, and a few
rows are checked against values read by hand from the models."""

from __future__ import annotations

import os
from pathlib import Path

from typer.testing import CliRunner

from navpatch.cli import app
from navpatch.config_doc import entry, render, sections
from navpatch.services.grounding.gdino_sam2_config import GdinoSam2Options
from navpatch.settings import NavPatchSettings, load_settings

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "configuration.md"


def entries() -> dict:
    return {e.key: e for s in sections(NavPatchSettings) for e in s.entries}


def test_committed_page_equals_a_fresh_generation():
    fresh = render()
    assert PAGE.read_text(encoding="utf-8") == fresh, (
        "docs/configuration.md is stale: run `make config-doc` (navpatch config-doc --out "
        "docs/configuration.md) and commit it"
    )


def test_every_settings_field_has_a_row():
    documented = entries()

    def leaves(value, prefix=""):
        for key, v in value.items():
            dotted = f"{prefix}.{key}" if prefix else key
            if isinstance(v, dict) and dotted not in documented:
                yield from leaves(v, dotted)
            else:
                yield dotted

    keys = list(leaves(NavPatchSettings().model_dump()))
    assert len(keys) > 100
    assert [k for k in keys if k not in documented] == []


def test_lifetime_row_by_hand():
    e = entries()["patches.lifetime_s"]
    assert (e.env, e.type, e.default, e.constraints) == (
        "NAVPATCH_PATCHES__LIFETIME_S",
        "float",
        "20.0",
        ("> 0",),
    )
    assert "(paper)" in e.description
    row = "| `patches.lifetime_s`<br>`NAVPATCH_PATCHES__LIFETIME_S` | `float`, `> 0` | `20.0` |"
    assert row in render()


def test_choices_of_literals_unions_of_literals_and_the_strategy_list():
    e = entries()
    assert e["bridge.ros.ingest.pose_source"].choices == ('"tf"', '"odometry"')
    assert e["bridge.ros.ingest.pose_source"].default == '"tf"'
    assert e["bridge.ros.domain_id"].constraints == (">= 0", "<= 232")
    dtype = entry("x", GdinoSam2Options.model_fields["segmenter_dtype"])
    assert dtype.choices == ('"float32"', '"float16"', '"bfloat16"', '"auto"')
    assert e["patches.strategy"].choices[-1] == '"navpatch-plus"'  # a validator's list
    assert 'one of `"tf"`, `"odometry"`' in render()


def test_nested_defaults_and_nulls():
    e = entries()
    assert e["zenoh.connect"].default == '["tcp/127.0.0.1:7447"]'
    assert e["bridge.ros.ingest.topics.compressed_image"].type == "str | null"
    assert e["bridge.ros.ingest.topics.compressed_image"].default == "null"
    assert e["patches.plus.critical_lifetime_s"].default == "10.0"


def test_the_listed_environment_variables_are_the_ones_settings_reads(monkeypatch):
    for key in [k for k in os.environ if k.startswith("NAVPATCH_")]:
        monkeypatch.delenv(key)
    e = entries()
    monkeypatch.setenv(e["patches.lifetime_s"].env, "7.5")
    monkeypatch.setenv(e["bridge.ros.ingest.topics.tf"].env, "/robot/tf")
    monkeypatch.setenv("NAVPATCH_VLM__BACKEND", "openai")
    monkeypatch.setenv("NAVPATCH_VLM__BACKEND_OPTIONS__MODEL", "qwen3-vl-plus")
    s = load_settings()
    assert s.patches.lifetime_s == 7.5
    assert s.bridge.ros.ingest.topics.tf == "/robot/tf"
    assert s.vlm.backend_options["model"] == "qwen3-vl-plus"
    assert "`NAVPATCH_VLM__BACKEND_OPTIONS__MODEL`" in render()


def test_cli_writes_the_page(tmp_path):
    out = tmp_path / "configuration.md"
    result = CliRunner().invoke(app, ["config-doc", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_text(encoding="utf-8") == render()
