"""Backend ``scripted`` (VLM and grounding): the scripted mechanisms fed by the synthetic scenario.

The services hold the mechanisms: ``services/vlm/scripted.py`` replays a script of answers,
``services/grounding/scripted.py`` is a perfect detector over any ground-truth source. What ties
them to the test world is here: with no script, the VLM replays the synthetic scenario's answers;
grounding detects the scenario's instance images, frame by ``image.seq``. Both register under
``scripted`` on import, and the backend registry finds this module through the entry points
``vlm.scripted`` and ``grounding.scripted`` of group ``navpatch.backends`` (pyproject.toml), so
no service and no production factory imports the test world.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from navpatch.services.grounding.scripted import InstanceSource, ScriptedGroundingBackend
from navpatch.services.vlm.scripted import ScriptedVlmBackend
from navpatch.shared.backends import register_backend
from navpatch.shared.messages import RgbImage

from .scenario import SyntheticScenario


class ScriptedVlmOptions(BaseModel):
    """``backend_options`` of ``backend: scripted`` (VLM): where the answers come from."""

    model_config = ConfigDict(extra="forbid")

    script_path: str | None = Field(None, description="YAML (or JSON) script of answers")
    script: Any = Field(None, description="the script's content itself, instead of a file")
    synthetic: dict[str, Any] | None = Field(
        None,
        description="without a script: keyword arguments of the synthetic scenario whose "
        "answers are replayed (SyntheticScenario's defaults when null)",
    )
    default_latency_s: float = Field(
        0.0, ge=0, description="latency of the empty answer given before the first scripted one"
    )


def scripted_vlm(
    script_path: str | None = None,
    script: Any = None,
    synthetic: Mapping[str, Any] | None = None,
    default_latency_s: float = 0.0,
) -> ScriptedVlmBackend:
    """The scripted VLM of ``script_path`` or ``script``; with neither, the answers of
    ``SyntheticScenario(**synthetic)`` (its defaults when omitted), so ``backend: scripted``
    runs the synthetic replay with no file to write."""
    if script_path is None and script is None:
        script = SyntheticScenario(**dict(synthetic or {})).vlm_script()
        return ScriptedVlmBackend(
            script=script, default_latency_s=default_latency_s, source="synthetic scenario"
        )
    return ScriptedVlmBackend(script_path, script, default_latency_s)


class ScriptedGroundingOptions(BaseModel):
    """``backend_options`` of ``backend: scripted`` (grounding): the synthetic scenario whose
    ground truth is detected, and the detector's two numbers. The scenario fields are
    ``SyntheticScenario``'s keyword arguments, with its defaults."""

    model_config = ConfigDict(extra="forbid")

    synthetic_seed: int | None = Field(None, description="the scenario's seed (wins over seed)")
    seed: int = Field(0, description="the scenario's seed when synthetic_seed is null")
    min_pixels: int = Field(30, ge=1, description="an object's least visible pixels to be found")
    score: float = Field(0.9, ge=0, le=1, description="every detection's score")
    rate_hz: float = Field(6.0, gt=0, description="the scenario's frame rate")
    lidar_rays: int = Field(4000, ge=1, description="the scenario's rays per scan")
    duration_s: float = Field(31.0, gt=0, description="the scenario's duration")
    lidar_noise_m: float = Field(0.01, ge=0, description="the scenario's LiDAR range noise sigma")
    cache_size: int = Field(16, ge=1, description="frames the scenario keeps rendered")


def synthetic_instances(scenario: SyntheticScenario) -> InstanceSource:
    """Ground truth from ``scenario``'s frames, frame = ``image.seq``.

    The image must be that scenario's frame: its stamp and size are checked, so a replay of
    another scenario (other seed, rate or duration) fails loudly instead of detecting objects
    at the wrong place.
    """
    categories = scenario.categories

    def lookup(image: RgbImage) -> tuple[np.ndarray, dict[int, str]]:
        n = scenario.n_frames
        if not 0 <= image.seq < n or abs(scenario.stamp(image.seq) - image.stamp) > 1e-6:
            raise ValueError(
                f"image seq {image.seq} at stamp {image.stamp:.3f} s is no frame of the "
                f"synthetic scenario (rate {scenario.rate_hz} Hz, {n} frames)"
            )
        return scenario.instance_image(image.seq), categories

    return lookup


def synthetic_grounding(
    seed: int = 0, min_pixels: int = 30, score: float = 0.9, **scenario: Any
) -> ScriptedGroundingBackend:
    """The perfect detector over ``SyntheticScenario(seed, **scenario)``'s ground truth."""
    source = synthetic_instances(SyntheticScenario(seed=seed, **scenario))
    return ScriptedGroundingBackend(source, min_pixels=min_pixels, score=score)


def scripted_grounding(
    synthetic_seed: int | None = None, seed: int = 0, **options: Any
) -> ScriptedGroundingBackend:
    """Construction from configuration (``backend_options``): the synthetic scenario of
    ``synthetic_seed`` (or ``seed``); other options go to ``synthetic_grounding``."""
    return synthetic_grounding(seed=seed if synthetic_seed is None else synthetic_seed, **options)


register_backend("vlm", "scripted", ScriptedVlmOptions, scripted_vlm)
register_backend("grounding", "scripted", ScriptedGroundingOptions, scripted_grounding)
