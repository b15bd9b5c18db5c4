"""Configuration of the bridge stage: the navpatch occupancy grid and the ROS 2 side.

``ros`` says how the corrected costmap reaches Nav2 (topics, key format, update policy, the
optional keepout mask) and, under ``ros.ingest``, which robot sensor topics come in. Topic names
are absolute ROS names; both key formats map them onto Zenoh keys (``ros.rmw``).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RosOutputTopics(_Section):
    """What NavPatch publishes for Nav2 (Nav2's own naming: ``<name>`` and ``<name>_updates``)."""

    costmap: str = Field("/navpatch/costmap", description="nav_msgs/OccupancyGrid, full grid")
    costmap_updates: str = Field(
        "/navpatch/costmap_updates", description="map_msgs/OccupancyGridUpdate between full grids"
    )
    keepout_mask: str = Field("/navpatch/keepout_mask", description="keepout filter mask")
    filter_info: str = Field(
        "/navpatch/costmap_filter_info", description="nav2_msgs/CostmapFilterInfo of the mask"
    )


class RosInputTopics(_Section):
    """The robot's sensor topics; ``null`` turns one off."""

    pointcloud: str | None = Field("/points", description="sensor_msgs/PointCloud2 (LiDAR)")
    image: str | None = Field("/camera/color/image_raw", description="sensor_msgs/Image, colour")
    compressed_image: str | None = Field(
        None, description="sensor_msgs/CompressedImage (JPEG/PNG), instead of or beside image"
    )
    depth: str | None = Field(
        "/camera/aligned_depth_to_color/image_raw",
        description="sensor_msgs/Image 16UC1 or 32FC1, aligned to the colour image",
    )
    camera_info: str | None = Field(
        "/camera/color/camera_info", description="sensor_msgs/CameraInfo of the colour image"
    )
    depth_camera_info: str | None = Field(
        None, description="CameraInfo of the depth image; null: aligned, the colour one is used"
    )
    tf: str | None = "/tf"
    tf_static: str | None = "/tf_static"
    odometry: str | None = Field("/odom", description="nav_msgs/Odometry (pose_source: odometry)")


class RosIngestConfig(_Section):
    """Sensor topics in: ROS messages -> LidarScan, RgbImage, DepthImage, Pose."""

    enabled: bool = Field(False, description="ours: off unless a robot's topics are wanted")
    topics: RosInputTopics = Field(default_factory=RosInputTopics)
    base_frame: str = Field("base_link", description="robot frame the sensor extrinsics are in")
    map_frame: str = Field("map", description="frame of the robot pose")
    pose_source: Literal["tf", "odometry"] = Field(
        "tf", description="tf: map->base_frame at each sensor stamp; odometry: the odometry "
        "topic, moved into map_frame by TF when its frame differs"
    )  # fmt: skip
    tf_tolerance_s: float = Field(
        0.1, ge=0, description="ours: nearest transform accepted this far outside the samples"
    )
    tf_buffer_s: float = Field(10.0, gt=0, description="how long timed transforms are kept")
    depth_unit_m: float = Field(0.001, gt=0, description="metres per 16UC1 depth unit")


class RosConfig(_Section):
    """The ROS 2 side of the bridge (rmw_zenoh or zenoh-bridge-ros2dds keys)."""

    enabled: bool = Field(True, description="publish the corrected costmap as ROS 2 messages")
    key_format: Literal["rmw_zenoh", "ros2dds"] = "rmw_zenoh"
    type_hash: Literal["rihs01", "none"] = Field(
        "rihs01", description="rmw_zenoh keys and tokens: the RIHS01 type hash (Jazzy and later) "
        "or none, Humble's literal TypeHashNotSupported (inputs then match only that)"
    )  # fmt: skip
    domain_id: int = Field(0, ge=0, le=232, description="ROS_DOMAIN_ID (rmw_zenoh keys)")
    namespace: str = Field("", description="zenoh-bridge-ros2dds key prefix (its --namespace)")
    node_name: str = Field("navpatch_bridge", pattern=r"^[A-Za-z][A-Za-z0-9_]*$")
    node_namespace: str = Field("/", pattern=r"^/([A-Za-z0-9_]+(/[A-Za-z0-9_]+)*)?$")
    topics: RosOutputTopics = Field(default_factory=RosOutputTopics)
    updates: bool = Field(True, description="OccupancyGridUpdate windows between full grids")
    full_grid_period_s: float = Field(
        5.0, gt=0, description="ours: a full grid at least this often (sensor time)"
    )
    max_update_fraction: float = Field(
        0.5, gt=0, le=1, description="ours: a window larger than this part of the grid: full"
    )
    update_repeat_s: float = Field(
        1.0, ge=0, description="ours: the cumulative update is sent again on every costmap for "
        "this long after a full grid, and this often while nothing changes (Nav2's StaticLayer "
        "drops an update that lands before it applies a buffered full grid); 0: never"
    )  # fmt: skip
    keepout: bool = Field(
        False, description="publish the keepout mask (ADD/EXTEND cells) and its filter info"
    )
    ingest: RosIngestConfig = Field(default_factory=RosIngestConfig)


class BridgeConfig(_Section):
    """Hands the corrected costmap to the robot: navpatch's own key and ROS 2 topics."""

    output_frame_id: str = Field("map", description="frame id stamped on the occupancy grid")
    ros: RosConfig = Field(default_factory=RosConfig)
