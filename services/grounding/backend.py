"""The grounding backend interface and its registry.

A backend finds every active proposal's phrase in one RGB frame and returns one ``Detection`` per
instance (box, full-image mask, score), each carrying its proposal's category and action. Backends
are registered by name and picked in configuration (``GroundingConfig.backend``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence

from navpatch.shared.messages import Detection, Proposal, RgbImage


class GroundingBackend(ABC):
    """Open-vocabulary detection plus segmentation for a set of phrases."""

    name: str = "abstract"

    @abstractmethod
    def detect(self, image: RgbImage, proposals: Sequence[Proposal]) -> list[Detection]:
        """Detections of ``proposals``' phrases in ``image``; masks are image-sized."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release models or files the backend holds."""


GROUNDING_BACKENDS: dict[str, Callable[..., GroundingBackend]] = {}


def register_grounding_backend(name: str):
    """Class decorator: make a backend constructible by name from configuration."""

    def deco(cls):
        GROUNDING_BACKENDS[name] = cls
        cls.name = name
        return cls

    return deco
