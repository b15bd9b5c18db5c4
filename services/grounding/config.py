"""Configuration of the grounding stage."""

from __future__ import annotations

from typing import Any

from pydantic import ConfigDict, Field

from navpatch.shared.backends import BackendSection

from . import backend as _backend  # declares the built-in backends before options are checked


class GroundingConfig(BackendSection):
    """Open-vocabulary localisation of the active proposals (SPEC row "grounding")."""

    model_config = ConfigDict(extra="forbid")
    backend_kind = _backend.KIND

    backend: str = Field("scripted", description="registered backend name")
    backend_options: dict[str, Any] = Field(
        default_factory=dict,
        validate_default=True,
        description="the backend's options, checked by its model when the configuration loads "
        "(then held with every default filled in)",
    )
    proposal_max_age_s: float = Field(
        30.0, gt=0, description="ours: ignore a proposal set older than this (sensor time)"
    )
    max_detections: int = Field(64, ge=1, description="ours: cap on detections per frame")
    worker_timeout_s: float = Field(
        2.5,
        gt=0,
        description="s of wall clock; with several workers, a peer whose liveliness token is "
        "gone, or whose heartbeat is older than this, is skipped in the round robin (ours: "
        "2.5 heartbeat periods)",
    )
    remove_phrase_strict: bool = Field(
        True,
        description="ours: refuse a REMOVE proposal whose phrase holds more than its category and "
        "descriptive words (shared.remove_phrase), whoever published it; the VLM's policy "
        "applies the same rule first",
    )
    remove_extra_words: list[str] = Field(
        default_factory=list, description="ours: descriptive words a REMOVE phrase may also use"
    )
