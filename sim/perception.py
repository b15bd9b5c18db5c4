"""Simulated perception: a VLM and a grounding backend that err the way the paper's models do.

Both read the simulator's ground truth of a frame (``navpatch.sim.truth``) instead of pixels and
draw their errors from ``error_models.yaml`` with a seeded generator each:

- ``sim`` VLM: one proposal per visible category (at least ``min_visible_px``), carrying the
  object's phrase and action; a category may be missed, its action may be wrong (to one of the
  other two), an EXTEND's mode or extent may be off, the confidence is jittered so that some
  answers fall under SPEC's 0.65 threshold; the latency is lognormal around 1.8 s. The camera yaw
  of the answered frame goes into the shared ``PerceptionState``.
- ``sim`` grounding: for every proposal, every visible instance of its category is found with a
  probability logistic in its pixel area (misses persist over time); false detections per
  proposal come from a base rate, the staleness of the phrase (camera yaw now versus at the VLM
  answer) and the distance of its targets, and land on other objects or on background regions;
  SAM-like masks bleed into adjacent pixels at similar or farther depth and are cut at the image
  border. The latency (around 131 ms) is reported in ``last_latency_s`` and in the shared state.

Both are registered under ``sim`` when this module is imported (the trial runner imports it).
With ``truth="zenoh"`` (services as separate processes) a backend opens its own
``ZenohTruthSource`` (``navpatch.sim.truth_link``, options in ``link``) and closes it in
``close()``; the VLM's answer records then reach the grounding's state over that link.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from navpatch.services.grounding.backend import GroundingBackend, register_grounding_backend
from navpatch.services.vlm.backend import VlmAnswer, VlmBackend, register_vlm_backend
from navpatch.shared.messages import Detection, Mask, Proposal, RgbImage
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel

from .error_models import (
    ErrorModels,
    backend_rng,
    bleed_mask,
    draw_latency,
    ellipse_mask,
    false_positive_rates,
    load_error_models,
    recall_probability,
)
from .truth import (
    AnswerRecord,
    FrameTruth,
    ObjectTruth,
    PerceptionState,
    TruthSource,
    resolve_truth,
    shared_state,
)

EXTENT_ORDER = (ExtentLevel.SMALL, ExtentLevel.MEDIUM, ExtentLevel.LARGE)
ZENOH_TRUTH = "zenoh"
"""The ``truth`` option that makes a backend read the truth link instead of a registered source."""


def _key(category: str) -> str:
    return category.strip().lower()


def resolve_params(params: ErrorModels | str | Path | Mapping[str, Any] | None) -> ErrorModels:
    """The error models: given, read from a path, or the default file with dotted overrides."""
    if isinstance(params, ErrorModels):
        return params
    if isinstance(params, str | Path):
        return load_error_models(params)
    return load_error_models(overrides=params)


class _SimBackend:
    """What both simulated backends hold: truth source, parameters, generator, shared state."""

    _link = None  # the ZenohTruthSource this backend opened, closed in close()

    def _setup(self, truth, params, seed: int, state, stream: str, role: str, link=None):
        """``stream``: the ``seeds`` field naming this backend's random stream; ``role`` and
        ``link`` (keyword options of ``ZenohTruthSource``) are used when ``truth`` is "zenoh"."""
        if truth == ZENOH_TRUTH:
            from .truth_link import ZenohTruthSource

            truth = self._link = ZenohTruthSource(role, **dict(link or {}))
            state = state if state is not None else self._link.state
        self.truth: TruthSource = resolve_truth(truth)
        self.params = resolve_params(params)
        self.seed = int(seed)
        self.rng = backend_rng(self.seed, getattr(self.params.seeds, stream))
        self.state = state if state is not None else shared_state(self.truth)

    def _frame(self, image: RgbImage) -> FrameTruth:
        """The truth of ``image``, checked to be that frame's (size and stamp)."""
        frame = self.truth.truth(image.seq)
        if frame.shape != image.image.shape[:2] or abs(frame.stamp - image.stamp) > 1e-6:
            raise ValueError(
                f"truth of seq {image.seq} ({frame.shape} at {frame.stamp} s) is not the frame "
                f"of the image ({image.image.shape[:2]} at {image.stamp} s)"
            )
        return frame

    def close(self) -> None:
        """Close the truth link this backend opened (nothing to do for a registered source)."""
        if self._link is not None:
            self._link.close()
            self._link = None


