"""The one backend registry (``shared.backends``): every backend has an options model, the options
are checked when the configuration loads, and registering costs no heavy import."""

from __future__ import annotations

import inspect
import json
import subprocess
import sys

import pytest

from navpatch.errors import UserError
from navpatch.settings import effective_config, load_settings
from navpatch.shared.backends import FreeOptions, known_backends, options_model
from navpatch.synthetic.backends import (
    ScriptedGroundingOptions,
    ScriptedVlmOptions,
    scripted_grounding,
    scripted_vlm,
    synthetic_grounding,
)
from navpatch.synthetic.scenario import SyntheticScenario

IN_TREE = {"vlm": ["openai", "scripted", "sim"], "grounding": ["gdino_sam2", "scripted", "sim"]}


def test_every_in_tree_backend_is_known_and_has_an_options_model():
    for kind, names in IN_TREE.items():
        assert set(names) <= set(known_backends(kind))
        for name in names:
            model = options_model(kind, name)
            assert model is not FreeOptions and model.model_config.get("extra") == "forbid"


def defaults(fn, skip=()) -> dict:
    params = inspect.signature(fn).parameters.values()
    return {
        p.name: p.default
        for p in params
        if p.default is not inspect.Parameter.empty and p.name not in skip
    }


def test_option_defaults_are_the_constructors_defaults():
    vlm = ScriptedVlmOptions()
    assert defaults(scripted_vlm) == vlm.model_dump()
    ground = ScriptedGroundingOptions().model_dump()
    scenario = defaults(SyntheticScenario.__init__)
    expected = {**scenario, **defaults(scripted_grounding)}
    expected |= defaults(synthetic_grounding)
    assert ground == expected
    from navpatch.sim.backends import SimBackendOptions, SimVlmBackend

    sim = SimBackendOptions(truth="t").model_dump()
    assert {k: v for k, v in sim.items() if k != "truth"} == defaults(
        SimVlmBackend.__init__, skip=("state",)
    )


BAD = [  # (section, backend, options, the field the error names, what it says)
    ("vlm", "scripted", {"script_pth": "x"}, "script_pth", "unknown key"),
    ("vlm", "openai", {"timeout_s": 0}, "timeout_s", "greater than 0"),
    ("grounding", "gdino_sam2", {"devise": "cpu"}, "devise", "unknown key"),
    ("grounding", "sim", {}, "truth", "Field required"),
    ("grounding", "scripted", {"score": 2}, "score", "less than or equal to 1"),
]


@pytest.mark.parametrize(("section", "backend", "options", "field", "message"), BAD)
def test_a_bad_option_is_an_error_at_load_naming_the_field(
    section, backend, options, field, message
):
    with pytest.raises(UserError) as err:
        load_settings(**{section: {"backend": backend, "backend_options": options}})
    assert err.value.field == f"{section}.backend_options.{field}"
    assert message in err.value.message


def test_an_unknown_backend_is_an_error_at_load():
    with pytest.raises(UserError) as err:
        load_settings(vlm={"backend": "opneai"})
    assert err.value.field == "vlm.backend"
    assert "unknown vlm backend 'opneai'; known: openai, scripted, sim" in err.value.message


def test_a_bad_option_value_is_not_echoed():
    """A key pasted into the wrong option must not reach the error line (or a log)."""
    secret = "sk-do-not-print-me"
    with pytest.raises(UserError) as err:
        load_settings(vlm={"backend": "openai", "backend_options": {"max_tokens": secret}})
    assert "vlm.backend_options.max_tokens" in str(err.value) and secret not in str(err.value)


def test_the_effective_configuration_shows_every_option_with_its_default():
    s = load_settings(grounding={"backend": "gdino_sam2", "backend_options": {"device": "cpu"}})
    shown = json.loads(effective_config(s))["grounding"]["backend_options"]
    assert shown["device"] == "cpu" and shown["box_threshold"] == 0.35
    assert shown["detector_path"] == "grounding-dino-tiny"
    assert load_settings().vlm.backend_options == ScriptedVlmOptions().model_dump()


def test_checking_options_imports_neither_torch_nor_the_openai_client_nor_the_simulator():
    code = (
        "import sys\n"
        "from navpatch.settings import load_settings\n"
        "load_settings(vlm={'backend': 'openai'}, grounding={'backend': 'gdino_sam2'})\n"
        "print(*(m in sys.modules for m in ('torch', 'openai', 'navpatch.sim.backends')))\n"
        "load_settings(vlm={'backend': 'sim', 'backend_options': {'truth': 't'}})\n"
        "print('navpatch.sim.backends' in sys.modules, 'mujoco' in sys.modules)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.split() == ["False", "False", "False", "True", "False"]
