"""Ground truth of one camera frame, as the simulator knows it, for the simulated perception.

The simulated VLM and grounding backends (``navpatch.sim.backends``) do not look at pixels:
they read what the ray caster hit. For each RGB frame the simulator provides a ``FrameTruth``:
the instance image (0 background, ``k`` = object index + 1), the aligned depth image (used to let
a mask bleed realistically into background at similar or farther depth), the camera yaw (to
measure how stale a VLM phrase is), and per object its category, phrase, correction action and
distance from the camera. The backends find a frame's truth by ``image.seq`` through a
``TruthSource``; ``TruthStore`` is a ready one the simulator fills frame by frame.

Backends built from configuration cannot receive Python objects, so a trial runner registers its
source by name (``register_truth``) and both backends get that name. Both then share one
``PerceptionState`` (``shared_state``): the VLM writes the camera yaw of each answer into it, the
grounding backend reads it back to compute the staleness of the active phrases.
"""

from __future__ import annotations

import bisect
import math
import weakref
from collections import Counter, OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel


@dataclass(frozen=True)
class ObjectTruth:
    """One layout object: what it is, what the map should do about it, how far it is.

    ``action`` None marks a distractor (a plain chair, a wall segment given an id): the VLM never
    proposes it, but the detector may fire on it when it confuses phrases.
    """

    index: int
    category: str
    phrase: str
    action: Action | None
    mode: ExtendMode | None = None
    extent: ExtentLevel | None = None
    distance_m: float = math.inf

    def __post_init__(self):
        if self.index < 0:
            raise ValueError("object index must be >= 0")
        for name, enum in (("action", Action), ("mode", ExtendMode), ("extent", ExtentLevel)):
            value = getattr(self, name)
            if value is not None:  # accept the enums' string values from a layout file
                object.__setattr__(self, name, enum(value))
        if self.action is Action.EXTEND and (self.mode is None or self.extent is None):
            raise ValueError(f"EXTEND object {self.index} needs a mode and an extent")

    @property
    def instance_id(self) -> int:
        """The object's value in the instance image."""
        return self.index + 1


@dataclass(frozen=True)
class FrameTruth:
    """What the camera saw in frame ``seq``: instance ids per pixel, depth, yaw, objects."""

    seq: int
    stamp: float
    instance: np.ndarray
    objects: tuple[ObjectTruth, ...]
    camera_yaw_rad: float
    depth_m: np.ndarray | None = None

    def __post_init__(self):
        inst = np.asarray(self.instance)
        if inst.ndim != 2 or inst.dtype.kind not in "iu":
            raise ValueError(f"instance image must be a 2-D integer array, got {inst.shape}")
        object.__setattr__(self, "instance", inst.astype(np.int32, copy=False))
        object.__setattr__(self, "objects", tuple(self.objects))
        if self.depth_m is not None:
            depth = np.asarray(self.depth_m, dtype=np.float32)
            if depth.shape != inst.shape:
                raise ValueError(f"depth {depth.shape} does not match instance {inst.shape}")
            object.__setattr__(self, "depth_m", depth)
        ids = [o.instance_id for o in self.objects]
        if len(ids) != len(set(ids)):
            raise ValueError("object indices must be unique")
        flat = self.instance.reshape(-1)
        negative = flat[flat < 0]
        present = np.flatnonzero(np.bincount(flat[flat >= 0])) if flat.size else []
        unknown = {*np.unique(negative).tolist(), *present.tolist()} - {0, *ids}
        if unknown:
            raise ValueError(f"instance ids {sorted(unknown)} have no object")

    @property
    def shape(self) -> tuple[int, int]:
        return self.instance.shape

    def pixel_counts(self) -> dict[int, int]:
        """Visible pixels per object index (objects out of view count 0)."""
        top = max((o.instance_id for o in self.objects), default=0)
        counts = np.bincount(self.instance.ravel().clip(min=0), minlength=top + 1)
        return {o.index: int(counts[o.instance_id]) for o in self.objects}

    def mask(self, index: int) -> np.ndarray:
        """Boolean mask of the pixels where object ``index`` is the first ray hit."""
        return self.instance == index + 1


@runtime_checkable
class TruthSource(Protocol):
    """Where a backend finds the truth of the frame with sequence number ``seq``."""

    def truth(self, seq: int) -> FrameTruth: ...


