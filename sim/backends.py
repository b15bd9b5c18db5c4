"""Simulated perception: a VLM and a grounding backend that err the way the paper's models do.

Both read the simulator's ground truth of a frame (``navpatch.sim.truth``) instead of pixels and
draw their errors from ``error_models.yaml`` with a seeded generator each:

- ``sim`` VLM: one proposal per visible category (at least ``min_visible_px``, or a thin object
  at least ``min_visible_length_px`` long), carrying the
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

Both are registered under ``sim`` when this module is imported (the trial runner imports it); the
grounding backend lives in ``navpatch.sim.grounding_backend``, imported at the end of this one.
With ``truth="zenoh"`` (services as separate processes) a backend opens its own
``ZenohTruthSource`` (``navpatch.sim.truth_link``, options in ``link``) and closes it in
``close()``; the VLM's answer records then reach the grounding's state over that link.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from navpatch.services.vlm.backend import VlmAnswer, VlmBackend, register_vlm_backend
from navpatch.shared.messages import Proposal, RgbImage
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel

from .error_formulas import draw_latency
from .error_models import ErrorModels, backend_rng, load_error_models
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


def _long_side(mask: np.ndarray) -> int:
    """Pixels along the longer side of the mask's bounding box (0 for an empty mask)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not rows.size:
        return 0
    return int(max(rows[-1] - rows[0], cols[-1] - cols[0]) + 1)


def resolve_params(params: ErrorModels | str | Path | Mapping[str, Any] | None) -> ErrorModels:
    """The error models: given, read from a path, or the default file with dotted overrides."""
    if isinstance(params, ErrorModels):
        return params
    if isinstance(params, str | Path):
        return load_error_models(params)
    return load_error_models(overrides=params)


class SimBackendOptions(BaseModel):
    """``backend_options`` of ``backend: sim`` (VLM and grounding alike; give both the same)."""

    model_config = ConfigDict(extra="forbid")

    truth: str = Field(
        description='the registered truth source\'s name, or "zenoh": read the truth link'
    )
    params: str | dict[str, Any] | None = Field(
        None,
        description="the error models: a YAML path, or dotted overrides of error_models.yaml "
        "(null: the file as it is)",
    )
    seed: int = Field(0, description="the trial seed (each backend draws its own stream)")
    link: dict[str, Any] | None = Field(
        None, description='with truth "zenoh": keyword options of ZenohTruthSource'
    )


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


@register_vlm_backend("sim", SimBackendOptions)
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
        scale = self.params.pixel_scale(*frame.shape)
        min_px, min_len = p.min_visible_px * scale, p.min_visible_length_px * math.sqrt(scale)
        seen: dict[str, ObjectTruth] = {}  # per category, its largest visible instance
        for obj in sorted(frame.objects, key=lambda o: (-counts[o.index], o.index)):
            if obj.action is None or not counts[obj.index]:
                continue
            if counts[obj.index] >= min_px or _long_side(frame.mask(obj.index)) >= min_len:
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


# the grounding half registers itself on import; importing this module gives both backends
from . import grounding_backend  # noqa: E402, F401
from .grounding_backend import SimGroundingBackend  # noqa: E402, F401
