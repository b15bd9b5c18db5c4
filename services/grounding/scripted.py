"""The scripted grounding backend: detections read from ground-truth instance images.

Instead of GroundingDINO + SAM 2.1, a ground-truth source tells, for an RGB image, the id of the
object seen at every pixel and each id's category. For every proposal, every object of the
proposal's category (names compared case-insensitively) with at least ``min_pixels`` visible
pixels becomes one detection: its mask is exactly its pixels, its box their bounding box in
pixels ``(x0, y0, x1 + 1, y1 + 1)``, its phrase, category, action, mode and extent those of the
proposal, its score fixed. This is the perfect detector; the downstream stages are then tested on
their own errors (partial views, border masks, sparse LiDAR), not on a model's.

The source is any callable ``instances(image) -> (instance image (H, W) int, {id: category})``.
This module is the mechanism only and registers nothing: backend ``scripted``, whose source is
the synthetic scenario's frames looked up by ``image.seq``, is registered by
``navpatch.synthetic.backends`` (entry point ``grounding.scripted``), so no service imports the
test world.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from navpatch.shared.messages import Detection, Proposal, RgbImage

from .backend import GroundingBackend

InstanceSource = Callable[[RgbImage], tuple[np.ndarray, dict[int, str]]]
"""Ground truth for an image: its instance id image (0: background) and id -> category."""


class ScriptedGroundingBackend(GroundingBackend):
    """A perfect detector over a ground-truth instance source."""

    name = "scripted"

    def __init__(self, instances: InstanceSource, min_pixels: int = 30, score: float = 0.9):
        if min_pixels < 1:
            raise ValueError("min_pixels must be at least 1")
        if not 0.0 <= score <= 1.0:
            raise ValueError("score must lie in [0, 1]")
        self.instances = instances
        self.min_pixels = int(min_pixels)
        self.score = float(score)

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
                found.append(Detection.of(proposal, ids == obj, self.score))
        return found
