"""Each pipeline message as Rerun archetypes: pure functions, no stream, no clock, no I/O.

Every function returns ``[(entity path, archetype), ...]`` for ``sink.RerunSink`` to log at the
message's sensor time, so what the view shows is tested without a viewer.

Choices, and why:

* Grids are ``rr.GridMap``s in the map frame (lower-left corner at the grid's origin, a cell's
  size in metres, rows flipped into image order): the costmap carries ROS OccupancyGrid values
  (Nav2's own cost table, ``bridge.convert``: what the bridge publishes and RViz shows) under
  Rerun's RViz costmap colours, the static map under RViz's map colours. A grid over
  ``max_cells`` is max-pooled by a whole factor (the most severe cell of each block survives;
  unknown counts as least).
* Patches are points at their cells' centres coloured by action, and one labelled point per
  patch at its anchor: ``#id ACTION category rN (reason of its last event)``; the reason is the
  evidence the patch service gives (``evidence_confirmed``, ``region_changed``...).
* Detection masks are one class image (a pixel takes the action of the last mask over it).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import rerun as rr

from navpatch.services.bridge.convert import cost_to_occupancy
from navpatch.shared.grid import GridSpec
from navpatch.shared.messages import (
    Costmap,
    Detections,
    Heartbeat,
    LidarScan,
    ObservationSet,
    PatchEvent,
    PatchSet,
    Pose,
    ProposalSet,
    RgbImage,
)
from navpatch.shared.schemas import Transform
from navpatch.shared.sim_messages import SimTruth, TruthShape

from . import layout as L

Entry = tuple[str, object]
MAX_CELLS = 1_000_000
"""Cells above which a grid is max-pooled before logging (a 1000 x 1000 map goes as is)."""
LIDAR_MAX_POINTS = 4000
JPEG_QUALITY = 85


def occupancy_bytes(costs: np.ndarray) -> np.ndarray:
    """Nav2 costs -> the OccupancyGrid values the bridge publishes, as uint8 (-1 is 255)."""
    return cost_to_occupancy(costs).view(np.uint8)


def pool_factor(grid: GridSpec, max_cells: int = MAX_CELLS) -> int:
    """The smallest whole factor that brings ``grid`` to at most ``max_cells`` cells."""
    return max(1, math.ceil(math.sqrt(grid.width * grid.height / max_cells)))


def max_pool(occupancy_u8: np.ndarray, k: int) -> np.ndarray:
    """Blocks of ``k`` x ``k`` cells to their most severe value (int8 order: unknown -1 lowest);
    a partial block at the far edge is padded with unknown."""
    if k == 1:
        return occupancy_u8
    occ = occupancy_u8.view(np.int8)
    h, w = occ.shape
    padded = np.full((math.ceil(h / k) * k, math.ceil(w / k) * k), -1, np.int8)
    padded[:h, :w] = occ
    out = padded[::k, ::k].copy()
    for di in range(k):  # k^2 strided passes: ten times faster than a max over a 4-D view
        for dj in range(k):
            np.maximum(out, padded[di::k, dj::k], out=out)
    return out.view(np.uint8)


def grid_map(
    grid: GridSpec, values_u8: np.ndarray, colormap: str, z: float, opacity: float = 1.0, k: int = 1
) -> rr.GridMap:
    """A single-channel grid (row 0 at the grid's origin y) placed in the map frame. A GridMap's
    buffer is an image (row 0 drawn at the top, its lower-left corner at ``translation``), so
    the rows go in flipped: the top row is the grid's last."""
    values = np.ascontiguousarray(values_u8[::-1])
    h, w = values.shape
    fmt = rr.components.ImageFormat(width=w, height=h, color_model="L", channel_datatype="U8")
    return rr.GridMap(
        data=values.reshape(-1),  # an array: as bytes, rerun converts it 25 times slower
        format=fmt,
        cell_size=grid.resolution_m * k,
        translation=[grid.origin_x_m, grid.origin_y_m, z],
        colormap=colormap,
        opacity=opacity,
        draw_order=z,
    )


def static_map(grid: GridSpec, costs: np.ndarray, max_cells: int = MAX_CELLS) -> list[Entry]:
    """The static layer under everything (logged once, as static)."""
    k = pool_factor(grid, max_cells)
    values = max_pool(occupancy_bytes(costs), k)
    return [(L.STATIC_MAP, grid_map(grid, values, "RvizMap", L.Z_STATIC, 1.0, k))]


def costmap(cm: Costmap, max_cells: int = MAX_CELLS) -> list[Entry]:
    """The corrected costmap, over the static map."""
    k = pool_factor(cm.grid, max_cells)
    values = max_pool(occupancy_bytes(cm.data), k)
    return [(L.COSTMAP, grid_map(cm.grid, values, "RvizCostmap", L.Z_COSTMAP, 0.85, k))]


def patch_label(patch, reason: str | None) -> str:
    why = f" ({reason})" if reason else ""
    return f"#{patch.instance_id} {patch.action.value} {patch.category} r{patch.revision}{why}"


def patch_set(ps: PatchSet, reasons: dict[int, str] | None = None) -> list[Entry]:
    """Every active patch's cells by action, and a label at each anchor; an empty set clears."""
    reasons = reasons or {}
    centres, colours = [np.zeros((0, 2))], [np.zeros((0, 3), np.uint8)]
    anchors, labels, label_colours, radius = [], [], [], 0.025
    for p in ps.patches:
        region = p.region.to_region()
        radius = region.resolution_m / 2
        rgb = L.ACTION_RGB[p.action.value]
        centres.append(region.centers)
        colours.append(np.tile(np.array(rgb, np.uint8), (len(region), 1)))
        anchors.append((*p.anchor_xy, L.Z_ABOVE))
        labels.append(patch_label(p, reasons.get(p.instance_id)))
        label_colours.append(rgb)
    xy = np.concatenate(centres)
    cells = np.column_stack([xy, np.full(len(xy), L.Z_PATCHES)])
    return [
        (L.PATCH_CELLS, rr.Points3D(cells, colors=np.concatenate(colours), radii=radius)),
        (
            L.PATCH_LABELS,
            rr.Points3D(
                np.array(anchors, float).reshape(-1, 3),
                colors=np.array(label_colours, np.uint8).reshape(-1, 3),
                labels=labels,
                radii=0.06,
                show_labels=True,
            ),
        ),
    ]


def robot(pose: Pose, arrow_m: float = 0.5) -> list[Entry]:
    """The robot's base as an arrow along its heading."""
    x, y, _ = pose.pose.translation
    yaw = pose.pose.yaw
    vec = [arrow_m * math.cos(yaw), arrow_m * math.sin(yaw), 0.0]
    arrow = rr.Arrows3D(
        origins=[[x, y, L.Z_ABOVE]], vectors=[vec], colors=[L.ROBOT_RGB], labels=["robot"]
    )
    return [(L.ROBOT, arrow)]


def path(xy: np.ndarray) -> list[Entry]:
    """The path driven so far."""
    pts = np.column_stack([xy, np.full(len(xy), L.Z_ABOVE)]) if len(xy) else np.zeros((0, 3))
    return [(L.PATH, rr.LineStrips3D([pts], colors=[L.ROBOT_RGB], radii=0.02))]


def lidar(scan: LidarScan, base_in_map: Transform, max_points: int = LIDAR_MAX_POINTS):
    """The scan's points in the map frame (base pose at the scan, then the LiDAR's mount); every
    n-th point when there are more than ``max_points``."""
    pts = scan.points[:: max(1, math.ceil(len(scan.points) / max_points))].astype(np.float64)
    T = base_in_map.matrix() @ scan.extrinsic.matrix()
    in_map = pts @ T[:3, :3].T + T[:3, 3]
    return [(L.LIDAR, rr.Points3D(in_map, colors=[L.LIDAR_RGB], radii=0.02))]


def camera_image(rgb: RgbImage, quality: int = JPEG_QUALITY) -> list[Entry]:
    """The RGB frame as JPEG (a tenth of the raw size; the view is for eyes, not for pixels)."""
    ok, jpeg = cv2.imencode(
        ".jpg", cv2.cvtColor(np.ascontiguousarray(rgb.image), cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_JPEG_QUALITY, quality],
    )  # fmt: skip
    if not ok:
        raise ValueError("JPEG encoding failed")
    return [(L.CAMERA_IMAGE, rr.EncodedImage(contents=jpeg.reshape(-1), media_type="image/jpeg"))]


def detections(dets: Detections) -> list[Entry]:
    """Boxes labelled ``phrase score`` in their action's colour, and the masks by action (a
    frame without detections clears the masks)."""
    ds = dets.detections
    boxes = rr.Boxes2D(
        array=np.array([d.box for d in ds], float).reshape(-1, 4),
        array_format=rr.Box2DFormat.XYXY,
        labels=[f"{d.phrase} {d.score:.2f}" for d in ds],
        colors=np.array([L.ACTION_RGB[d.action.value] for d in ds], np.uint8).reshape(-1, 3),
        show_labels=True,
    )
    if not ds:
        return [(L.DETECTION_BOXES, boxes), (L.DETECTION_MASKS, rr.Clear(recursive=False))]
    classes = np.zeros((dets.image_height, dets.image_width), np.uint8)
    for d in ds:
        classes[d.mask.to_array()] = L.ACTION_IDS[d.action.value]
    return [(L.DETECTION_BOXES, boxes), (L.DETECTION_MASKS, rr.SegmentationImage(classes))]


def proposals(ps: ProposalSet) -> list[Entry]:
    """The VLM's proposal set in force, as a markdown table."""
    head = f"**Proposal set {ps.seq}** from {ps.source}, valid from {ps.valid_from:.2f} s\n\n"
    if not ps.proposals:
        return [(L.PROPOSALS, rr.TextDocument(head + "(no proposals)", media_type="text/markdown"))]
    rows = ["| category | phrase | action | confidence | mode, extent |", "|---|---|---|---|---|"]
    for p in ps.proposals:
        shape = f"{p.mode.value}, {p.extent.value}" if p.mode and p.extent else ""
        rows.append(
            f"| {p.category} | {p.phrase} | {p.action.value} | {p.confidence:.2f} | {shape} |"
        )
    return [(L.PROPOSALS, rr.TextDocument(head + "\n".join(rows), media_type="text/markdown"))]


def event(ev: PatchEvent) -> list[Entry]:
    """One patch event as a log line (a REVOKE as a warning)."""
    p = ev.patch
    cells = len(p.region.indices)
    text = (
        f"{ev.kind.value} #{p.instance_id} {p.action.value} {p.category} r{p.revision}: "
        f"{ev.reason or '-'}; {cells} cells at ({p.anchor_xy[0]:.2f}, {p.anchor_xy[1]:.2f})"
    )
    level = "WARN" if ev.kind.value == "REVOKE" else "INFO"
    return [(L.EVENTS, rr.TextLog(text, level=level))]


def rejected_reason(obs) -> str:
    """Why geometry did not admit an observation: each modality's quality and its terms."""
    parts = []
    for m in obs.modalities:
        verdict = "passed" if m.passed else "failed"
        parts.append(
            f"{m.modality.value} q {m.q:.2f} {verdict} (bnd {m.q_bnd:.2f}, pts {m.q_pts:.2f}, "
            f"clu {m.q_clu:.2f}; {m.n_cand} candidate, {m.n_clu} clustered points)"
        )
    return "; ".join(parts) or "no 3D support from any modality"


def rejected(obs_set: ObservationSet) -> list[Entry]:
    """A warning per observation that geometry refused, with its reason."""
    return [
        (
            L.REJECTED,
            rr.TextLog(
                f"frame {obs_set.image_seq}: rejected {o.category} '{o.phrase}' "
                f"({o.action.value}, score {o.score:.2f}): {rejected_reason(o)}",
                level="WARN",
            ),
        )
        for o in obs_set.observations
        if not o.admitted
    ]


def heartbeat(hb: Heartbeat) -> list[Entry]:
    """Every counter and the processing times (median, p99) of one service's heartbeat."""
    values = {**hb.counters, "processing_ms.median": hb.processing_ms_median}
    values["processing_ms.p99"] = hb.processing_ms_p99
    return [
        (L.health_path(hb.service, hb.worker, name), rr.Scalars(float(v)))
        for name, v in sorted(values.items())
    ]


def outline(shape: TruthShape, steps: int = 32) -> np.ndarray:
    """A ground-truth shape's outline, closed: its polygon (N, 2), or its disc as ``steps``
    chords."""
    if shape.polygon_m is None:
        a = np.linspace(0.0, 2 * math.pi, steps + 1)
        (x, y), r = shape.center_m, shape.radius_m
        return np.column_stack([x + r * np.cos(a), y + r * np.sin(a)])
    return np.vstack([shape.polygon_m, shape.polygon_m[:1]])


def truth(msg: SimTruth) -> list[Entry]:
    """The simulator's ground truth: each object's footprint labelled ``name (ACTION)`` in its
    action's colour (grey for a distractor), and every keep-out zone (logged once, as static)."""
    strips, colours, labels = [], [], []
    for o in msg.objects:
        ring = outline(o.footprint)
        strips.append(np.column_stack([ring, np.full(len(ring), L.Z_ABOVE)]))
        action = o.action and o.action.value
        colours.append(L.ACTION_RGB.get(action or "", L.DISTRACTOR_RGB))
        labels.append(f"{o.name} ({action})" if action else o.name)
    rings = [outline(z) for o in msg.objects for z in o.keepout]
    zones = [np.column_stack([r, np.full(len(r), L.Z_ABOVE)]) for r in rings]
    return [
        (L.TRUTH_OBJECTS, rr.LineStrips3D(strips, colors=colours, labels=labels, radii=0.015)),
        (L.TRUTH_KEEPOUT, rr.LineStrips3D(zones, colors=[L.KEEPOUT_RGB], radii=0.01)),
    ]
