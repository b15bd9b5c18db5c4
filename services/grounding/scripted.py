"""The scripted grounding backend: detections read from ground-truth instance images.

Instead of GroundingDINO + SAM 2.1, a ground-truth source tells, for an RGB image, the id of the
object seen at every pixel and each id's category. For every proposal, every object of the
proposal's category (names compared case-insensitively) with at least ``min_pixels`` visible
pixels becomes one detection: its mask is exactly its pixels, its box their bounding box in
pixels ``(x0, y0, x1 + 1, y1 + 1)``, its phrase, category, action, mode and extent those of the
proposal, its score fixed. This is the perfect detector; the downstream stages are then tested on
their own errors (partial views, border masks, sparse LiDAR), not on a model's.

The source is any callable ``instances(image) -> (instance image (H, W) int, {id: category})``;
``from_synthetic`` builds one from ``SyntheticScenario`` frames looked up by ``image.seq``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from navpatch.shared.messages import Detection, Mask, Proposal, RgbImage

from .backend import GroundingBackend, register_grounding_backend

InstanceSource = Callable[[RgbImage], tuple[np.ndarray, dict[int, str]]]
"""Ground truth for an image: its instance id image (0: background) and id -> category."""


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


@register_grounding_backend("scripted", ScriptedGroundingOptions)
class ScriptedGroundingBackend(GroundingBackend):
    """A perfect detector over a ground-truth instance source."""

    def __init__(self, instances: InstanceSource, min_pixels: int = 30, score: float = 0.9):
        if min_pixels < 1:
            raise ValueError("min_pixels must be at least 1")
        if not 0.0 <= score <= 1.0:
            raise ValueError("score must lie in [0, 1]")
        self.instances = instances
        self.min_pixels = int(min_pixels)
        self.score = float(score)

    @classmethod
    def from_synthetic(
        cls, seed: int = 0, min_pixels: int = 30, score: float = 0.9, **scenario: Any
    ) -> ScriptedGroundingBackend:
        """Ground truth from ``SyntheticScenario(seed, **scenario)``, frame = ``image.seq``.

        The image must be that scenario's frame: its stamp and size are checked, so a replay of
        another scenario (other seed, rate or duration) fails loudly instead of detecting
        objects at the wrong place.
        """
        from navpatch.synthetic.scenario import SyntheticScenario

        sc = SyntheticScenario(seed=seed, **scenario)
        categories = sc.categories

        def lookup(image: RgbImage) -> tuple[np.ndarray, dict[int, str]]:
            if not 0 <= image.seq < sc.n_frames or abs(sc.stamp(image.seq) - image.stamp) > 1e-6:
                raise ValueError(
                    f"image seq {image.seq} at stamp {image.stamp:.3f} s is no frame of the "
                    f"synthetic scenario (rate {sc.rate_hz} Hz, {sc.n_frames} frames)"
                )
            return sc.instance_image(image.seq), categories

        return cls(lookup, min_pixels=min_pixels, score=score)

    @classmethod
    def from_options(
        cls, synthetic_seed: int | None = None, seed: int = 0, **options: Any
    ) -> ScriptedGroundingBackend:
        """Construction from configuration (``backend_options``): the synthetic scenario of
        ``synthetic_seed`` (or ``seed``); other options go to ``from_synthetic``."""
        return cls.from_synthetic(
            seed=seed if synthetic_seed is None else synthetic_seed, **options
        )

    def detect(self, image: RgbImage, proposals: Sequence[Proposal]) -> list[Detection]:
        ids, categories = self.instances(image)
        ids = np.asarray(ids)
        h, w = image.image.shape[:2]
        if ids.shape != (h, w):
            raise ValueError(f"instance image {ids.shape} does not match the RGB image {(h, w)}")
        counts = np.bincount(ids.ravel().clip(min=0), minlength=max(categories, default=0) + 1)
        by_category: dict[str, list[int]] = {}
        for obj, category in sorted(categories.items()):
            if obj > 0 and counts[obj] >= self.min_pixels:
                by_category.setdefault(category.strip().lower(), []).append(obj)
        found: list[Detection] = []
        for proposal in proposals:
            for obj in by_category.get(proposal.category.strip().lower(), []):
                found.append(self._detection(ids == obj, proposal))
        return found

    def _detection(self, mask: np.ndarray, proposal: Proposal) -> Detection:
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        return Detection(
            box=(float(cols[0]), float(rows[0]), float(cols[-1] + 1), float(rows[-1] + 1)),
            mask=Mask.from_array(mask),
            phrase=proposal.phrase,
            category=proposal.category,
            action=proposal.action,
            mode=proposal.mode,
            extent=proposal.extent,
            score=self.score,
        )
