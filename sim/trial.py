"""One closed-loop trial: the simulated robot in lockstep with the NavPatch pipeline.

Over 300 lines because ``ClosedLoop`` is one stepping loop whose parts share its state.

The sim clock advances in control steps of ``control_dt_s``. Each step publishes a LiDAR scan
when one is due (10 Hz), the localized pose and a camera frame when one is due (6 Hz, its ground
truth first, for the simulated perception); the pipeline then settles, the navigation controller
takes the corrected costmap and the noisy pose, and the robot moves. So a trial runs as fast as
the stages compute and is reproducible from its seed. The robot holds at its start until the
pipeline has two VLM answers plus an evidence window (``TrialSpec.hold_until``). The trial ends
at the goal, at a hard collision (the footprint touches a hard obstacle or an ADD object), after
``give_up_s`` without a path, at the timeout, or when its ``stop`` event is set (Ctrl-C: the
record then holds what was measured so far, ``ended_by`` "interrupted"); a keep-out intrusion
(an EXTEND object's ground-truth zone) is recorded and the trial goes on (SR strict and physical,
``navpatch.sim.outcome``). A failed trial's failure chain is built once, after the loop
(``navpatch.sim.trial_log``).

Two transports run the same loop (``navpatch.sim.pipelines``): ``inproc``, every service node
on one in-process bus, a step settled by draining it; ``zenoh``, every service its own process,
a step settled by waiting for what it owes (its frame's PatchSet and ProposalSet, the clock-only
PatchSet of a step where a patch's lifetime ends, and fusion's costmap of the tick those reach).
Either way the controller takes the costmap of the newest fusion tick the patch clock has
reached (fusion ticks on the patch clock), so one seed gives the same trial both ways.

Configurations: the four patch-update strategies of the ablation by name, and ``geometric-only``
(the full pipeline with fusion's ``apply_patches`` off: NavPatch changes nothing on the map).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from navpatch.nodes import vlm_config
from navpatch.replay import rerun_view
from navpatch.services.patches.config import TOLERANCE
from navpatch.services.vlm.trigger import make_trigger
from navpatch.settings import load_settings
from navpatch.shared.codec import encode
from navpatch.shared.keys import Keys
from navpatch.shared.schemas import Transform
from navpatch.shared.view import camera_view

from . import backends  # noqa: F401 - registers the "sim" backends
from .backends import ZENOH_TRUTH
from .collision import ShapeSet, check
from .error_models import load_error_models
from .follower import NavigationController, NavStatus
from .ground_truth import publish_ground_truth
from .layout import load_layout
from .metrics import GroundTruthObject, TrialRecord
from .pipelines import PIPELINES, Due
from .robot import Robot
from .sensors import SimCamera, SimLidar, SimLocalizer
from .trial_log import TrialLog
from .trialspec import (  # noqa: F401 - re-exported: the trial's public names live here too
    CONFIGURATIONS,
    HEARTBEAT_PERIOD_S,
    TrialResult,
    TrialSpec,
    frame_truth,
    trial_config,
    trial_settings,
)

TRANSPORTS = tuple(PIPELINES)


class ClosedLoop:
    """Runs one trial with every service of the pipeline on ``transport`` (inproc or zenoh).

    ``on_step(t, status)`` is called after every control step (a progress display); ``stop``,
    once set, ends the loop before its next step (the trial is then recorded as interrupted).
    """

    def __init__(
        self,
        spec: TrialSpec,
        out: Path,
        transport: str = "inproc",
        on_step: Callable[[float, dict[str, Any]], None] | None = None,
        stop: threading.Event | None = None,
        rerun: Path | None = None,
    ):
        if transport not in TRANSPORTS:
            raise ValueError(f"unknown transport {transport!r}; known: {TRANSPORTS}")
        self.spec, self.out, self.transport, self.on_step = spec, out, transport, on_step
        self.stop = stop
        self.rerun = rerun  # an .rrd that the Rerun view of the trial is recorded into
        out.mkdir(parents=True, exist_ok=True)
        self.layout = load_layout(spec.layout)
        self.truth_name = f"trial-{id(self)}"
        truth = ZENOH_TRUTH if transport == "zenoh" else self.truth_name
        self.world, config = trial_config(spec, self.layout, out, truth)
        self.config_path = out / "config.yaml"
        self.config_path.write_text(yaml.safe_dump(config, sort_keys=True))
        # services as processes read the file (and the environment); in process, as before, the
        # trial's values win over the environment
        zenoh = transport == "zenoh"
        self.settings = load_settings(self.config_path) if zenoh else load_settings(**config)
        errors = load_error_models(overrides=spec.error_overrides).camera  # error models v2
        self.camera = SimCamera(self.world, shade=spec.shade_rgb, errors=errors)
        self.lidar = SimLidar(self.world)
        self.localizer = SimLocalizer()
        self.rng = np.random.default_rng(spec.seed)
        self.keys = Keys(self.settings.robot_id)

    async def run(self) -> TrialResult:
        pipe = PIPELINES[self.transport](self)
        with rerun_view(self.rerun, self.settings) as view:
            truth = None
            try:
                await pipe.start()
                if view is not None:
                    await self._attach_view(view, pipe.bus)
                truth = publish_ground_truth(pipe.bus, self.keys, self.world)  # once, kept
                t0 = time.perf_counter()
                outcome = await self._loop(pipe)
                wall = time.perf_counter() - t0
                counters = await pipe.counters(outcome["clock"])
                service_ms = pipe.service_ms()
            finally:
                if truth is not None:
                    truth.close()
                await pipe.stop()
        record = TrialRecord(
            intrusions=tuple(outcome["log"].intrusions),
            no_path=outcome["no_path"],
            ended_by=outcome["ended_by"],
            layout=self.layout.name,
            config=self.spec.configuration,
            seed=self.spec.seed,
            reached_goal=outcome["reached"],
            collided=outcome["collided"],
            collision_with=outcome["collision_with"],
            curtain_ok=outcome["curtain_ok"],
            timed_out=outcome["timed_out"],
            events=tuple(pipe.tap.events),
            observations_routed=counters.get("observations_routed", 0),
            observations_changed=counters.get("observations_changed", 0),
            stage_ms=outcome["stage_ms"],
            objects=tuple(self._objects(outcome["seen"])),
            vlm_requests=outcome["vlm_requests"],
            vlm_early_requests=outcome["vlm_early_requests"],
            sensor_time_s=outcome["t"],
        )
        chain = outcome["log"].chain(
            record,
            fusion=self.settings.fusion,
            costmap=outcome["costmap"],
            patch_sets=list(pipe.tap.patch_sets),
            start_xy=outcome["robot_xy"],
            goal_xy=self.layout.goal.xy,
            must_pass=[o.name for o in self.layout.objects if o.must_pass],
            answers=list(pipe.tap.answers),
        )
        record = dataclasses.replace(record, chain=chain)
        extras = {k: outcome[k] for k in ("frames", "inset", "start_hold_s")}
        extras |= {"transport": self.transport, "service_ms": service_ms}
        return TrialResult(
            record,
            np.array(outcome["path"]),
            outcome["costmap"],
            list(pipe.tap.events),
            outcome["t"],
            wall,
            extras,
            outcome["patch_set"],
        )

    async def _attach_view(self, view, bus) -> None:
        """The Rerun view of ``--rerun``: the pipeline's topics and the ground truth (published
        once the view is attached, as a ``navpatch view`` of the run hears it)."""
        view.attach(bus)
        if self.transport == "zenoh":
            await asyncio.sleep(0.2)  # its subscriptions reach the router before the first frame

    def _objects(self, seen: set[int] | None = None) -> list[GroundTruthObject]:
        """The layout's objects as ground truth (``seen``: their visibility; None: all)."""
        return [
            GroundTruthObject(
                i, o.category, o.action, self.world.footprints[i], seen is None or i in seen
            )
            for i, o in enumerate(self.layout.objects)
        ]

    async def _loop(self, pipe) -> dict[str, Any]:
        spec, k, tap = self.spec, self.keys, pipe.tap
        pubs = {
            key: pipe.bus.publisher(key, block_on_congestion=True)
            for key in (k.pose, k.lidar, k.depth, k.rgb)
        }
        # the VLM's own trigger, fed what the VLM node sees (the pose sent with the frame), tells
        # which steps owe a ProposalSet; it also counts the VLM's requests for calls per minute
        trigger = make_trigger(vlm_config(self.settings))
        rate = self.settings.fusion.publish_rate_hz
        start = self.layout.start
        robot = Robot(start.x_m, start.y_m, math.radians(start.yaw_deg))
        nav = NavigationController()
        nav.set_goal(self.layout.goal.xy)
        must_pass = {f"object/{o.name}/" for o in self.layout.objects if o.must_pass}
        names = [o.name for o in self.layout.objects]
        log = TrialLog(self._objects(), names, self.settings.fusion.obstacle_decay_s)
        w = self.world
        shape_sets = [ShapeSet(s) for s in (w.hard_obstacles, w.keepout_shapes, w.passable)]
        passed: set[str] = set()
        seen: set[int] = set()
        stage_ms: dict[str, list[float]] = defaultdict(list)
        path, seq, step, proposals = [], 0, 0, 0
        next_cam = next_lidar = 0.0
        clock, expiry, costmap, patch_set, inset = -math.inf, math.inf, None, None, None
        collided, collision_with, t, no_path_since, ended_by = False, None, 0.0, None, "timeout"
        hold_s = spec.start_hold_max_s
        while t <= spec.timeout_s:
            if self.stop is not None and self.stop.is_set():
                ended_by = "interrupted"
                break
            # sensors of this step: LiDAR, pose, then the frame (truth before its RGB)
            x, y, yaw = robot.pose
            true_pose = Transform.from_xy_yaw(x, y, yaw)
            pose = self.localizer.pose(true_pose, t, self.rng)
            if t >= next_lidar - 1e-9:
                scan = self.lidar.scan(true_pose, t, self.rng)
                log.scans.add(scan)
                pubs[k.lidar].put(encode(scan))
                next_lidar += 1.0 / spec.lidar_hz
            log.scans.add(pose)
            pubs[k.pose].put(encode(pose))
            due = Due()
            if t >= next_cam - 1e-9:
                tc = time.perf_counter()
                rgb, depth, inst = self.camera.capture(true_pose, t, self.rng, seq=seq)
                stage_ms["sim_camera"].append((time.perf_counter() - tc) * 1e3)
                log.frames.append((t, yaw))
                seen |= {int(i) - 1 for i in np.flatnonzero(np.bincount(inst.reshape(-1))) if i}
                pipe.truth.put(
                    frame_truth(self.world, seq, t, inst, depth.depth_m, np.array([x, y]), yaw)
                )
                pubs[k.depth].put(encode(depth))
                view = camera_view(pose.pose, rgb.extrinsic)
                if trigger.due(t, view):
                    trigger.fire(t, view)
                    proposals += 1
                pubs[k.rgb].put(encode(rgb))
                due.frame_seq, seq = seq, seq + 1
                next_cam += 1.0 / spec.camera_hz
            elif t >= expiry - TOLERANCE:  # a patch's lifetime ends: a clock-only patch set
                due.clock_stamp = t
            due.proposals = proposals
            if due.frame_seq is not None or due.clock_stamp is not None:
                due.tick = math.floor(t * rate + 1e-9) / rate
            # settle, then the costmap of the newest tick the patch clock has reached
            tp = time.perf_counter()
            await pipe.settle(due)
            stage_ms["pipeline_step"].append((time.perf_counter() - tp) * 1e3)
            owed = due.frame_seq if due.frame_seq is not None else -1
            got = None if due.tick is None else tap.patch_set(owed, due.clock_stamp)
            if got is not None:
                clock, patch_set = got.stamp, got
                expiry = min((p.expires_at for p in got.patches), default=math.inf)
            if math.isfinite(clock):
                costmap = tap.costmap_at(math.floor(clock * rate + 1e-9) / rate)
            if due.frame_seq is not None:  # camera panel: newest frame with detections, else last
                if tap.detected is not None and tap.detected.image_seq == owed:
                    inset = (rgb, tap.detected)
                elif inset is None or inset[1] is None:
                    inset = (rgb, None)
            p = pose.pose
            v, w = nav.update(t, p.translation[0], p.translation[1], p.yaw, costmap)
            hold_s = spec.hold_until([a[1] for a in tap.answers])
            if t < hold_s:
                v = w = 0.0
            if nav.status is NavStatus.NO_PATH:
                no_path_since = t if no_path_since is None else no_path_since
                if spec.give_up_s > 0 and t - no_path_since >= spec.give_up_s:
                    ended_by = "give_up"
                    break
            else:
                no_path_since = None
            if self.on_step is not None:
                status = {"frames": seq, "events": len(tap.events), "nav": nav.status}
                self.on_step(t, status | {"router": pipe.endpoint})
            if nav.status is NavStatus.REACHED:
                ended_by = "goal"
                break
            # move, then check the footprint
            robot.step(v, w, spec.control_dt_s)
            path.append(robot.pose)
            hit = check(robot.footprint(), *shape_sets, clearance=False)
            passed |= {
                key for key in hit["passable_overlaps"] for m in must_pass if str(key).startswith(m)
            }
            # a hard hit ends the trial; a keep-out entry is recorded and the trial goes on
            log.contact(t + spec.control_dt_s, hit, patch_set, tap.events, tap.answers)
            if hit["hard_collision"]:
                collided, ended_by = True, "collision"
                collision_with = ", ".join(map(str, hit["hard_hits"]))
                break
            step += 1
            t = step * spec.control_dt_s
        reached = nav.status is NavStatus.REACHED
        curtain_ok = None
        if must_pass:
            curtain_ok = all(any(str(p).startswith(m) for p in passed) for m in must_pass)
        stage_ms["plan"] = list(nav.plan_ms)
        stage_ms["vlm"] = list(tap.vlm_ms)
        stage_ms["detection_to_commit"] = list(tap.detection_to_commit_ms)
        stage_ms |= pipe.model_ms()
        return {
            "reached": reached,
            "collided": collided,
            "collision_with": collision_with,
            "curtain_ok": curtain_ok,
            "timed_out": not reached and not collided and ended_by != "interrupted",
            "no_path": nav.status is NavStatus.NO_PATH,
            "ended_by": ended_by,
            "start_hold_s": hold_s,
            "log": log,
            "robot_xy": robot.pose[:2],
            "stage_ms": dict(stage_ms),
            "seen": seen,
            "path": path,
            "t": t,
            "frames": seq,
            "clock": clock,
            "costmap": costmap,
            "patch_set": patch_set,
            "inset": inset,
            "vlm_requests": trigger.requests,
            "vlm_early_requests": trigger.early,
        }


def run_trial(
    spec: TrialSpec, out: Path, transport: str = "inproc", on_step=None, stop=None, rerun=None
) -> TrialResult:
    """Run one trial: services in this process (``inproc``) or as processes over ``zenoh``;
    ``stop`` (a ``threading.Event``) ends it early with what was measured so far; ``rerun``:
    an .rrd file the Rerun view of the trial is recorded into (the ``view`` extra)."""
    return asyncio.run(ClosedLoop(spec, out, transport, on_step, stop, rerun).run())
