"""The error-model parameters of the simulated perception and their loader.

Every number lives in ``error_models.yaml`` beside this module, each with its reason; this module
only validates that file (``ErrorModels``: VLM, grounding, camera physics, the calibration
protocol), applies dotted overrides for the calibration grid (``with_values``) and derives the
random generators. The formulas the backends draw from are in ``error_formulas``, the camera's
physical errors in ``camera_errors``.

Randomness: one ``numpy.random.Generator`` per backend, seeded from (trial seed, backend stream
name), so the VLM's and the detector's draws are independent of each other and a trial is
reproducible from its seed alone. Trial seeds come from ``trial_seed``: the same seed for a
layout and trial index in every configuration, so configurations are compared on paired trials.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from navpatch.shared import yamlio
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel

DEFAULT_PATH = Path(__file__).with_name("error_models.yaml")


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Latency(_Section):
    """Lognormal latency: median ``median_s``, log-space spread ``sigma_log``, floor ``min_s``."""

    median_s: float = Field(gt=0)
    sigma_log: float = Field(ge=0)
    min_s: float = Field(ge=0)


class Seeds(_Section):
    evaluation_base: int = Field(ge=0)
    calibration_base: int = Field(ge=0)
    vlm_stream: str = Field(min_length=1)
    grounding_stream: str = Field(min_length=1)


class Confidence(_Section):
    base: float = Field(ge=0, le=1)
    sigma: float = Field(ge=0)
    wrong_action_shift: float = Field(ge=-1, le=1)


class VlmErrors(_Section):
    latency: Latency
    min_visible_px: float = Field(ge=1)
    min_visible_length_px: float = Field(ge=1)
    miss_probability: float = Field(ge=0, le=1)
    wrong_action_probability: float = Field(ge=0, le=1)
    wrong_action_to: dict[Action, dict[Action, float]]
    wrong_extend_mode: ExtendMode
    wrong_extend_extent: ExtentLevel
    extend_mode_error_probability: float = Field(ge=0, le=1)
    extend_extent_error_probability: float = Field(ge=0, le=1)
    confidence: Confidence

    @model_validator(mode="after")
    def _confusion(self):
        for action in Action:
            weights = self.wrong_action_to.get(action)
            if not weights:
                raise ValueError(f"wrong_action_to needs an entry for {action.value}")
            if action in weights:
                raise ValueError(f"wrong_action_to[{action.value}] may not name {action.value}")
            if any(w <= 0 for w in weights.values()):
                raise ValueError(f"wrong_action_to[{action.value}] weights must be positive")
        return self


class Recall(_Section):
    max: float = Field(gt=0, le=1)
    area50_px: float = Field(gt=0)
    log_width: float = Field(gt=0)
    correlation_time_s: float = Field(ge=0)


class FalsePositives(_Section):
    scale: float = Field(ge=0)
    base_per_frame: float = Field(ge=0)
    distance_onset_m: float = Field(ge=0)
    distance_per_m: float = Field(ge=0)
    staleness_per_rad: float = Field(ge=0)
    max_per_frame: int = Field(ge=0)
    blob_min_px: float = Field(gt=0)
    blob_max_px: float = Field(gt=0)
    near_offset_min: float = Field(ge=0)
    near_offset_max: float = Field(ge=0)
    near_lateral_max_deg: float = Field(ge=0, le=90)
    near_depth_tolerance_m: float = Field(ge=0)
    near_area_min: float = Field(gt=0)
    near_area_max: float = Field(gt=0)
    blob_aspect_max: float = Field(ge=1)

    @model_validator(mode="after")
    def _ranges(self):
        for lo, hi in (
            ("blob_min_px", "blob_max_px"),
            ("near_offset_min", "near_offset_max"),
            ("near_area_min", "near_area_max"),
        ):
            if getattr(self, lo) > getattr(self, hi):
                raise ValueError(f"{lo} must not exceed {hi}")
        return self


class Confusion(_Section):
    """Phrase confusion: a (phrase, object) pair is confusable in a trial with
    ``pair_probability``; a confusable pair fires with ``max_per_frame`` x the share of recall
    the phrase's own target lacks (see ``confusion_rate``)."""

    pair_probability: float = Field(ge=0, le=1)
    max_per_frame: float = Field(ge=0, le=1)


class Bleed(_Section):
    probability: float = Field(ge=0, le=1)
    min_px: int = Field(ge=1)
    max_px: int = Field(ge=1)
    depth_tolerance_m: float = Field(ge=0)


class BorderCut(_Section):
    touch_px: int = Field(ge=1)
    probability: float = Field(ge=0, le=1)
    min_px: int = Field(ge=1)
    max_px: int = Field(ge=1)


class Score(_Section):
    true_mean: float = Field(ge=0, le=1)
    false_mean: float = Field(ge=0, le=1)
    sigma: float = Field(ge=0)
    floor: float = Field(ge=0, le=1)


