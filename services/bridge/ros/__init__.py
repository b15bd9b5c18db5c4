"""ROS 2 interoperability without a ROS installation: the pure conversion core.

Everything here is numpy, rosbags and dataclasses: no Zenoh import and no clock reads, so the
unit tests run it directly and both the bridge service (``services/bridge``) and the bag tools
(``navpatch replay BAG``, ``navpatch record``) share it.

* ``types``: the typestore (ROS 2 Jazzy plus map_msgs, nav2_msgs and vision_msgs types), CDR in
  and out, DDS type names and RIHS01 type hashes.
* ``grids``: the corrected costmap as ``nav_msgs/OccupancyGrid`` and
  ``map_msgs/OccupancyGridUpdate``, the keepout filter mask and its ``CostmapFilterInfo``.
* ``rmw``: rmw_zenoh and zenoh-bridge-ros2dds key expressions, rmw_zenoh liveliness tokens,
  GIDs and attachments.
* ``tf``, ``sensors``, ``ingest``: the robot's sensor topics turned into the pipeline's messages
  with their frames resolved.
* ``build``, ``markers``: ROS messages built from the pipeline's messages (sensors for test bags,
  patches as markers, detections) for bags and recordings.
* ``bag``: rosbag2 folders and single MCAP files read and written (file I/O, no clock).
"""
