"""Configuration of the grounding stage."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from navpatch.shared.backends import ensure_backend_registered, validate_backend_options

from . import backend as _backend  # declares the built-in backends before options are checked


class GroundingConfig(BaseModel):
    """Open-vocabulary localisation of the active proposals (SPEC row "grounding")."""

    model_config = ConfigDict(extra="forbid")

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

    @field_validator("backend")
    @classmethod
    def _known_backend(cls, value: str) -> str:
        ensure_backend_registered(_backend.KIND, value)
        return value

    @field_validator("backend_options")
    @classmethod
    def _check_options(cls, value: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        if "backend" not in info.data:  # the name failed already
            return value
        return dict(validate_backend_options(_backend.KIND, info.data["backend"], value))
