"""``navpatch up --perception real``: the services' environment selects the real backends, and a
missing model folder or API key stops the launch with a clear message before anything starts.

The last test launches the grounding and VLM services for real on tiny random models and a VLM
URL nobody listens on (no request is sent: no camera runs), and reads their logged configuration.
"""

import contextlib
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from navpatch.cli import app
from navpatch.launcher import PROFILES, free_port
from navpatch.perception_mode import check, perception_overrides, to_env
from navpatch.settings import load_settings

pytestmark = pytest.mark.integration


def fake_models(root):
    """Folders the backend's path check accepts (a config.json each); nothing loads them."""
    for sub in ("grounding-dino-tiny", "sam2.1-hiera-tiny"):
        (root / sub).mkdir(parents=True)
        (root / sub / "config.json").write_text("{}")
    return root


def test_real_perception_is_environment_the_children_read(tmp_path, monkeypatch):
    env = to_env(perception_overrides("real", tmp_path / "models"))
    assert env == {
        "NAVPATCH_VLM__BACKEND": "openai",
        "NAVPATCH_GROUNDING__BACKEND": "gdino_sam2",
        "NAVPATCH_GROUNDING__BACKEND_OPTIONS__MODEL_DIR": str((tmp_path / "models").resolve()),
    }
    config = tmp_path / "navpatch.yaml"  # the file's backend options survive, field by field
    config.write_text(
        "vlm: {backend: scripted, backend_options: {model: qwen3-vl-plus}}\n"
        "grounding: {backend_options: {device: cpu, box_threshold: 0.3}}\n"
    )
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    s = load_settings(config)
    assert (s.vlm.backend, s.vlm.backend_options["model"]) == ("openai", "qwen3-vl-plus")
    assert s.grounding.backend == "gdino_sam2"
    given = {"device": "cpu", "box_threshold": 0.3, "model_dir": (tmp_path / "models").resolve()}
    assert {k: s.grounding.backend_options[k] for k in given} == given
    assert to_env(perception_overrides("scripted")) == {
        "NAVPATCH_VLM__BACKEND": "scripted",
        "NAVPATCH_GROUNDING__BACKEND": "scripted",
    }
    assert perception_overrides(None) == {}


def up(*args) -> SimpleNamespace:
    """``navpatch up ARGS`` in this process: its exit code and its output in one line."""
    result = CliRunner().invoke(app, ["up", "--port", str(free_port()), *args])
    output = " ".join(result.output.replace("│", " ").split())  # unwrap rich's error box
    return SimpleNamespace(exit_code=result.exit_code, output=output)


def test_missing_model_folder_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("DASHSCOPE_API_KEY", "sk-test")
    result = up("--perception", "real", "--model-dir", str(tmp_path / "nowhere"))
    assert result.exit_code == 2  # a usage error, before anything starts
    assert "hf download IDEA-Research/grounding-dino-tiny" in result.output
    result = up("--perception", "real")  # no folder anywhere
    assert result.exit_code != 0 and "--model-dir" in result.output


def test_missing_api_key_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.delenv("DASHSCOPE_API_KEY", raising=False)
    result = up("--perception", "real", "--model-dir", str(fake_models(tmp_path)))
    assert result.exit_code != 0 and "DASHSCOPE_API_KEY" in result.output
    real = load_settings(**perception_overrides("real"))  # no model folder, no key
    check(real, PROFILES["robot"], model_dir_given=False)  # the robot runs neither service
    with pytest.raises(ValueError, match=r"no model_dir is set.*; vlm .*DASHSCOPE_API_KEY"):
        check(real, PROFILES["edge"], model_dir_given=False)


def test_model_dir_without_the_real_grounding_backend_is_refused(tmp_path):
    result = up("--perception", "scripted", "--model-dir", str(fake_models(tmp_path)))
    assert (
        result.exit_code != 0 and "--model-dir is for grounding.backend gdino_sam2" in result.output
    )
    assert up("--perception", "simulated").exit_code != 0


def test_up_real_runs_the_services_on_the_real_backends(tmp_path):
    import PIL  # noqa: F401  (the grounding extra: a missing one fails, never skips)
    import torch  # noqa: F401
    import transformers  # noqa: F401

    from navpatch.services.grounding.hf_tiny import write_tiny_models

    models = write_tiny_models(tmp_path / "models")
    config = tmp_path / "navpatch.yaml"
    config.write_text(
        "vlm: {backend_options: {base_url: 'http://127.0.0.1:9/v1', api_key_env: null}}\n"
        "grounding: {backend_options: {device: cpu, warmup_image_hw: [48, 64]}}\n"
    )
    logs = tmp_path / "logs"
    cmd = [sys.executable, "-m", "navpatch.cli", "up", "--perception", "real"]
    cmd += ["--model-dir", str(models), "--config", str(config), "--services", "grounding,vlm"]
    cmd += ["--port", str(free_port()), "--log-dir", str(logs)]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stderr], daemon=True).start()
    seen = []
    try:
        deadline = time.monotonic() + 90
        while not any(re.search(r"up.*Ctrl-C", line) for line in seen):
            assert time.monotonic() < deadline and proc.poll() is None, "".join(seen)
            with contextlib.suppress(queue.Empty):
                seen.append(lines.get(timeout=0.2))
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    grounding, vlm = ((logs / f"{s}.log").read_text() for s in ("grounding", "vlm"))
    assert '"backend": "gdino_sam2"' in grounding and str(models) in grounding
    assert "grounding[0] up" in grounding
    assert "VLM backend openai: model qwen3-vl-flash at http://127.0.0.1:9/v1" in vlm
