"""The error-model parameters of the simulated perception, their loader, and their formulas.

Every number lives in ``error_models.yaml`` beside this module, each with its reason; this module
only validates that file (``ErrorModels``), applies dotted overrides for the calibration grid
(``with_values``), derives the random generators, and holds the small formulas the backends draw
from (latency, recall, false-positive rate, mask bleed, false regions), so each can be
unit-tested on its own.

Randomness: one ``numpy.random.Generator`` per backend, seeded from (trial seed, backend stream
name), so the VLM's and the detector's draws are independent of each other and a trial is
reproducible from its seed alone. Trial seeds come from ``trial_seed``: the same seed for a
layout and trial index in every configuration, so configurations are compared on paired trials.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import cv2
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
    on_object_probability: float = Field(ge=0, le=1)
    blob_min_px: float = Field(gt=0)
    blob_max_px: float = Field(gt=0)
    near_offset_min: float = Field(ge=0)
    near_offset_max: float = Field(ge=0)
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
    bleed: Bleed
    border_cut: BorderCut
    score: Score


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
    """The whole file: seeds, VLM errors, grounding errors, calibration protocol."""

    version: Literal[1]
    reference_image_px: int = Field(gt=0)
    seeds: Seeds
    vlm: VlmErrors
    grounding: GroundingErrors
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


def draw_latency(rng: np.random.Generator, latency: Latency) -> float:
    """One lognormal latency draw, seconds (its median is ``median_s`` before the floor)."""
    value = latency.median_s * math.exp(latency.sigma_log * rng.standard_normal())
    return max(latency.min_s, value)


def recall_probability(area_px: float, recall: Recall, scale: float = 1.0) -> float:
    """Detection probability of an object with ``area_px`` visible pixels: logistic in log
    area, ``max / 2`` at ``area50_px * scale``."""
    if area_px <= 0:
        return 0.0
    z = (math.log(area_px) - math.log(recall.area50_px * scale)) / recall.log_width
    return recall.max / (1.0 + math.exp(-z))


def false_positive_rates(
    fp: FalsePositives, staleness_rad: float, target_distances_m: list[float]
) -> tuple[float, float, list[float]]:
    """Expected false detections per frame for one proposal, by cause: (base, staleness,
    per visible target instance at its distance); a visible target needs a finite distance."""
    if not all(math.isfinite(d) for d in target_distances_m):
        raise ValueError("every visible target object needs a finite distance_m")
    base = fp.scale * fp.base_per_frame
    stale = fp.scale * fp.staleness_per_rad * max(0.0, staleness_rad)
    per_target = [
        fp.scale * fp.distance_per_m * max(0.0, d - fp.distance_onset_m) for d in target_distances_m
    ]
    return base, stale, per_target


def bleed_mask(
    mask: np.ndarray, depth_m: np.ndarray | None, radius_px: int, tolerance_m: float
) -> np.ndarray:
    """``mask`` grown by ``radius_px`` into pixels at similar or farther depth than the masked
    object's median (or with invalid depth); a plain dilation when there is no depth image."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_px + 1, 2 * radius_px + 1))
    grown = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool) & ~mask
    if depth_m is not None:
        valid = np.isfinite(depth_m) & (depth_m > 0)
        own = depth_m[mask & valid]
        if own.size:
            grown &= ~valid | (depth_m >= float(np.median(own)) - tolerance_m)
    return mask | grown


def ellipse_mask(
    shape: tuple[int, int], centre_xy: tuple[float, float], area_px: float, aspect: float
) -> np.ndarray:
    """An axis-aligned filled ellipse of ``area_px`` and width/height ``aspect`` (clipped)."""
    a = math.sqrt(area_px * aspect / math.pi)
    b = math.sqrt(area_px / (aspect * math.pi))
    yy, xx = np.ogrid[: shape[0], : shape[1]]
    return ((xx - centre_xy[0]) / a) ** 2 + ((yy - centre_xy[1]) / b) ** 2 <= 1.0
