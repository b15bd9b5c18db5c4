"""The pipeline's outputs as ROS 2 messages for recordings (Foxglove, RViz, ``ros2 bag play``).

* ``patch_markers``: a ``visualization_msgs/MarkerArray`` of the active patch set: a DELETEALL
  first (the set replaces the previous one whole), then per patch one CUBE_LIST of its cells
  (namespace = action, id = instance id; ADD red, REMOVE green, EXTEND orange, as in
  ``costmap.png``) and one text label with category, action and revision;
* ``detections``: a ``vision_msgs/Detection2DArray`` of one frame's detections (box centre and
  size in pixels, the category as class id with its score, the phrase as id);
* ``patch_event``: a ``std_msgs/String`` holding the event as JSON (the format of events.json).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from navpatch.shared.messages import Detections, PatchSet

from .types import build, header

MARKER_RGBA = {
    "ADD": (0.86, 0.16, 0.16, 0.7),
    "REMOVE": (0.24, 0.71, 0.24, 0.5),
    "EXTEND": (1.0, 0.59, 0.0, 0.7),
}
CUBE_LIST, TEXT_VIEW_FACING, DELETEALL = 6, 9, 3
CELL_HEIGHT_M = 0.02


def _color(action: str) -> Any:
    r, g, b, a = MARKER_RGBA[action]
    return build("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a)


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return build(
        "geometry_msgs/msg/Pose",
        position=build("geometry_msgs/msg/Point", x=x, y=y, z=z),
        orientation=build("geometry_msgs/msg/Quaternion", w=1.0),
    )


def patch_markers(patch_set: PatchSet) -> Any:
    """MarkerArray of a patch set (see the module doc)."""
    markers = [build("visualization_msgs/msg/Marker", action=DELETEALL)]
    for p in patch_set.patches:
        region = p.region.to_region()
        res = region.resolution_m
        frame = region.frame_id
        hdr = header(patch_set.stamp, frame)
        centres = (region.cells.astype(np.float64) + 0.5) * res
        points = [
            build("geometry_msgs/msg/Point", x=float(x), y=float(y), z=CELL_HEIGHT_M / 2)
            for x, y in centres
        ]
        action = p.action.value
        markers.append(
            build(
                "visualization_msgs/msg/Marker",
                header=hdr,
                ns=action,
                id=p.instance_id,
                type=CUBE_LIST,
                pose=_pose(),
                scale=build("geometry_msgs/msg/Vector3", x=res, y=res, z=CELL_HEIGHT_M),
                color=_color(action),
                points=points,
            )
        )
        ax, ay = p.anchor_xy
        markers.append(
            build(
                "visualization_msgs/msg/Marker",
                header=hdr,
                ns=f"{action}/label",
                id=p.instance_id,
                type=TEXT_VIEW_FACING,
                pose=_pose(ax, ay, 0.3),
                scale=build("geometry_msgs/msg/Vector3", z=0.15),
                color=build("std_msgs/msg/ColorRGBA", r=1.0, g=1.0, b=1.0, a=1.0),
                text=f"{p.category} {action} r{p.revision}",
            )
        )
    return build("visualization_msgs/msg/MarkerArray", markers=markers)


def detections(dets: Detections) -> Any:
    """Detection2DArray of one frame's detections, boxes in pixels."""
    hdr = header(dets.stamp, dets.frame_id)
    out = []
    for d in dets.detections:
        x0, y0, x1, y1 = d.box
        centre = build(
            "vision_msgs/msg/Pose2D",
            position=build("vision_msgs/msg/Point2D", x=(x0 + x1) / 2, y=(y0 + y1) / 2),
        )
        hyp = build(
            "vision_msgs/msg/ObjectHypothesisWithPose",
            hypothesis=build("vision_msgs/msg/ObjectHypothesis", class_id=d.category,
                             score=float(d.score)),
        )  # fmt: skip
        out.append(
            build(
                "vision_msgs/msg/Detection2D",
                header=hdr,
                results=[hyp],
                bbox=build(
                    "vision_msgs/msg/BoundingBox2D", center=centre, size_x=x1 - x0, size_y=y1 - y0
                ),
                id=f"{d.action.value}:{d.phrase}",
            )
        )
    return build("vision_msgs/msg/Detection2DArray", header=hdr, detections=out)


def patch_event(record: dict) -> Any:
    """std_msgs/String of a patch event's JSON record (``navpatch.replay.event_record``)."""
    return build("std_msgs/msg/String", data=json.dumps(record, separators=(",", ":")))
