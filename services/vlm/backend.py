"""The VLM backend interface and its registry.

A backend answers one question: given the full RGB scene, which object categories need a map
correction, and how. It returns raw ``Proposal`` objects; the threshold, one-per-category rule and
safety policy are applied by ``VlmCore`` so every backend is held to the same rules. Backends are
registered by name with the model of their options in ``shared.backends`` (kind "vlm") and
picked in configuration (``VlmConfig.backend``, ``VlmConfig.backend_options``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from pydantic import BaseModel

from navpatch.shared.backends import register_backend
from navpatch.shared.messages import Proposal, RgbImage

from .openai_options import OpenAiVlmOptions

KIND = "vlm"


@dataclass(frozen=True)
class VlmAnswer:
    """One backend answer: proposals and the answer's latency in sensor-time seconds."""

    proposals: list[Proposal]
    latency_s: float


class VlmBackend(ABC):
    """Turns a full RGB frame into category-level correction proposals."""

    name: str = "abstract"
    deadline_s: float | None = None
    """Wall seconds within which ``propose`` returns; past it (plus the configured grace) the
    node gives the call up and discards its late answer. None: no deadline (simulated clocks)."""

    @property
    def answer_source(self) -> str:
        """What the node writes in ``ProposalSet.source``: the backend and, where it has them,
        the model and prompt version that produced the answer."""
        return self.name

    def stats(self) -> dict[str, int]:
        """The backend's own counters (retries, fallbacks) for the node's heartbeat."""
        return {}

    @abstractmethod
    def propose(self, image: RgbImage) -> VlmAnswer:
        """Answer for ``image``; raise ``VlmBackendError`` for an answer that must be dropped."""

    def close(self) -> None:  # noqa: B027 - optional hook, most backends hold nothing
        """Release what the backend holds (connections, files)."""


class VlmBackendError(RuntimeError):
    """A failed or invalid answer; ``reason`` is the counter tag."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def register_vlm_backend(name: str, options: type[BaseModel] | None = None):
    """Class decorator: make a backend constructible by name from configuration, its
    ``backend_options`` validated by ``options`` (``shared.backends.register_backend``)."""
    return register_backend(KIND, name, options)


# the built-in backends: options known without importing the implementation (openai's client)
register_backend(
    KIND, "openai", OpenAiVlmOptions, "navpatch.services.vlm.openai_backend:OpenAiVlmBackend"
)
