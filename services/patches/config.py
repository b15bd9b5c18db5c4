"""Configuration of the patch stage: association, evidence, hold/replace and lifetime numbers.

Every number of SPEC.md's association, evidence, cell support, hold/replace and lifetime rows is a
named field here, with its unit in the name and its source (the paper, or "ours" where SPEC.md
decides what the paper leaves open) in its description. The strategy name picks one of the four
patch-update strategies of the paper's ablation.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

STRATEGY_NAMES = ("frame-wise", "quality-only", "temporal-only", "navpatch")
"""The four patch-update strategies of the paper's ablation, by their configuration names."""

TOLERANCE = 1e-9
"""Slack of every threshold comparison, so that a value that lands exactly on a threshold on the
0.05 m lattice (0.20 m = 4 cells, 0.15 m = 3 cells) is not lost to floating-point rounding."""


class PatchConfig(BaseModel):
    """Numbers of the patch stage (SPEC.md rows association to lifetime)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    strategy: str = Field(
        "navpatch",
        description="patch-update strategy: frame-wise, quality-only, temporal-only or navpatch "
        "(paper's ablation)",
    )
    association_centroid_m: float = Field(
        0.50, gt=0, description="m; match when centroid distance <= this (ours)"
    )
    association_min_distance_m: float = Field(
        0.15, ge=0, description="m; match when the minimum cell-centre distance <= this (ours)"
    )
    association_accepted_first: bool = Field(
        True,
        description="within a frame, accepted observations are assigned to instances before "
        "quality-rejected ones, so a rejected detection never takes an instance from an accepted "
        "one (ours)",
    )
    evidence_window_s: float = Field(
        1.5, gt=0, description="s of sensor time; sliding evidence window (paper)"
    )
    evidence_spacing_s: float = Field(
        0.20, ge=0, description="s; least time between two evidence samples (paper)"
    )
    commit_evidence: float = Field(
        1.0, gt=0, description="E_min; COMMIT (or REPLACE) when the window's E >= this (paper)"
    )
    cell_support_ratio: float = Field(
        0.5, gt=0, le=1, description="keep a cell when its support >= this * E (ours)"
    )
    replace_centroid_m: float = Field(
        0.20, gt=0, description="m; substantially different when the centroid moves >= this (paper)"
    )
    replace_area_ratio: float = Field(
        0.50,
        gt=0,
        description="substantially different when |A_new - A_patch| / A_patch >= this (paper)",
    )
    replace_iou: float = Field(
        0.35, ge=0, le=1, description="substantially different when IoU < this (paper)"
    )
    confirm_agreeing_only: bool = Field(
        True,
        description="a COMMIT or REPLACE is confirmed by the window samples that agree with the "
        "newest one (IoU > 0 or centroid distance < replace_centroid_m), E and cell support over "
        "those only (ours)",
    )
    truncated_never_shrinks: bool = Field(
        True,
        description="a replacement confirmed with a border-truncated view (n_int_px < n_tot_px) "
        "writes its union with the patch: the patch never loses cells to a partial view (ours)",
    )
    remove_replace_keeps_cells: bool = Field(
        True,
        description="a REMOVE patch whose confirmed replacement overlaps it (IoU > 0) is "
        "replaced by their union; only a disjoint one (the object moved) replaces it (ours)",
    )
    temporal_only_weight: float = Field(
        0.5,
        gt=0,
        le=1,
        description="fixed evidence weight of every temporal-only observation: with E_min 1.0, "
        "0.5 needs two agreeing samples to commit or replace (ours; SPEC's literal 1.0 commits on "
        "the first observation)",
    )
    lifetime_s: float = Field(
        20.0, gt=0, description="s; REVOKE a patch this long after its last valid update (paper)"
    )
    instance_timeout_s: float = Field(
        3.0,
        gt=0,
        description="s; forget an uncommitted candidate instance this long after its last "
        "accepted observation (ours: twice the evidence window, so its window has been empty for "
        "a full window length and only a stale region would be left to attract associations)",
    )

    snapshot_path: str | None = Field(
        None,
        description="file where the node keeps a snapshot of its instances and patches, written "
        "after every change and reloaded at start, so that a restart loses nothing; None: no "
        "snapshot (ours)",
    )

    @field_validator("strategy")
    @classmethod
    def _known_strategy(cls, v: str) -> str:
        if v not in STRATEGY_NAMES:
            valid = ", ".join(STRATEGY_NAMES)
            raise ValueError(f"unknown strategy {v!r}; valid strategies: {valid}")
        return v

    @model_validator(mode="after")
    def _timeout_covers_window(self):
        if self.instance_timeout_s < self.evidence_window_s:
            raise ValueError(
                "instance_timeout_s must be >= evidence_window_s, or a candidate could be "
                "forgotten while its window still holds evidence"
            )
        return self
