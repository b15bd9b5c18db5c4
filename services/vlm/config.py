"""Configuration of the VLM stage."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class VlmConfig(BaseModel):
    """Periodic scene understanding (SPEC row "vlm")."""

    model_config = ConfigDict(extra="forbid")

    backend: str = Field("scripted", description="registered backend name")
    backend_options: dict[str, Any] = Field(
        default_factory=dict, description="keyword arguments for the backend's constructor"
    )
    period_s: float = Field(5.0, gt=0, description="SPEC: one VLM request every 5 s (0.2 Hz)")
    confidence_threshold: float = Field(
        0.65, ge=0, le=1, description="SPEC: proposals below 0.65 confidence are rejected"
    )
    proposal_max_age_s: float = Field(
        30.0,
        gt=0,
        description="ours: a proposal set older than this (no newer answer) is no longer active",
    )
    max_proposals: int = Field(16, ge=1, description="ours: cap on proposals kept per answer")
