"""Configuration of the patch stage: association, evidence, hold/replace and lifetime numbers.

Every number of SPEC.md's association, evidence, cell support, hold/replace and lifetime rows is a
named field here, with its unit in the name and its source (the paper, or "ours" where SPEC.md
decides what the paper leaves open) in its description. The strategy name picks one of the four
patch-update strategies of the paper's ablation.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

STRATEGY_NAMES = ("frame-wise", "quality-only", "temporal-only", "navpatch", "navpatch-plus")
"""The four patch-update strategies of the paper's ablation, and ours beyond it (``plus``)."""

TOLERANCE = 1e-9
"""Slack of every threshold comparison, so that a value that lands exactly on a threshold on the
0.05 m lattice (0.20 m = 4 cells, 0.15 m = 3 cells) is not lost to floating-point rounding."""


class PlusConfig(BaseModel):
    """Ours: the mechanisms of ``navpatch-plus`` (``plus.py``), each switchable so its share can
    be measured; all numbers are ours, reasoned in their descriptions, none fitted."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    view_trust: bool = Field(True, description="weigh down detections of a stale phrase")
    view_heading_rad: float = Field(
        0.6, gt=0, description="a frame's camera turned more than this from the VLM's image: stale"
    )
    view_distance_m: float = Field(
        1.5, gt=0, description="or moved more than this from where the VLM's image was taken"
    )
    stale_weight: float = Field(
        0.34,
        ge=0,
        le=1,
        description="weight factor of a stale phrase's detection (0.34: about "
        "three agreeing frames instead of one; 0 ignores them)",
    )
    distance_weight: bool = Field(True, description="weigh down far and small detections")
    full_weight_mask_px: int = Field(
        600,
        gt=0,
        description="masks of at least this many pixels weigh fully (4 x the sim "
        "detector's recall-50 % area, 150 px: below it detections are unreliable)",
    )
    full_weight_range_m: float = Field(
        3.0, gt=0, description="objects within this range weigh fully; beyond, range_full / range"
    )
    min_distance_factor: float = Field(0.25, gt=0, le=1, description="floor of each factor")
    route_critical: bool = Field(True, description="stronger evidence for passage-closing patches")
    robot_radius_m: float = Field(
        0.25, gt=0, description="free space narrower than the robot is no passage"
    )
    passage_margin_m: float = Field(
        1.0, gt=0, description="the window around a region in which passages are compared"
    )
    critical_evidence_factor: float = Field(
        2.0, ge=1, description="a region that closes (or opens) a passage needs this x E_min"
    )
    critical_lifetime_s: float = Field(
        10.0, gt=0, description="and is revoked this long after its last update (not 20 s)"
    )
    conflicts: bool = Field(True, description="resolve ADD/EXTEND-vs-REMOVE overlaps by evidence")
    conflict_overlap: float = Field(
        0.3, gt=0, le=1, description="overlap (share of the smaller patch) that is a conflict"
    )
    conflict_window_s: float = Field(
        5.0, gt=0, description="evidence of each side: its summed weights over this window"
    )
    conflict_margin: float = Field(
        1.5, ge=1, description="the weaker side is revoked when the other has this x its evidence"
    )


class PatchConfig(BaseModel):
    """Numbers of the patch stage (SPEC.md rows association to lifetime)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    strategy: str = Field(
        "navpatch",
        description="patch-update strategy: frame-wise, quality-only, temporal-only or navpatch "
        "(paper's ablation), or navpatch-plus (ours, beyond the paper: see plus)",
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
    plus: PlusConfig = Field(
        default_factory=PlusConfig,
        description="ours: navpatch-plus's mechanisms (that strategy only)",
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
