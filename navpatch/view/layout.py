"""Where everything goes in the Rerun view: entity paths, timelines, colours, the blueprint.

One table of names, so that the logger, the blueprint, the tests and the README agree:

* ``map/...`` (a 3D view looked at from above, metres in the map frame, z up): the static map
  (static, logged once), the corrected costmap, the active patches' cells and labels, the
  robot's pose, path and LiDAR points, and in the simulator the ground truth;
* ``camera/...`` (a 2D view, image pixels): the RGB image, the detections' boxes and masks;
* ``vlm/proposals``: the proposal set in force, as a text document;
* ``log/events`` and ``log/rejected``: patch events and refused observations, as text logs;
* ``health/<service>/...``: every heartbeat's counters and processing times, as time series.

Everything is logged on ``sensor_time`` (the messages' stamps, a duration from 0 in a replay);
heartbeats, stamped with their service's wall clock, also on ``wall_time``.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

SENSOR_TIME = "sensor_time"
WALL_TIME = "wall_time"

STATIC_MAP = "map/static"
COSTMAP = "map/costmap"
PATCH_CELLS = "map/patches/cells"
PATCH_LABELS = "map/patches/labels"
ROBOT = "map/robot"
PATH = "map/path"
LIDAR = "map/lidar"
TRUTH_OBJECTS = "map/truth/objects"
TRUTH_KEEPOUT = "map/truth/keepout"
CAMERA = "camera"
CAMERA_IMAGE = "camera/image"
DETECTION_BOXES = "camera/detections"
DETECTION_MASKS = "camera/masks"
PROPOSALS = "vlm/proposals"
EVENTS = "log/events"
REJECTED = "log/rejected"
HEALTH = "health"

ACTION_IDS = {"ADD": 1, "REMOVE": 2, "EXTEND": 3}
"""Class ids of the detection masks (``camera/masks``), one per action."""
ACTION_RGB = {"ADD": (220, 40, 40), "REMOVE": (60, 180, 60), "EXTEND": (255, 150, 0)}
"""The actions' colours, as ``costmap.png`` and ``map.png`` draw them (red, green, orange)."""
KEEPOUT_RGB = (200, 0, 200)
ROBOT_RGB = (0, 90, 200)
DISTRACTOR_RGB = (120, 120, 120)
LIDAR_RGB = (0, 170, 170)

Z_STATIC, Z_COSTMAP, Z_PATCHES, Z_ABOVE = 0.0, 0.01, 0.02, 0.05
"""Heights (m) that stack the map layers: static map, costmap, patches, then robot and points."""


def health_path(service: str, worker: str, name: str) -> str:
    """``health/<service>[.<worker>]/<name>``, a counter's dots as path levels
    (``rejected.bad_array`` -> ``rejected/bad_array``)."""
    who = service if worker == "0" else f"{service}.{worker}"
    parts = [rr.escape_entity_path_part(p) for p in name.split(".")]
    return "/".join((HEALTH, rr.escape_entity_path_part(who), *parts))


def mask_annotations() -> rr.AnnotationContext:
    """The mask classes: 0 transparent background, then one colour per action."""
    infos = [rr.AnnotationInfo(id=0, label="background", color=(0, 0, 0, 0))]
    infos += [
        rr.AnnotationInfo(id=i, label=action, color=(*ACTION_RGB[action], 110))
        for action, i in ACTION_IDS.items()
    ]
    return rr.AnnotationContext(infos)


def blueprint(centre_xy: tuple[float, float] = (0.0, 0.0), span_m: float = 20.0) -> rrb.Blueprint:
    """Map (left, from above, centred on ``centre_xy``), camera over the VLM's proposals, the
    event log and the services' time series (right); the time panel on ``sensor_time``."""
    cx, cy = centre_xy
    eye = rrb.EyeControls3D(
        position=(cx, cy - 0.01, 1.2 * span_m), look_target=(cx, cy, 0.0), eye_up=(0, 1, 0)
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="Map", origin="map", eye_controls=eye, line_grid=False),
            rrb.Vertical(
                rrb.Spatial2DView(name="Camera", origin=CAMERA),
                rrb.TextDocumentView(name="VLM proposals", origin=PROPOSALS),
                rrb.TextLogView(name="Patch events and rejections", origin="log"),
                rrb.TimeSeriesView(name="Service health", origin=HEALTH),
                row_shares=[3, 2, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=SENSOR_TIME),
    )