class GroundingErrors(_Section):
    latency: Latency
    recall: Recall
    min_mask_px: float = Field(ge=1)
    false_positives: FalsePositives
    confusion: Confusion
    bleed: Bleed
    border_cut: BorderCut
    score: Score


class DepthPhysics(_Section):
    """Stereo depth errors (D4xx): RMS z^2 subpixel / (focal baseline), invalid pixels."""

    subpixel_px: float = Field(ge=0)
    baseline_m: float = Field(gt=0)
    focal_px: float = Field(gt=0)
    invalid_fraction: float = Field(ge=0, le=1)
    edge_jump_m: float = Field(gt=0)
    edge_invalid_probability: float = Field(ge=0, le=1)
    dark_luminance: float = Field(ge=0, le=255)
    dark_invalid_probability: float = Field(ge=0, le=1)

    @property
    def noise_k(self) -> float:
        """k of the RMS error k z^2 (1/m)."""
        return self.subpixel_px / (self.focal_px * self.baseline_m)


class ExtrinsicError(_Section):
    rotation_sigma_deg: float = Field(ge=0)
    translation_sigma_m: float = Field(ge=0)


class TimeOffset(_Section):
    bias_sigma_ms: float = Field(ge=0)
    jitter_sigma_ms: float = Field(ge=0)


class CameraErrors(_Section):
    depth: DepthPhysics
    extrinsic: ExtrinsicError
    time_offset: TimeOffset


class Calibration(_Section):
    """The calibration protocol, fixed before any comparison (see the YAML file)."""

    status: Literal["uncalibrated", "calibrated"]
    target: str
    target_row: dict[str, float]
    fitted_metrics: list[str]
    acceptance_pp: float = Field(gt=0)
    free_parameters: list[str]
    grid: dict[str, list[float]]
    protocol: list[str]
    record: str | dict[str, Any] | None = None

    @model_validator(mode="after")
    def _consistent(self):
        if set(self.grid) != set(self.free_parameters):
            raise ValueError("calibration grid must list exactly the free parameters")
        if not set(self.fitted_metrics) <= set(self.target_row):
            raise ValueError("every fitted metric needs a target value")
        if self.status == "calibrated" and not self.record:
            raise ValueError("a calibrated file must carry its calibration record")
        return self


class ErrorModels(_Section):
    """The whole file: seeds, VLM errors, grounding errors, camera physics, calibration."""

    version: Literal[2]
    reference_image_px: int = Field(gt=0)
    seeds: Seeds
    vlm: VlmErrors
    grounding: GroundingErrors
    camera: CameraErrors
    calibration: Calibration

    @model_validator(mode="after")
    def _free_parameters_exist(self):
        data = self.model_dump()
        for path in self.calibration.free_parameters:
            node: Any = data
            for part in path.split("."):
                if not isinstance(node, dict) or part not in node:
                    raise ValueError(f"calibration parameter {path!r} is not in the file")
                node = node[part]
        return self

    def with_values(self, values: Mapping[str, Any]) -> ErrorModels:
        """A validated copy with dotted-path values replaced (``{"vlm.miss_probability": 0}``)."""
        data = self.model_dump(mode="json")
        for path, value in values.items():
            *parents, leaf = path.split(".")
            node = data
            for part in parents:
                if not isinstance(node.get(part), dict):
                    raise KeyError(f"no section {part!r} in {path!r}")
                node = node[part]
            if leaf not in node:
                raise KeyError(f"no parameter {path!r}")
            node[leaf] = value
        return ErrorModels.model_validate(data)

    def pixel_scale(self, height: int, width: int) -> float:
        """Area factor from the reference resolution to an ``height`` x ``width`` image."""
        return height * width / self.reference_image_px


def load_error_models(
    path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> ErrorModels:
    """Read and validate the error-model file (this module's YAML by default)."""
    source = Path(path) if path is not None else DEFAULT_PATH
    data = yamlio.safe_load(source.read_text())
    params = ErrorModels.model_validate(data)
    return params.with_values(overrides) if overrides else params


def backend_rng(trial_seed: int, stream: str) -> np.random.Generator:
    """The generator of one backend in one trial, from (trial seed, stream name)."""
    if trial_seed < 0:
        raise ValueError("trial seed must be >= 0")
    return np.random.default_rng(np.random.SeedSequence([trial_seed, zlib.crc32(stream.encode())]))


def trial_seed(params: ErrorModels, layout: str, index: int, calibration: bool = False) -> int:
    """Seed of trial ``index`` of ``layout``: equal across configurations (paired trials),
    disjoint between calibration and evaluation runs."""
    base = params.seeds.calibration_base if calibration else params.seeds.evaluation_base
    return base + 1000 * (zlib.crc32(layout.encode()) % 997) + index
