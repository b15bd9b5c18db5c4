"""Configuration of the simulated navigation stack: robot, global planner, follower, controller.

The paper runs Hybrid A* and TEB on a 0.05 m costmap; the simulation approximates them with a
grid search on a configuration-space costmap and a pure-pursuit follower. Every number is a named
field with its unit. A description says where the value comes from: "SPEC" for a number the
paper fixes (restated in SPEC.md), "Nav2" for a stock Nav2 default kept so the stack behaves like
the paper's, and "ours" for a decision of this project that the paper leaves open.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, model_validator


class NavConfig(BaseModel):
    """Settings of the kinematic robot, the planner, the follower and the controller."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # robot -----------------------------------------------------------------------------------
    footprint_length_m: float = Field(
        0.74, gt=0, description="m along the robot's x axis (SPEC: Ranger Mini V3, 0.74 m)."
    )
    footprint_width_m: float = Field(
        0.50, gt=0, description="m along the robot's y axis (SPEC: Ranger Mini V3, 0.50 m)."
    )
    max_speed_mps: float = Field(0.8, gt=0, description="m/s, |v| limit (SPEC: 0.8 m/s).")
    max_angular_speed_radps: float = Field(
        1.2, gt=0, description="rad/s, |omega| limit (ours; the paper gives none)."
    )
    max_accel_mps2: float = Field(1.0, gt=0, description="m/s^2, |dv/dt| limit of the base (ours).")
    max_angular_accel_radps2: float = Field(
        3.0, gt=0, description="rad/s^2, |domega/dt| limit of the base (ours)."
    )

    # global planner --------------------------------------------------------------------------
    inscribed_radius_m: float = Field(
        0.25,
        gt=0,
        description=(
            "m; the configuration-space dilation: a cell is impassable when the robot centre "
            "there lies closer than this to an obstacle cell's edge. Half the footprint width "
            "(ours; the costmap itself is inflated only 0.05 m, SPEC)."
        ),
    )
    clearance_radius_m: float = Field(
        0.55,
        gt=0,
        description=(
            "m; between the inscribed radius and this distance to an obstacle, cells cost more "
            "(quadratic ramp), so paths keep room for the footprint's corners (circumscribed "
            "radius 0.44 m) and for the follower's corner cutting (ours)."
        ),
    )
    clearance_weight: float = Field(
        6.0, ge=0, description="cost per cell length added at the inscribed radius (ours)."
    )
    soft_cost_weight: float = Field(
        3.0, ge=0, description="cost per cell length added by a soft cost of 252 (ours)."
    )
    inscribed_is_obstacle: bool = Field(
        False,
        description=(
            "INSCRIBED 253 cells seed the dilation like LETHAL 254. False (ours): they are the "
            "costmap's own 0.05 m inflation, which the dilation already covers; one left outside "
            "the dilated zone costs inscribed_cost."
        ),
    )
    inscribed_cost: float = Field(
        50.0, gt=0, description="cost per cell length of an INSCRIBED 253 cell, not 1 (ours)."
    )
    unknown_is_obstacle: bool = Field(
        True, description="UNKNOWN 255 is impassable, as Nav2 with allow_unknown false (ours)."
    )
    coarse_factor: int = Field(
        4,
        ge=1,
        description=(
            "cells per side of a block of the coarse search that guides the fine one; 1 searches "
            "the fine grid only (ours; keeps a 240x200 plan well under 20 ms)."
        ),
    )
    corridor_margin_m: float = Field(
        0.4, ge=0, description="m; the fine search runs within this of the coarse path (ours)."
    )
    escape_radius_m: float = Field(
        1.5,
        gt=0,
        description=(
            "m; a start inside the dilated obstacles escapes to the nearest free cell reachable "
            "within this distance (ours)."
        ),
    )
    escape_obstacle_cost: float = Field(
        200.0,
        gt=0,
        description="cost per cell length of crossing a lethal cell while escaping (ours).",
    )
    goal_snap_radius_m: float = Field(
        0.5,
        ge=0,
        description="m; a goal inside the dilated obstacles moves to the nearest free cell (ours).",
    )
    shortcut_max_m: float = Field(
        2.0,
        ge=0,
        description=(
            "m; longest straight segment the shortcutting may make of the grid path; 0 keeps the "
            "grid path (ours)."
        ),
    )

    # follower --------------------------------------------------------------------------------
    lookahead_m: float = Field(0.6, gt=0, description="m, pure-pursuit lookahead (ours).")
    turn_in_place_enter_rad: float = Field(
        math.radians(60.0),
        gt=0,
        description="rad; heading error above which the robot stops and turns in place (ours).",
    )
    turn_in_place_exit_rad: float = Field(
        math.radians(20.0),
        gt=0,
        description="rad; heading error below which turning in place ends (ours, hysteresis).",
    )
    turn_gain_per_s: float = Field(
        2.5, gt=0, description="1/s; omega = gain * heading error while turning in place (ours)."
    )
    slowdown_distance_m: float = Field(
        1.0, gt=0, description="m; speed falls linearly with distance to the goal inside (ours)."
    )
    min_speed_mps: float = Field(
        0.1, ge=0, description="m/s; the slowdown never commands less while driving (ours)."
    )
    goal_tolerance_m: float = Field(
        0.2,
        gt=0,
        description=(
            "m; the goal is reached when the robot centre is this close (ours; Nav2's "
            "SimpleGoalChecker default xy_goal_tolerance 0.25 m)."
        ),
    )

    guard_horizon_s: float = Field(
        0.8,
        ge=0,
        description=(
            "s; the footprint guard predicts each command's arc this far and slows or stops "
            "the robot rather than drive the footprint into an obstacle cell; 0 turns it off "
            "(ours; TEB and DWB check the footprint the same way)."
        ),
    )
    guard_margin_m: float = Field(
        0.0,
        ge=0,
        description=(
            "m the guard pads the footprint by on every side (ours: none, since obstacle cells "
            "already cover the whole 0.05 m cell an obstacle touches)."
        ),
    )

    # controller ------------------------------------------------------------------------------
    replan_period_s: float = Field(
        1.0,
        gt=0,
        description="s of sim time between periodic replans (Nav2 navigate_to_pose BT: 1 Hz).",
    )
    replan_on_costmap_change: bool = Field(
        True, description="replan when a costmap with new seq and new content arrives (ours)."
    )
    retry_period_s: float = Field(
        0.5, gt=0, description="s between planning attempts while no path exists (ours)."
    )
    recovery_delay_s: float = Field(
        1.0, ge=0, description="s without a path before the spin recovery starts (ours)."
    )
    recovery_spin_radps: float = Field(
        0.5,
        ge=0,
        description=(
            "rad/s; while no path exists the robot turns in place (through the footprint "
            "guard), like Nav2's spin recovery, so the camera sees the scene around it again "
            "and stale map corrections get refreshed; 0 stands still (ours)."
        ),
    )
    recovery_max_turn_rad: float = Field(
        2 * math.pi,
        ge=0,
        description=(
            "rad the robot turns in place per no-path episode (one full turn), after which it "
            "faces the goal direction and holds there, replanning; a path found ends the "
            "episode (ours: Nav2's spin recovery also turns a bounded angle, not for ever)."
        ),
    )
    recovery_face_tolerance_rad: float = Field(
        0.05,
        gt=0,
        description="rad; after its turn the robot holds once it faces the goal this well (ours).",
    )

    @model_validator(mode="after")
    def _consistent(self) -> NavConfig:
        if self.clearance_radius_m < self.inscribed_radius_m:
            raise ValueError(
                f"clearance_radius_m ({self.clearance_radius_m}) must be at least "
                f"inscribed_radius_m ({self.inscribed_radius_m})"
            )
        if self.turn_in_place_exit_rad > self.turn_in_place_enter_rad:
            raise ValueError("turn_in_place_exit_rad must not exceed turn_in_place_enter_rad")
        if self.min_speed_mps > self.max_speed_mps:
            raise ValueError("min_speed_mps must not exceed max_speed_mps")
        return self
