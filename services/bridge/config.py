"""Configuration of the bridge stage."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class BridgeConfig(BaseModel):
    """Hands the corrected costmap to the robot (the full ROS 2 side comes with its own issue)."""

    model_config = ConfigDict(extra="forbid")

    output_frame_id: str = Field("map", description="frame id stamped on the occupancy grid")