@register_vlm_backend("sim")
class SimVlmBackend(_SimBackend, VlmBackend):
    """The simulated VLM: ``truth`` a ``TruthSource``, a registered name or "zenoh" (with
    ``link`` options), ``params`` the error models (object, path, or dotted overrides of the
    default file), ``seed`` the trial seed."""

    def __init__(
        self,
        truth,
        params=None,
        seed: int = 0,
        state: PerceptionState | None = None,
        link: Mapping[str, Any] | None = None,
    ):
        self._setup(truth, params, seed, state, "vlm_stream", "vlm", link)

    def propose(self, image: RgbImage) -> VlmAnswer:
        """One proposal per visible actionable category of ``image``'s truth, with errors."""
        frame = self._frame(image)
        p = self.params.vlm
        counts = frame.pixel_counts()
        min_px = p.min_visible_px * self.params.pixel_scale(*frame.shape)
        seen: dict[str, ObjectTruth] = {}  # per category, its largest visible instance
        for obj in sorted(frame.objects, key=lambda o: (-counts[o.index], o.index)):
            if obj.action is not None and counts[obj.index] >= min_px:
                seen.setdefault(_key(obj.category), obj)
        proposals = []
        for category in sorted(seen):
            if self.rng.random() < p.miss_probability:
                self.state.counters["vlm_missed"] += 1
                continue
            proposals.append(self._proposal(seen[category]))
        latency = draw_latency(self.rng, p.latency)
        self.state.counters["vlm_answers"] += 1
        self.state.record_answer(
            AnswerRecord(
                seq=image.seq,
                stamp=image.stamp,
                valid_from=image.stamp + latency,
                camera_yaw_rad=frame.camera_yaw_rad,
                categories=frozenset(_key(q.category) for q in proposals),
            )
        )
        return VlmAnswer(proposals=proposals, latency_s=latency)

    def _proposal(self, obj: ObjectTruth) -> Proposal:
        p, rng = self.params.vlm, self.rng
        action, mode, extent = obj.action, obj.mode, obj.extent
        wrong = rng.random() < p.wrong_action_probability
        if wrong:
            choices = p.wrong_action_to[action]
            weights = np.array(list(choices.values()), dtype=float)
            action = list(choices)[rng.choice(len(choices), p=weights / weights.sum())]
            self.state.counters["vlm_wrong_action"] += 1
            if action is Action.EXTEND:
                mode, extent = p.wrong_extend_mode, p.wrong_extend_extent
        elif action is Action.EXTEND:
            if rng.random() < p.extend_mode_error_probability:
                others = [m for m in ExtendMode if m is not mode]
                mode = others[rng.integers(len(others))]
                self.state.counters["vlm_wrong_mode"] += 1
            if rng.random() < p.extend_extent_error_probability:
                i = EXTENT_ORDER.index(extent)
                near = [EXTENT_ORDER[j] for j in (i - 1, i + 1) if 0 <= j < len(EXTENT_ORDER)]
                extent = near[rng.integers(len(near))]
                self.state.counters["vlm_wrong_extent"] += 1
        c = p.confidence
        conf = c.base + (c.wrong_action_shift if wrong else 0.0) + c.sigma * rng.standard_normal()
        return Proposal(
            category=obj.category,
            phrase=obj.phrase,
            action=action,
            confidence=float(np.clip(conf, 0.0, 1.0)),
            mode=mode,
            extent=extent,
        )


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
