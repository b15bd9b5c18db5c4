"""Configuration of the geometry stage: every number of SPEC's geometry rows, one named field.

Fields marked "SPEC" carry the paper's value; fields marked "ours" are decisions of this project
(SPEC.md leaves them open) and are kept configurable so that they can be varied in experiments.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator

from navpatch.shared.schemas import ExtentLevel, Modality


class GeometryConfig(BaseModel):
    """Parameters of synchronisation, 3D support, clustering, regions and the quality filter."""

    model_config = ConfigDict(extra="forbid")

    # sync -------------------------------------------------------------------------------------
    sync_tolerance_s: float = Field(
        0.05, gt=0, description="ours: a LiDAR scan or depth image within 50 ms of the image stamp"
    )
    pose_tolerance_s: float = Field(
        0.05, gt=0, description="ours: nearest pose allowed when no bracketing pair exists"
    )
    pose_max_gap_s: float = Field(
        1.0,
        gt=0,
        description="ours: longest gap between two poses that is still interpolated across",
    )
    sync_timeout_s: float = Field(
        0.5,
        gt=0,
        description=(
            "ours: sensor time a detection frame waits for its sensors before it is processed "
            "with what exists"
        ),
    )
    buffer_s: float = Field(2.0, gt=0, description="ours: sensor history kept per stream")
    use_lidar: bool = Field(True, description="ours: wait for and use the LiDAR modality")
    use_depth: bool = Field(True, description="ours: wait for and use the depth modality")

    # points -----------------------------------------------------------------------------------
    depth_min_m: float = Field(0.2, ge=0, description="ours: smallest valid depth range")
    depth_max_m: float = Field(6.0, gt=0, description="ours: largest valid depth range")
    max_depth_points: int = Field(
        4000,
        ge=1,
        description=(
            "ours: cap on depth candidates per mask, taken by a deterministic regular pixel "
            "stride for speed. N_cand is counted after the cap: q_pts is unchanged whenever the "
            "cap is >= n_ref_depth (it saturates at N_ref), and q_clu, a ratio of cluster to "
            "candidate points, is approximately unchanged by uniform subsampling"
        ),
    )
    projection_min_z_m: float = Field(
        0.01, gt=0, description="ours: LiDAR points closer than this along the optical axis"
    )

    # clusters ---------------------------------------------------------------------------------
    cluster_distance_m: float = Field(0.12, gt=0, description="SPEC: Euclidean cluster distance")
    min_cluster_points: int = Field(3, ge=1, description="SPEC: smaller clusters are dropped")
    min_selected_cluster_points: int = Field(
        8, ge=1, description="SPEC: the selected cluster needs this many points for a region"
    )

    # regions ----------------------------------------------------------------------------------
    grid_resolution_m: float = Field(0.05, gt=0, description="SPEC: region lattice resolution")
    remove_closing_kernel_cells: int = Field(
        3, ge=1, description="ours: side of the square closing kernel of REMOVE regions"
    )
    remove_margin_m: float = Field(
        0.10, ge=0, description="ours: margin added around a REMOVE region (disc dilation)"
    )
    floor_band_m: float | None = Field(
        0.05,
        description=(
            "m of map-frame height (ours): for EXTEND and REMOVE, selected-cluster points with "
            "z below this lie on the floor plane and are left out of the anchor, r_obj and "
            "region (a mask's bleed onto the floor would inflate them); ADD keeps them (flat "
            "objects such as cables are all floor-level points). None: every point is kept"
        ),
    )
    r_obj_percentile: float = Field(
        90.0,
        gt=0,
        le=100,
        description=(
            "percent (ours): EXTEND's r_obj is this percentile of the anchor-to-point distances, "
            "not their maximum, so stray points cannot inflate the shape; 100: the maximum"
        ),
    )
    extent_small_m: float = Field(0.30, gt=0, description="SPEC: EXTEND extent 'small'")
    extent_medium_m: float = Field(0.80, gt=0, description="SPEC: EXTEND extent 'medium'")
    extent_large_m: float = Field(1.50, gt=0, description="SPEC: EXTEND extent 'large'")

    # quality ----------------------------------------------------------------------------------
    border_band_px: int = Field(8, ge=0, description="SPEC: image border band of q_bnd")
    n_ref_lidar: int = Field(16, ge=1, description="SPEC: N_ref of q_pts for LiDAR")
    n_ref_depth: int = Field(16, ge=1, description="SPEC: N_ref of q_pts for depth")
    q_min: float = Field(0.40, ge=0, le=1, description="SPEC: admission threshold on q")

    @model_validator(mode="after")
    def _ordered(self) -> GeometryConfig:
        if self.depth_max_m <= self.depth_min_m:
            raise ValueError("depth_max_m must exceed depth_min_m")
        if self.remove_closing_kernel_cells % 2 == 0:
            raise ValueError("remove_closing_kernel_cells must be odd (a centred kernel)")
        if not self.extent_small_m <= self.extent_medium_m <= self.extent_large_m:
            raise ValueError("EXTEND extents must satisfy small <= medium <= large")
        return self

    def extent_m(self, level: ExtentLevel) -> float:
        """Metres of an EXTEND extent level."""
        return {
            ExtentLevel.SMALL: self.extent_small_m,
            ExtentLevel.MEDIUM: self.extent_medium_m,
            ExtentLevel.LARGE: self.extent_large_m,
        }[ExtentLevel(level)]

    def n_ref(self, modality: Modality) -> int:
        """N_ref of q_pts for a modality."""
        return self.n_ref_lidar if Modality(modality) is Modality.LIDAR else self.n_ref_depth