class TruthStore:
    """A bounded in-memory ``TruthSource``: the simulator ``put``s each frame before publishing
    its RGB image; only the newest ``capacity`` frames are kept (a trial never looks back far)."""

    def __init__(self, capacity: int = 256):
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        self.capacity = capacity
        self._frames: OrderedDict[int, FrameTruth] = OrderedDict()

    def put(self, frame: FrameTruth) -> None:
        self._frames[frame.seq] = frame
        self._frames.move_to_end(frame.seq)
        while len(self._frames) > self.capacity:
            self._frames.popitem(last=False)

    def truth(self, seq: int) -> FrameTruth:
        try:
            return self._frames[seq]
        except KeyError:
            held = f"{min(self._frames)}..{max(self._frames)}" if self._frames else "none"
            raise KeyError(f"no truth for frame seq {seq} (held: {held})") from None


@dataclass(frozen=True)
class AnswerRecord:
    """One simulated VLM answer: the frame it looked at and when its proposals take effect."""

    seq: int
    stamp: float
    valid_from: float
    camera_yaw_rad: float
    categories: frozenset[str]


@dataclass
class PerceptionState:
    """What the two simulated backends of one trial share, plus counters of every error drawn.

    ``answers`` holds the newest VLM answers by ``valid_from`` (the VLM core's rule: an answer
    is in force from its image stamp plus its latency); ``grounding_latency_s`` maps a frame seq
    to the drawn grounding latency so the trial runner can report the runtime medians.
    """

    max_answers: int = 16
    answers: list[AnswerRecord] = field(default_factory=list)
    grounding_latency_s: dict[int, float] = field(default_factory=dict)
    counters: Counter[str] = field(default_factory=Counter)

    def record_answer(self, record: AnswerRecord) -> None:
        keys = [a.valid_from for a in self.answers]
        self.answers.insert(bisect.bisect_right(keys, record.valid_from), record)
        del self.answers[: max(0, len(self.answers) - self.max_answers)]

    def answer_for(self, stamp: float, categories: Sequence[str]) -> AnswerRecord | None:
        """The answer whose proposals are active at ``stamp``: the newest one in force that
        named every category in ``categories`` (the VLM core only ever drops categories)."""
        wanted = {c.strip().lower() for c in categories}
        for record in reversed(self.answers):
            if record.valid_from <= stamp + 1e-9 and wanted <= record.categories:
                return record
        return None

    def staleness_rad(self, stamp: float, categories: Sequence[str], yaw_now: float) -> float:
        """|camera yaw now - camera yaw of the active answer|, wrapped to [0, pi]; 0 (counted
        as ``staleness_unknown``) when no recorded answer explains the active proposals."""
        record = self.answer_for(stamp, categories)
        if record is None:
            self.counters["staleness_unknown"] += 1
            return 0.0
        return abs(math.remainder(yaw_now - record.camera_yaw_rad, math.tau))


_SOURCES: dict[str, TruthSource] = {}
_STATES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def register_truth(name: str, source: TruthSource) -> None:
    """Make ``source`` findable by ``name`` (backend option ``truth: name``)."""
    if not isinstance(source, TruthSource):
        raise TypeError("a truth source needs a truth(seq) method")
    _SOURCES[name] = source


def unregister_truth(name: str) -> None:
    """Forget the source of ``name`` (end of a trial); unknown names are ignored."""
    _SOURCES.pop(name, None)


def resolve_truth(truth: TruthSource | str) -> TruthSource:
    """The source itself, or the one registered under the name ``truth``."""
    if isinstance(truth, str):
        if truth not in _SOURCES:
            raise KeyError(f"no truth source registered as {truth!r}; known: {sorted(_SOURCES)}")
        return _SOURCES[truth]
    if not isinstance(truth, TruthSource):
        raise TypeError("truth must be a TruthSource or the name of a registered one")
    return truth


def shared_state(source: TruthSource) -> PerceptionState:
    """The one ``PerceptionState`` of ``source``: backends built on the same source share it."""
    try:
        state = _STATES.get(source)
        if state is None:
            state = _STATES[source] = PerceptionState()
    except TypeError:
        raise TypeError(
            f"{type(source).__name__} cannot be weakly referenced; pass state= to both backends"
        ) from None
    return state
