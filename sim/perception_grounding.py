"""The simulated grounding backend (GroundingDINO + SAM 2.1 as the paper's errors describe them).

See ``navpatch.sim.perception`` for what it models; it shares that module's backend base (truth
source, parameters, seeded generator, shared state). Registered as ``sim`` on import.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from navpatch.services.grounding.backend import GroundingBackend, register_grounding_backend
from navpatch.shared.messages import Detection, Mask, Proposal, RgbImage

from .error_models import (
    bleed_mask,
    draw_latency,
    ellipse_mask,
    false_positive_rates,
    recall_probability,
)
from .perception import _key, _SimBackend
from .truth import FrameTruth, ObjectTruth, PerceptionState


@register_grounding_backend("sim")
class SimGroundingBackend(_SimBackend, GroundingBackend):
    """The simulated GroundingDINO + SAM 2.1, arguments as for ``SimVlmBackend``; give both the
    same ``truth`` (or the same ``state``) so the staleness of a phrase can be measured."""

    def __init__(
        self,
        truth,
        params=None,
        seed: int = 0,
        state: PerceptionState | None = None,
        link: Mapping[str, Any] | None = None,
    ):
        self._setup(truth, params, seed, state, "grounding_stream", "grounding", link)
        self._latent: dict[tuple[int, str], tuple[float, float]] = {}
        self.last_latency_s = 0.0

    def detect(self, image: RgbImage, proposals: Sequence[Proposal]) -> list[Detection]:
        """True detections (recall by area) and false ones (base, staleness, distance)."""
        frame = self._frame(image)
        self.last_latency_s = draw_latency(self.rng, self.params.grounding.latency)
        self.state.grounding_latency_s[image.seq] = self.last_latency_s
        if not proposals:
            return []
        scale = self.params.pixel_scale(*frame.shape)
        counts = frame.pixel_counts()
        stale = self.state.staleness_rad(
            image.stamp, [q.category for q in proposals], frame.camera_yaw_rad
        )
        found: list[Detection] = []
        for proposal in proposals:
            key = _key(proposal.category)
            targets = [o for o in frame.objects if _key(o.category) == key and counts[o.index]]
            for obj in targets:
                if self._found(obj, key, counts[obj.index], scale, image.stamp):
                    self._emit(found, self._segment(frame, obj, scale), proposal, True, scale)
                else:
                    self.state.counters["grounding_missed"] += 1
            self._false_detections(found, frame, proposal, targets, counts, scale, stale)
        return found

    def _found(self, obj: ObjectTruth, key: str, area: int, scale: float, stamp: float) -> bool:
        """Recall draw with persistence: a latent normal per instance, an Ornstein-Uhlenbeck
        process in sensor time, thresholded at the recall probability (marginal = recall)."""
        recall = self.params.grounding.recall
        eps = float(self.rng.standard_normal())
        prev = self._latent.get((obj.index, key))
        if prev is None or recall.correlation_time_s == 0:
            z = eps
        else:
            rho = math.exp(-max(0.0, stamp - prev[1]) / recall.correlation_time_s)
            z = rho * prev[0] + math.sqrt(1.0 - rho * rho) * eps
        self._latent[(obj.index, key)] = (z, stamp)
        u = 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))
        return u < recall_probability(area, recall, scale)

    def _segment(self, frame: FrameTruth, obj: ObjectTruth, scale: float) -> np.ndarray:
        """SAM's mask of an object: its pixels, maybe bled outward, maybe cut at the border."""
        mask = frame.mask(obj.index)
        bleed = self.params.grounding.bleed
        if self.rng.random() < bleed.probability:
            r = _length(int(self.rng.integers(bleed.min_px, bleed.max_px + 1)), scale)
            mask = bleed_mask(mask, frame.depth_m, r, bleed.depth_tolerance_m)
            self.state.counters["grounding_bled"] += 1
        return self._border_cut(mask, scale)

    def _border_cut(self, mask: np.ndarray, scale: float) -> np.ndarray:
        """Per image edge the mask touches, maybe drop a strip along it (a box stopping short)."""
        cut = self.params.grounding.border_cut
        t = _length(cut.touch_px, scale)
        for edge in (mask, mask[::-1], mask.T, mask.T[::-1]):  # views: top, bottom, left, right
            if edge[:t].any() and self.rng.random() < cut.probability:
                edge[: _length(int(self.rng.integers(cut.min_px, cut.max_px + 1)), scale)] = False
                self.state.counters["grounding_border_cut"] += 1
        return mask

    def _false_detections(self, found, frame, proposal, targets, counts, scale, stale) -> None:
        """Poisson count of false boxes by cause (base, staleness, each target's distance)."""
        fp = self.params.grounding.false_positives
        base, stale_rate, per_target = false_positive_rates(
            fp, stale, [t.distance_m for t in targets]
        )
        causes: list[ObjectTruth | str] = ["base", "stale", *targets]
        rates = np.array([base, stale_rate, *per_target])
        total = float(rates.sum())
        if total <= 0:
            return
        min_px = self.params.grounding.min_mask_px * scale
        key = _key(proposal.category)
        others = [o for o in frame.objects if _key(o.category) != key and counts[o.index] >= min_px]
        own = np.isin(frame.instance, [t.instance_id for t in targets])
        for _ in range(min(int(self.rng.poisson(total)), fp.max_per_frame)):
            cause = causes[int(self.rng.choice(len(causes), p=rates / total))]
            label = cause if isinstance(cause, str) else "distance"
            self.state.counters[f"false_{label}"] += 1
            if others and self.rng.random() < fp.on_object_probability:
                other = others[int(self.rng.integers(len(others)))]
                mask = self._segment(frame, other, scale)
                self.state.counters["false_on_object"] += 1
            else:
                near = None if isinstance(cause, str) else cause
                mask = self._blob(frame, near, counts, scale) & ~own
                self.state.counters["false_on_background"] += 1
            self._emit(found, mask, proposal, False, scale)

    def _blob(self, frame, near: ObjectTruth | None, counts, scale: float) -> np.ndarray:
        """An elliptic false region: next to a small target, or anywhere in the image."""
        fp, rng = self.params.grounding.false_positives, self.rng
        h, w = frame.shape
        floor_px = fp.blob_min_px * scale
        if near is not None:
            ys, xs = np.nonzero(frame.mask(near.index))
            size = math.sqrt(counts[near.index])
            offset = size * rng.uniform(fp.near_offset_min, fp.near_offset_max)
            angle = rng.uniform(0.0, math.tau)
            cx, cy = xs.mean() + offset * math.cos(angle), ys.mean() + offset * math.sin(angle)
            area = max(
                floor_px, counts[near.index] * rng.uniform(fp.near_area_min, fp.near_area_max)
            )
        else:
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            area = math.exp(rng.uniform(math.log(floor_px), math.log(fp.blob_max_px * scale)))
        aspect = math.exp(rng.uniform(-1.0, 1.0) * math.log(fp.blob_aspect_max))
        return ellipse_mask((h, w), (cx, cy), area, aspect)

    def _emit(self, found, mask: np.ndarray, proposal: Proposal, true: bool, scale: float) -> None:
        """Append a detection for ``mask`` (box = its bounding box) unless SAM would drop it."""
        g = self.params.grounding
        if mask.sum() < g.min_mask_px * scale:
            self.state.counters["grounding_dropped_small"] += 1
            return
        s = g.score
        score = (s.true_mean if true else s.false_mean) + s.sigma * self.rng.standard_normal()
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        found.append(
            Detection(
                box=(float(cols[0]), float(rows[0]), float(cols[-1] + 1), float(rows[-1] + 1)),
                mask=Mask.from_array(mask),
                phrase=proposal.phrase,
                category=proposal.category,
                action=proposal.action,
                mode=proposal.mode,
                extent=proposal.extent,
                score=float(np.clip(score, s.floor, 1.0)),
            )
        )


def _length(px: int, scale: float) -> int:
    """A pixel length at the reference resolution, in the image's pixels (at least 1)."""
    return max(1, round(px * math.sqrt(scale)))
