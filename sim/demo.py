"""``navpatch sim demo``: one closed-loop trial, shown as a report and a picture of the map.

Runs one trial (``navpatch.sim.trial``, services in process or as processes over Zenoh) with a
progress display, then writes into the output folder:

* ``report.json``: the outcome (success by SR strict and SR physical, hard collision, keep-out
  intrusions, curtain passage, timeout, the start hold), the failure chain of a failed trial
  (``sim.failure_chain``: blocking patches, the touched object's patch state, patch labels), the
  trial's counts and rates (``sim.metrics``: ``trial_counts`` pooled over this one run), the
  runtime medians per stage (the simulated models' drawn latencies named as drawn) and per
  service, the patch events, and the provenance (commit and command line);
* ``map.png``: the final corrected costmap with the active patches coloured by action (as
  ``navpatch replay`` draws them: ADD red, REMOVE green, EXTEND orange), the ground-truth
  objects' footprints and keep-out zones outlined, the robot's path, start and goal; beside it a
  panel with the newest camera frame in which the detector found something, its instances'
  masks and boxes drawn in their action's colour (like the paper's Fig. 4). A failed trial's
  chain is drawn too: each blocking patch's anchor ringed and labelled, each touched object
  outlined in red, and the chain's lines in the legend.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from navpatch.picture import (
    ACTION_COLOURS_BGR,
    COSTMAP_LEGEND,
    legend_panel,
    render_costmap,
    scale_bar,
)
from navpatch.replay import event_record
from navpatch.shared.grid import GridSpec
from navpatch.shared.messages import Detections, RgbImage

from .collision import Disc
from .failure_chain import describe
from .layout import load_layout
from .metrics import pool, run_medians, trial_counts
from .report import DRAWN_STAGES, provenance
from .robot import Robot
from .trial import TrialResult, TrialSpec, run_trial
from .world import SimWorld

KEEPOUT_BGR = (200, 0, 200)
CHAIN_BGR = (0, 0, 230)
PATH_BGR = (200, 90, 0)
DISTRACTOR_BGR = (120, 120, 120)
START_BGR, GOAL_BGR = (160, 130, 0), (90, 0, 120)  # teal and plum: no action's colour
NAV_WORDS = {
    "idle": "no goal",
    "waiting": "waiting for the first costmap",
    "following": "driving",
    "no_path": "no path (stopped, replanning)",
    "reached": "goal reached",
}
"""The progress line's words for the controller's states (``NavStatus``)."""
FONT = cv2.FONT_HERSHEY_SIMPLEX


def run_demo(
    out: Path,
    layout: str = "mixed_a",
    transport: str = "zenoh",
    seed: int = 0,
    timeout_s: float = 90.0,
    console: Console | None = None,
    stop=None,
    rerun: Path | None = None,
) -> dict[str, Any]:
    """Run one trial with a progress display; write ``report.json`` and ``map.png``. ``stop``
    (a ``threading.Event``, set on Ctrl-C) ends the trial early: the report then holds what was
    measured so far, ``"interrupted": true``, and the map is drawn when a costmap had arrived.
    ``rerun``: an .rrd file that the Rerun view of the trial is recorded into."""
    out = Path(out)
    spec = TrialSpec(layout, "navpatch", seed=seed, timeout_s=timeout_s)
    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"))
    eta = (TextColumn("at most"), TimeRemainingColumn())  # the bar runs to the sim timeout
    with Progress(*columns, TimeElapsedColumn(), *eta, console=console, transient=False) as bar:
        task = bar.add_task(f"{layout} over {transport}", total=timeout_s, info="starting services")

        told: list[str] = []  # the router, said once: a live `navpatch view` joins it

        def on_step(t: float, status: dict[str, Any]) -> None:
            if status.get("router") and not told:
                told.append(status["router"])
                join = f"--connect {status['router']} --config {out / 'config.yaml'}"
                bar.console.print(f"live view: navpatch view {join}", markup=False)
            nav = NAV_WORDS.get(str(status["nav"]), str(status["nav"]))
            info = f"sim {t:5.1f} s  frames {status['frames']}  patch events {status['events']}"
            bar.update(task, completed=t, info=f"{info}  {nav}")

        result = run_trial(spec, out, transport, on_step, stop, rerun)
        bar.update(task, completed=timeout_s if result.record.timed_out else result.sim_time_s)
    report = demo_report(result, layout, seed)
    report["interrupted"] = result.record.ended_by == "interrupted"
    (out / "report.json").write_text(json.dumps(report, indent=2))
    if result.costmap is not None or not report["interrupted"]:
        title = f"{layout}, seed {seed}, strategy navpatch, over {transport}"
        picture = render_demo_map(result, SimWorld(load_layout(layout)), title)
        cv2.imwrite(str(out / "map.png"), picture)
    else:  # interrupted before a costmap: no map, and none of an earlier run left beside it
        (out / "map.png").unlink(missing_ok=True)
    return report


def demo_report(result: TrialResult, layout: str, seed: int) -> dict[str, Any]:
    """What ``report.json`` holds: outcome, counts and rates, timings, events."""
    rec = result.record
    counts = trial_counts(rec)
    events = [event_record(e) for e in result.events]
    for e in events:
        e.pop("cells")  # the map shows them; keep the report readable
    return {
        "layout": rec.layout,
        "layout_source": layout,
        "configuration": rec.config,
        "seed": seed,
        "transport": result.extras.get("transport"),
        "success": rec.success,
        "failure": rec.failure,
        "success_physical": rec.success_physical,
        "failure_physical": rec.failure_physical,
        "failure_kind": rec.failure_kind,
        "reached_goal": rec.reached_goal,
        "collision": rec.collided,
        "collision_with": rec.collision_with,
        "intrusions": list(rec.intrusions),
        "curtain_passed": rec.curtain_ok,
        "timeout": rec.timed_out,
        "no_path_at_end": rec.no_path,
        "ended_by": rec.ended_by,
        "start_hold_s": result.extras.get("start_hold_s"),
        "failure_chain": rec.chain,
        "sim_time_s": result.sim_time_s,
        "wall_time_s": result.wall_time_s,
        "frames": result.extras.get("frames"),
        "counts": counts.as_dict(),
        "rates": pool([counts]).as_dict(),
        "timings_ms": {
            "stage_medians": run_medians(rec.stage_ms),
            "drawn_stages": list(DRAWN_STAGES),
            "service_processing_medians": result.extras.get("service_ms", {}),
        },
        "events_by_kind": dict(
            sorted(Counter(f"{e['kind']}.{e['action']}" for e in events).items())
        ),
        "events": events,
        "provenance": provenance(),
    }


# the picture ---------------------------------------------------------------------------------


class _Canvas:
    """World metres to pixels of ``render_costmap``'s image (y up, scaled by whole pixels)."""

    def __init__(self, grid: GridSpec, image: np.ndarray):
        self.grid, self.image = grid, image
        self.scale = image.shape[0] / grid.height

    def px(self, xy) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        g, s = self.grid, self.scale
        cols = (xy[:, 0] - g.origin_x_m) / g.resolution_m * s
        rows = (g.height - (xy[:, 1] - g.origin_y_m) / g.resolution_m) * s
        return np.round(np.stack([cols, rows], axis=1)).astype(np.int32)

    def outline(self, shape, colour, thickness: int = 1) -> None:
        if isinstance(shape, Disc):
            centre = tuple(int(v) for v in self.px((shape.x, shape.y))[0])
            radius = round(shape.radius / self.grid.resolution_m * self.scale)
            cv2.circle(self.image, centre, radius, colour, thickness, cv2.LINE_AA)
        else:
            cv2.polylines(self.image, [self.px(shape)], True, colour, thickness, cv2.LINE_AA)

    def marker(self, xy, colour, label: str) -> None:
        c = tuple(int(v) for v in self.px(xy)[0])
        cv2.circle(self.image, c, 6, colour, -1, cv2.LINE_AA)
        cv2.putText(self.image, label, (c[0] + 8, c[1] - 6), FONT, 0.45, colour, 1, cv2.LINE_AA)


