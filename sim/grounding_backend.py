"""The simulated grounding backend (GroundingDINO + SAM 2.1 as the paper's errors describe them).

See ``navpatch.sim.backends`` for what it models; it shares that module's backend base (truth
source, parameters, seeded generator, shared state). Registered as ``sim`` on import.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from navpatch.services.grounding.backend import GroundingBackend, register_grounding_backend
from navpatch.shared.messages import Detection, Proposal, RgbImage

from .backends import SimBackendOptions, _key, _SimBackend
from .error_formulas import (
    bleed_mask,
    confusable_pairs,
    confusion_rate,
    draw_latency,
    ellipse_mask,
    false_positive_rates,
    recall_probability,
)
from .error_models import backend_rng
from .truth import FrameTruth, ObjectTruth, PerceptionState


@register_grounding_backend("sim", SimBackendOptions)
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
        self._pairs: set[tuple[str, int]] | None = None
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
        """Poisson count of false boxes on background by cause (base, staleness, each target's
        distance), then the phrase's confusions with other annotated objects."""
        fp = self.params.grounding.false_positives
        base, stale_rate, per_target = false_positive_rates(
            fp, stale, [t.distance_m for t in targets]
        )
        causes: list[ObjectTruth | str] = ["base", "stale", *targets]
        rates = np.array([base, stale_rate, *per_target])
        total = float(rates.sum())
        own = np.isin(frame.instance, [t.instance_id for t in targets])
        n = min(int(self.rng.poisson(total)), fp.max_per_frame) if total > 0 else 0
        for _ in range(n):
            cause = causes[int(self.rng.choice(len(causes), p=rates / total))]
            label = cause if isinstance(cause, str) else "distance"
            self.state.counters[f"false_{label}"] += 1
            if isinstance(cause, str):
                mask = self._blob(frame, scale)
            else:
                mask = self._near_blob(frame, cause, counts, scale)
                if mask is None:
                    self.state.counters["false_distance_no_background"] += 1
                    continue
            self.state.counters["false_on_background"] += 1
            self._emit(found, mask & ~own, proposal, False, scale)
        self._confusions(found, frame, proposal, targets, counts, scale)

    def _confusions(self, found, frame, proposal, targets, counts, scale) -> None:
        """False boxes on other annotated objects, only for the (phrase, object) pairs drawn
        confusable in this trial, at a rate that falls as the phrase's own target grows."""
        g = self.params.grounding
        if g.confusion.pair_probability <= 0 or g.confusion.max_per_frame <= 0:
            return
        key, min_px = _key(proposal.category), g.min_mask_px * scale
        own_area = max((counts[t.index] for t in targets), default=0)
        rate = confusion_rate(g.confusion, own_area, g.recall, scale)
        for obj in frame.objects:
            if _key(obj.category) == key or counts[obj.index] < min_px:
                continue
            if (key, obj.index) not in self._confusable(frame):
                continue
            if self.rng.random() < rate:
                self.state.counters["false_confusion"] += 1
                self._emit(found, self._segment(frame, obj, scale), proposal, False, scale)

    def _confusable(self, frame: FrameTruth) -> set[tuple[str, int]]:
        """This trial's confusable (category, object) pairs, drawn once from their own stream
        (so they do not depend on the order frames and proposals arrive in)."""
        if self._pairs is None:
            categories = sorted({_key(o.category) for o in frame.objects})
            rng = backend_rng(self.seed, f"{self.params.seeds.grounding_stream}-confusion")
            p = self.params.grounding.confusion.pair_probability
            self._pairs = confusable_pairs(rng, categories, len(frame.objects), p)
        return self._pairs

    def _blob(self, frame: FrameTruth, scale: float) -> np.ndarray:
        """A base or stale false region: an ellipse anywhere in the image (unrelated regions)."""
        fp, rng = self.params.grounding.false_positives, self.rng
        h, w = frame.shape
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        floor_px = fp.blob_min_px * scale
        area = math.exp(rng.uniform(math.log(floor_px), math.log(fp.blob_max_px * scale)))
        aspect = math.exp(rng.uniform(-1.0, 1.0) * math.log(fp.blob_aspect_max))
        return ellipse_mask((h, w), (cx, cy), area, aspect)

    def _near_blob(self, frame, near: ObjectTruth, counts, scale: float) -> np.ndarray | None:
        """A distance-caused false region beside its small target: centred 1.5-4 target sizes
        away within ``near_lateral_max_deg`` of the image horizontal, on background no nearer
        than the target (so its support lies beside or beyond the target, mostly outside the
        corridor the robot drives); None when no such background is in view."""
        fp, rng = self.params.grounding.false_positives, self.rng
        h, w = frame.shape
        ys, xs = np.nonzero(frame.mask(near.index))
        size = math.sqrt(counts[near.index])
        offset = size * rng.uniform(fp.near_offset_min, fp.near_offset_max)
        tilt = math.radians(fp.near_lateral_max_deg) * rng.uniform(-1.0, 1.0)
        side = 1.0 if rng.random() < 0.5 else -1.0
        cx = xs.mean() + side * offset * math.cos(tilt)
        cy = ys.mean() - offset * abs(math.sin(tilt))  # up in the image: beyond, never nearer
        area = max(
            fp.blob_min_px * scale,
            counts[near.index] * rng.uniform(fp.near_area_min, fp.near_area_max),
        )
        aspect = math.exp(rng.uniform(-1.0, 1.0) * math.log(fp.blob_aspect_max))
        mask = ellipse_mask((h, w), (cx, cy), area, aspect) & (frame.instance == 0)
        if frame.depth_m is not None:
            depth = frame.depth_m
            own = depth[frame.mask(near.index) & (depth > 0)]
            if own.size:
                mask &= (depth <= 0) | (depth >= float(np.median(own)) - fp.near_depth_tolerance_m)
        return mask if mask.any() else None

    def _emit(self, found, mask: np.ndarray, proposal: Proposal, true: bool, scale: float) -> None:
        """Append a detection for ``mask`` (box = its bounding box) unless SAM would drop it."""
        g = self.params.grounding
        if mask.sum() < g.min_mask_px * scale:
            self.state.counters["grounding_dropped_small"] += 1
            return
        s = g.score
        score = (s.true_mean if true else s.false_mean) + s.sigma * self.rng.standard_normal()
        found.append(Detection.of(proposal, mask, float(np.clip(score, s.floor, 1.0))))


def _length(px: int, scale: float) -> int:
    """A pixel length at the reference resolution, in the image's pixels (at least 1)."""
    return max(1, round(px * math.sqrt(scale)))
