"""Configuration of the fusion stage: static map, LiDAR obstacle layer, patch overlay, inflation.

Every number is a named field with its unit. A description says where the value comes from:
"SPEC" for a number the paper fixes (restated in SPEC.md), "Nav2" for a stock Nav2 default we keep
so that the composed costmap reads like one Nav2 would build, and "ours" for a decision of this
project that the paper leaves open.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator


class FusionConfig(BaseModel):
    """Settings of the fusion core: what the corrected costmap is built from and how."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # output ----------------------------------------------------------------------------------
    publish_rate_hz: float = Field(
        5.0, gt=0, description="Hz; how often the corrected costmap is published (SPEC: 5 Hz)."
    )
    apply_patches: bool = Field(
        True,
        description=(
            "overlay the active patches; False gives the geometric-only baseline (NavPatch off) "
            "while everything else, the 5 Hz schedule included, stays the same (ours)."
        ),
    )
    patch_silence_s: float = Field(
        2.0,
        gt=0,
        description=(
            "s of sensor time; the patch stream is silent when the sensor clock runs this far "
            "ahead of the newest patch set: REMOVE patches are dropped at once, ADD/EXTEND kept "
            "until their expires_at, ticks follow the sensor clock (ours: fail-safe)."
        ),
    )
    patch_heartbeat_timeout_s: float | None = Field(
        2.0,
        gt=0,
        description=(
            "s of wall clock; over a live bus (Zenoh processes) the patch stream is also silent "
            "when no patch worker holds a liveliness token, or none sent a heartbeat or patch "
            "set for this long (a stalled process keeps its token). None: sensor time only "
            "(ours: fail-safe)."
        ),
    )
    inflation_radius_m: float = Field(
        0.05,
        ge=0,
        description=(
            "m; cells whose centre lies within this distance of a lethal cell's centre become "
            "INSCRIBED 253 (SPEC: 0.05 m, the paper's setup). 0 turns inflation off."
        ),
    )

    # static map ------------------------------------------------------------------------------
    map_yaml: str | None = Field(
        None,
        description=(
            "path of a Nav2 map_server YAML; None builds an all-free map of the default size "
            "below (ours)."
        ),
    )
    frame_id: str = Field("map", description="frame of the costmap grid (ours: 'map').")
    resolution_m: float = Field(
        0.05, gt=0, description="m per cell of the costmap and of every patch (SPEC: 0.05 m)."
    )
    default_map_width_m: float = Field(
        20.0, gt=0, description="m along x of the map built when map_yaml is None (ours)."
    )
    default_map_height_m: float = Field(
        20.0, gt=0, description="m along y of the map built when map_yaml is None (ours)."
    )
    default_origin_x_m: float = Field(
        -10.0, description="m; x of the lower-left corner of the default map (ours)."
    )
    default_origin_y_m: float = Field(
        -10.0, description="m; y of the lower-left corner of the default map (ours)."
    )
    track_unknown_space: bool = Field(
        True,
        description=(
            "map cells of unknown occupancy stay UNKNOWN 255; False makes them FREE 0 "
            "(Nav2 StaticLayer parameter; ours: True, as Nav2's global costmap example)."
        ),
    )
    static_lethal_threshold: int = Field(
        100,
        ge=1,
        le=100,
        description=(
            "occupancy value (0..100) at and above which a map cell is LETHAL 254. The YAML's "
            "occupied_thresh decides occupancy when the image is read; this decides cost "
            "(Nav2 StaticLayer lethal_cost_threshold default 100)."
        ),
    )
    static_trinary_costmap: bool = Field(
        True,
        description=(
            "occupancy values below the lethal threshold become FREE 0; False scales them to "
            "value/threshold*254 (Nav2 StaticLayer trinary_costmap default True)."
        ),
    )

    # LiDAR obstacle layer --------------------------------------------------------------------
    obstacle_min_height_m: float = Field(
        0.05,
        description=(
            "m, map-frame z; points below are ground and neither mark nor clear (ours; Nav2 "
            "default 0.0 would let floor returns mark)."
        ),
    )
    obstacle_max_height_m: float = Field(
        2.0, description="m, map-frame z; points above neither mark nor clear (Nav2 default 2.0)."
    )
    obstacle_max_range_m: float = Field(
        8.0,
        gt=0,
        description=(
            "m, horizontal distance from the sensor; farther points clear but do not mark "
            "(ours; Nav2 default 2.5 is tuned for short-range sensors)."
        ),
    )
    raytrace_max_range_m: float = Field(
        8.5,
        gt=0,
        description=(
            "m, horizontal; rays clear free space up to this distance from the sensor, a little "
            "beyond the marking range so that what was marked can be cleared (ours; Nav2 "
            "default 3.0)."
        ),
    )
    obstacle_decay_s: float = Field(
        5.0,
        gt=0,
        description=(
            "s of sensor time; a marked cell not re-marked for longer is forgotten. The paper "
            "uses STVL, which decays voxels, without giving its decay; ours: 5 s, so that a low "
            "object seen from afar fades before the robot, 0.8 m/s, reaches it (SPEC's failure "
            "mode). inf keeps marks until cleared, as Nav2's ObstacleLayer does."
        ),
    )
    obstacle_overrides_unknown: bool = Field(
        False,
        description=(
            "a marked obstacle on a static UNKNOWN cell makes it LETHAL 254, as Nav2's "
            "updateWithMax does; False (ours) combines by plain maximum, so UNKNOWN 255 stays."
        ),
    )

    @model_validator(mode="after")
    def _consistent(self) -> FusionConfig:
        if self.obstacle_min_height_m >= self.obstacle_max_height_m:
            raise ValueError(
                f"obstacle_min_height_m ({self.obstacle_min_height_m}) must be below "
                f"obstacle_max_height_m ({self.obstacle_max_height_m})"
            )
        return self
