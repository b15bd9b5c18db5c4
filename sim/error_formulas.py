"""The small formulas the simulated backends draw their errors from (``error_models.yaml``).

Latency, recall by pixel area, false-positive rates by cause, phrase confusion, mask bleed and
false regions: each a pure function of its parameters, so each is unit-tested on its own.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .error_models import Confusion, FalsePositives, Latency, Recall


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


def confusion_rate(confusion: Confusion, own_area_px: float, recall: Recall, scale: float) -> float:
    """Expected confusion boxes per frame of a confusable (phrase, object) pair: the maximum
    rate times the share of recall the phrase's own target lacks at ``own_area_px`` visible
    pixels (0 when the target is out of view: the detector boxes the most similar thing)."""
    lacking = 1.0 - recall_probability(own_area_px, recall, scale) / recall.max
    return confusion.max_per_frame * lacking


def confusable_pairs(
    rng: np.random.Generator, categories: list[str], n_objects: int, p: float
) -> set[tuple[str, int]]:
    """The (category, object index) pairs that are confusable in one trial: each of the
    ``len(categories) x n_objects`` pairs independently with probability ``p`` (pairs of a
    category with its own objects are drawn too and ignored by the caller)."""
    draws = rng.random((len(categories), n_objects)) < p
    return {(c, j) for i, c in enumerate(categories) for j in np.flatnonzero(draws[i]).tolist()}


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
