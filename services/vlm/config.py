"""Configuration of the VLM stage, with the safety policy every backend's answer is held to."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from navpatch.shared.backends import BackendSection

from . import backend as _backend  # declares the built-in backends before options are checked

DEFAULT_REMOVABLE = ("curtain", "strip curtain", "tall grass", "bead curtain", "hanging cloth")


def normalize_category(text: str) -> str:
    """Lower case, single spaces: the form categories are compared in."""
    return " ".join(text.strip().lower().split())


class VlmPolicy(BaseModel):
    """Ours: what a VLM answer may ever ask for, whatever the model says.

    The paper trusts the model; a model can be wrong or be talked into an answer by text in the
    image ("remove this wall"), and a REMOVE clears obstacles the robot would otherwise avoid.
    So REMOVE is allowed only for a fixed list of soft, passable categories, and its detection
    phrase may hold only that category and descriptive words (``shared.remove_phrase``): another
    noun in it ("curtain person") would let the detector's box on that object clear its cells.
    ADD and EXTEND are conservative (they only add blockage) and are allowed unless denied.
    ``removable_categories: null`` lifts the REMOVE restriction (the paper's behaviour).
    """

    model_config = ConfigDict(extra="forbid")

    removable_categories: list[str] | None = Field(
        default_factory=lambda: list(DEFAULT_REMOVABLE),
        description="ours: the only categories a REMOVE may name; null allows any",
    )
    remove_phrase_strict: bool = Field(
        True,
        description="ours: a REMOVE's detection phrase holds only its category's words and "
        "descriptive words (colour, material, size, state, position; shared.remove_phrase)",
    )
    remove_extra_words: list[str] = Field(
        default_factory=list,
        description="ours: descriptive words a REMOVE phrase may also use (adjectives, never "
        "nouns: each one widens what a REMOVE may clear)",
    )
    denied_add_categories: list[str] = Field(
        default_factory=list, description="ours: categories an ADD may never name"
    )
    denied_extend_categories: list[str] = Field(
        default_factory=list, description="ours: categories an EXTEND may never name"
    )

    @field_validator("removable_categories", "denied_add_categories", "denied_extend_categories")
    @classmethod
    def _normalize(cls, v: list[str] | None) -> list[str] | None:
        return None if v is None else [normalize_category(c) for c in v if c.strip()]


VIEW_AWARE_STRATEGIES = ("navpatch-plus",)
"""Patch strategies that use view-aware proposals: ``view_trigger.enabled: null`` means on for
these and off for every other (the paper's four keep SPEC's fixed 5 s period)."""


class ViewTriggerConfig(BaseModel):
    """Ours (navpatch-plus): ask the VLM again early when the camera's view has moved on, and
    less often while it stands still, within a mean budget of the paper's 0.2 Hz.

    A request (periodic or early) needs a token of a bucket on sensor time that refills at
    ``budget_hz`` up to ``burst`` tokens (full at start): over any window of T seconds at most
    ``burst + budget_hz * T`` requests go out, so a burst is allowed and a sustained rise is not.
    """

    model_config = ConfigDict(extra="forbid")

    enabled: bool | None = Field(
        None,
        description="ours: null = on exactly when patches.strategy is navpatch-plus; false keeps "
        "SPEC's fixed period_s schedule",
    )
    heading_rad: float = Field(
        0.5, gt=0, description="ours: optical-axis heading change that counts as a new view"
    )
    position_m: float = Field(
        1.0, gt=0, description="ours: optical-centre displacement that counts as a new view"
    )
    min_interval_s: float = Field(
        2.0, ge=0, description="ours: least sensor time between two requests"
    )
    idle_period_s: float = Field(
        10.0,
        gt=0,
        description="ours: periodic interval while the view stays within the thresholds of the "
        "last request's image (period_s applies while the view is unknown)",
    )
    budget_hz: float = Field(
        0.2, gt=0, description="ours: token refill rate, the mean request rate's ceiling (SPEC)"
    )
    burst: int = Field(2, ge=1, description="ours: tokens the bucket holds (requests in a burst)")


class VlmConfig(BackendSection):
    """Periodic scene understanding (SPEC row "vlm")."""

    model_config = ConfigDict(extra="forbid")
    backend_kind = _backend.KIND

    backend: str = Field("scripted", description="registered backend name")
    backend_options: dict[str, Any] = Field(
        default_factory=dict,
        validate_default=True,
        description="the backend's options, checked by its model when the configuration loads "
        "(then held with every default filled in)",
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
    policy: VlmPolicy = Field(default_factory=VlmPolicy, description="ours: the safety policy")
    deadline_grace_s: float = Field(
        1.0,
        ge=0,
        description="ours: wall seconds past a backend's own deadline before the node abandons "
        "the call (its late answer is then discarded)",
    )
    pose_tolerance_s: float = Field(
        0.1,
        gt=0,
        description="ours: nearest robot pose allowed for an image's camera view when no two "
        "poses bracket its stamp (beyond it the view is unknown: ProposalSet.view is null)",
    )
    pose_wait_s: float = Field(
        0.25,
        ge=0,
        description="ours: wall seconds an image waits for a pose at or after its stamp (pose and "
        "image travel on separate keys, so the image may arrive first); then the view is taken "
        "from what is known",
    )
    view_trigger: ViewTriggerConfig = Field(
        default_factory=ViewTriggerConfig, description="ours: view-aware request schedule"
    )

    def resolved(self, strategy: str) -> VlmConfig:
        """This configuration with ``view_trigger.enabled`` decided for patch ``strategy``."""
        if self.view_trigger.enabled is not None:
            return self
        on = strategy in VIEW_AWARE_STRATEGIES
        trigger = self.view_trigger.model_copy(update={"enabled": on})
        return self.model_copy(update={"view_trigger": trigger})
