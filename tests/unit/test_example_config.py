"""``deploy/navpatch.example.yaml`` works as shipped: it validates, and the files it names (the
static map and the VLM script under ``deploy/example/``) exist and load with the services' own
loaders, from the repository root as the README runs ``navpatch up --config`` on it."""

from __future__ import annotations

import os
from pathlib import Path

from navpatch.services.fusion.static_map import static_map_from_config
from navpatch.services.vlm.scripted import ScriptedVlmBackend
from navpatch.settings import load_settings

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "deploy" / "navpatch.example.yaml"


def test_example_names_files_that_exist_and_load(monkeypatch):
    monkeypatch.chdir(ROOT)
    for key in [k for k in os.environ if k.startswith("NAVPATCH_")]:
        monkeypatch.delenv(key)
    s = load_settings(EXAMPLE)
    assert s.vlm.backend == "scripted" and s.grounding.backend == "scripted"
    script = s.vlm.backend_options["script_path"]
    assert Path(script).is_file(), script
    assert ScriptedVlmBackend(script_path=script) is not None
    assert Path(s.fusion.map_yaml).is_file(), s.fusion.map_yaml
    static = static_map_from_config(s.fusion)
    assert static.costs.size > 0 and (static.costs == 254).any()  # walls