def render_demo_map(result: TrialResult, world: SimWorld, title: str = "") -> np.ndarray:
    """The BGR picture of ``map.png`` (see the module docstring), ``title`` above it, a scale
    bar in the map's lower left corner."""
    cm = result.costmap
    if cm is None:
        raise RuntimeError("the trial produced no costmap")
    canvas = _Canvas(cm.grid, render_costmap(cm.data, cm.grid, result.patch_set).copy())
    for obj, footprint in zip(world.objects, world.footprints, strict=True):
        colour = ACTION_COLOURS_BGR.get(obj.action.value if obj.action else "", DISTRACTOR_BGR)
        canvas.outline(footprint, tuple(int(c * 0.7) for c in colour), 2)
    for zones in world.keepout.values():
        for zone in zones:
            canvas.outline(zone, KEEPOUT_BGR, 1)
    if len(result.path):
        cv2.polylines(canvas.image, [canvas.px(result.path[:, :2])], False, PATH_BGR, 2)
        canvas.outline(Robot(*result.path[-1]).footprint(), PATH_BGR, 2)  # where it ended
    layout = world.layout
    canvas.marker(layout.start.xy, START_BGR, "start")
    canvas.marker(layout.goal.xy, GOAL_BGR, "goal")
    _draw_chain(canvas, result.record.chain, world)
    scale_bar(canvas.image, cm.grid.resolution_m / canvas.scale)
    picture = _beside(canvas.image, _camera_panel(result.extras.get("inset"), result))
    top = np.full((28, picture.shape[1], 3), 255, np.uint8)
    text = f"{title + ': ' if title else ''}final costmap (map frame: x right, y up)"
    cv2.putText(top, text, (6, 19), FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([top, picture])


def _draw_chain(canvas: _Canvas, chain, world: SimWorld) -> None:
    """A failed trial's chain on the map: blocking patches' anchors, touched objects."""
    if not chain:
        return
    for p in (chain.get("no_path") or {}).get("blocking", []):
        c = tuple(int(v) for v in canvas.px(p["anchor_xy"])[0])
        cv2.circle(canvas.image, c, 10, CHAIN_BGR, 2, cv2.LINE_AA)
        text = f"#{p['instance_id']} {p['label']}"
        cv2.putText(canvas.image, text, (c[0] + 12, c[1] + 4), FONT, 0.4, CHAIN_BGR, 1)
    for contact in chain.get("contacts", []):
        if contact.get("index") is not None:
            canvas.outline(world.footprints[contact["index"]], CHAIN_BGR, 3)


def _camera_panel(inset: tuple[RgbImage, Detections | None] | None, result: TrialResult):
    """The camera frame with its detections, above a legend and the outcome."""
    width = 424
    if inset is not None:
        rgb, dets = inset
        frame = cv2.cvtColor(np.ascontiguousarray(rgb.image), cv2.COLOR_RGB2BGR)
        caption = f"camera (image frame) #{rgb.seq} at {rgb.stamp:.1f} s"
        for d in dets.detections if dets is not None else []:
            colour = ACTION_COLOURS_BGR[d.action.value]
            mask = d.mask.to_array()
            frame[mask] = (0.5 * frame[mask] + 0.5 * np.array(colour)).astype(np.uint8)
            x0, y0, x1, y1 = (round(v) for v in d.box)
            cv2.rectangle(frame, (x0, y0), (x1 - 1, y1 - 1), colour, 1)
            label = f"{d.category} {d.score:.2f}"
            cv2.putText(frame, label, (x0 + 2, max(10, y0 - 3)), FONT, 0.35, colour, 1)
        caption += f", {len(dets.detections) if dets else 0} detections"
        frame = cv2.resize(frame, (width, round(frame.shape[0] * width / frame.shape[1])))
    else:
        frame, caption = np.full((240, width, 3), 200, np.uint8), "no camera frame"
    rec = result.record
    about = [
        (caption, (0, 0, 0)),
        ("  newest frame with detections: masks, boxes by action", (0, 0, 0)),
        ("map: cells, patches (and object outlines by action)", (0, 0, 0)),
    ]
    swatches = [
        *COSTMAP_LEGEND,
        ("ground-truth keep-out zone (outline)", KEEPOUT_BGR),
        ("other object (outline)", DISTRACTOR_BGR),
        ("robot path and final footprint", PATH_BGR),
        ("start", START_BGR),
        ("goal", GOAL_BGR),
    ]
    outcome = [
        (f"outcome: {'success' if rec.success else rec.failure}", (0, 0, 0)),
        *((line, CHAIN_BGR) for line in describe(rec.chain)),
        (f"sim {result.sim_time_s:.1f} s, {len(result.events)} patch events", (0, 0, 0)),
    ]
    parts = [legend_panel(about, width, swatch=False), legend_panel(swatches, width)]
    return np.vstack([frame, *parts, legend_panel(outcome, width, swatch=False)])


def _beside(left: np.ndarray, right: np.ndarray, gap: int = 8) -> np.ndarray:
    """``left`` and ``right`` side by side on white, tops aligned."""
    h = max(left.shape[0], right.shape[0])
    out = np.full((h, left.shape[1] + gap + right.shape[1], 3), 255, np.uint8)
    out[: left.shape[0], : left.shape[1]] = left
    out[: right.shape[0], left.shape[1] + gap :] = right
    return out
