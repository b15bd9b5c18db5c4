"""``navpatch up --perception``: which VLM and grounding backends the launched services run.

``scripted`` is the default configuration's pair (the synthetic scenario's scripted answers and
detections); ``real`` is a vision chat model over an OpenAI-compatible API (``vlm.backend:
openai``, Qwen3-VL on DashScope by default) with GroundingDINO + SAM 2.1 (``grounding.backend:
gdino_sam2``). Without ``--perception`` the configuration decides, as before.

The choice reaches the service processes the way every setting does: as ``NAVPATCH_<SECTION>__
<FIELD>`` environment variables, which take precedence over the YAML file and merge with it field
by field, so the file still gives the backends' options (the VLM's ``base_url`` and ``model``, the
grounding device and thresholds). In the launcher's own process the same values are applied as
settings overrides, and ``check`` then refuses to start when a real backend could not: no model
folder, no API key, options that do not parse. Failing here names the problem once, instead of a
service dying at start.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from navpatch.settings import NavPatchSettings

PERCEPTION: dict[str, dict[str, str]] = {
    "scripted": {"vlm": "scripted", "grounding": "scripted"},
    "real": {"vlm": "openai", "grounding": "gdino_sam2"},
}
"""The backend each of the two perception services runs, per ``--perception`` choice."""


def perception_overrides(mode: str | None, model_dir: Path | None = None) -> dict[str, Any]:
    """The settings ``mode`` and ``model_dir`` stand for, as nested sections (empty: none)."""
    if mode is not None and mode not in PERCEPTION:
        raise ValueError(f"unknown perception {mode!r}; known: {', '.join(PERCEPTION)}")
    overrides: dict[str, Any] = {}
    for section, backend in PERCEPTION.get(mode, {}).items():
        overrides[section] = {"backend": backend}
    if model_dir is not None:
        backend = overrides.get("grounding", {}).get("backend", "gdino_sam2")
        if backend != "gdino_sam2":  # its options would not take model_dir
            raise ValueError(f"--model-dir is for grounding.backend gdino_sam2, not {backend}")
        options = {"model_dir": str(Path(model_dir).expanduser().resolve())}
        overrides.setdefault("grounding", {})["backend_options"] = options
    return overrides


def to_env(overrides: dict[str, Any], prefix: str = "NAVPATCH_") -> dict[str, str]:
    """Nested settings as ``NAVPATCH_<SECTION>__<FIELD>`` environment variables."""
    env = {}
    for key, value in overrides.items():
        name = f"{prefix}{key.upper()}"
        if isinstance(value, dict):
            env.update(to_env(value, name + "__"))
        else:
            env[name] = str(value)
    return env


def check(settings: NavPatchSettings, services: Iterable[str], model_dir_given: bool) -> None:
    """Raise ``ValueError`` naming every reason the real backends of ``services`` cannot start."""
    services = set(services)
    problems = []
    if "grounding" in services:
        problems += _grounding_problems(settings, model_dir_given)
    if "vlm" in services and settings.vlm.backend == "openai":
        from navpatch.services.vlm.openai_backend import parse_options, resolve_api_key

        try:
            resolve_api_key(parse_options(settings.vlm.backend_options))
        except ValueError as exc:
            problems.append(f"vlm (backend openai): {exc}")
    if problems:
        raise ValueError("cannot start: " + "; ".join(problems))


def _grounding_problems(settings: NavPatchSettings, model_dir_given: bool) -> list[str]:
    from navpatch.services.grounding.gdino_sam2_config import GdinoSam2Options

    backend = settings.grounding.backend
    if backend != "gdino_sam2":
        if model_dir_given:
            return [f"--model-dir is for grounding.backend gdino_sam2, not {backend}"]
        return []
    try:
        GdinoSam2Options(**settings.grounding.backend_options).model_paths()
    except ValidationError as exc:
        return [f"grounding.backend_options for gdino_sam2: {exc}"]
    except FileNotFoundError as exc:
        where = "--model-dir DIR or grounding.backend_options.model_dir"
        return [f"{exc} (the model folder comes from {where})"]
    return []
