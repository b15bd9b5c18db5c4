"""The grounding backend interface and its registry.

A backend finds every active proposal's phrase in one RGB frame and returns one ``Detection`` per
instance (box, full-image mask, score), each carrying its proposal's category and action. Backends
are registered by name with the model of their options in ``shared.backends`` (kind "grounding")
and picked in configuration (``GroundingConfig.backend``, ``GroundingConfig.backend_options``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

from pydantic import BaseModel

from navpatch.shared.backends import register_backend
from navpatch.shared.messages import Detection, Proposal, RgbImage

from .gdino_sam2_config import GdinoSam2Options

KIND = "grounding"


class GroundingBackend(ABC):
    """Open-vocabulary detection plus segmentation for a set of phrases."""

    name: str = "abstract"

    @abstractmethod
    def detect(self, image: RgbImage, proposals: Sequence[Proposal]) -> list[Detection]:
        """Detections of ``proposals``' phrases in ``image``; masks are image-sized."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release models or files the backend holds."""


def register_grounding_backend(name: str, options: type[BaseModel] | None = None):
    """Class decorator: make a backend constructible by name from configuration, its
    ``backend_options`` validated by ``options`` (``shared.backends.register_backend``)."""
    return register_backend(KIND, name, options)


# the built-in backends: gdino_sam2's options known without importing torch's side of it
register_backend(
    KIND, "gdino_sam2", GdinoSam2Options, "navpatch.services.grounding.gdino_sam2:GdinoSam2Backend"
)
