"""One closed-loop trial: the simulated robot in lockstep with the NavPatch pipeline.

The sim clock advances in control steps of ``control_dt_s``. Each step publishes the localized
pose, a LiDAR scan when one is due (10 Hz) and a camera frame when one is due (6 Hz, with its
ground truth registered for the simulated perception first); the pipeline then settles (the
in-process bus drains), the navigation controller takes the newest corrected costmap and the
noisy pose, and the robot moves. So a trial runs as fast as the stages compute and is
reproducible from its seed. The trial ends at the goal, at a collision (SPEC: the footprint
touches a hard obstacle, an ADD object or an EXTEND keep-out zone) or at the timeout.

Configurations: the four patch-update strategies of the ablation by name, and ``geometric-only``
(the full pipeline with fusion's ``apply_patches`` off: NavPatch changes nothing on the map).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from navpatch.nodes import SERVICES, build_node
from navpatch.services.fusion.static_map import write_map
from navpatch.settings import NavPatchSettings, load_settings
from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Costmap, PatchEvent
from navpatch.shared.schemas import Transform

from . import perception  # noqa: F401 - registers the "sim" backends
from .collision import check
from .follower import NavigationController, NavStatus
from .layout import Layout, load_layout
from .metrics import GroundTruthObject, TrialRecord
from .robot import Robot
from .sensors import SimCamera, SimLidar, SimLocalizer
from .truth import FrameTruth, ObjectTruth, TruthStore, register_truth, unregister_truth
from .world import SimWorld

CONFIGURATIONS = ("frame-wise", "quality-only", "temporal-only", "navpatch", "geometric-only")


@dataclass
class TrialSpec:
    layout: str
    configuration: str = "navpatch"
    seed: int = 0
    timeout_s: float = 120.0
    control_dt_s: float = 0.05
    camera_hz: float = 6.0
    lidar_hz: float = 10.0


@dataclass
class TrialResult:
    record: TrialRecord
    path: np.ndarray
    costmap: Costmap | None
    events: list[PatchEvent]
    sim_time_s: float
    wall_time_s: float
    extras: dict[str, Any] = field(default_factory=dict)


def trial_settings(spec: TrialSpec, layout: Layout, out: Path, truth_name: str):
    """The pipeline's settings for one trial (sim backends, the layout's static map)."""
    if spec.configuration not in CONFIGURATIONS:
        raise ValueError(f"unknown configuration {spec.configuration!r}; known: {CONFIGURATIONS}")
    world = SimWorld(layout)
    grid, costs = world.static_map()
    map_yaml = write_map(out / f"{layout.name}_map.yaml", grid, costs)
    options = {"truth": truth_name, "seed": spec.seed}
    strategy = "navpatch" if spec.configuration == "geometric-only" else spec.configuration
    settings = load_settings(
        vlm={"backend": "sim", "backend_options": options},
        grounding={"backend": "sim", "backend_options": options},
        patches={"strategy": strategy},
        fusion={"map_yaml": str(map_yaml), "apply_patches": spec.configuration != "geometric-only"},
    )
    return world, settings


def frame_truth(world: SimWorld, seq, stamp, inst, depth, robot_xy, yaw) -> FrameTruth:
    objects = tuple(
        ObjectTruth(
            index=i,
            category=o.category,
            phrase=o.phrase,
            action=o.action,
            mode=o.mode,
            extent=o.extent,
            distance_m=float(np.linalg.norm(o.pose.xy - robot_xy)),
        )
        for i, o in enumerate(world.layout.objects)
    )
    return FrameTruth(
        seq=seq, stamp=stamp, instance=inst, objects=objects, camera_yaw_rad=yaw, depth_m=depth
    )


class ClosedLoop:
    """Runs one trial on an in-process bus with every service node of the pipeline."""

    def __init__(self, spec: TrialSpec, out: Path):
        self.spec = spec
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        self.layout = load_layout(spec.layout)
        self.truth = TruthStore()
        self.truth_name = f"trial-{id(self)}"
        self.world, self.settings = trial_settings(spec, self.layout, out, self.truth_name)
        self.camera = SimCamera(self.world)
        self.lidar = SimLidar(self.world)
        self.localizer = SimLocalizer()
        self.rng = np.random.default_rng(spec.seed)
        self.keys = Keys(self.settings.robot_id)

    async def run(self) -> TrialResult:
        register_truth(self.truth_name, self.truth)
        bus = InprocBus()
        nodes = [build_node(n, bus, self.settings) for n in SERVICES]
        events: list[PatchEvent] = []
        latest: dict[str, Costmap] = {}
        bus.subscribe(
            self.keys.patch_events,
            lambda k, p: events.append(decode(p, PatchEvent)),
            capacity=100_000,
        )
        bus.subscribe(
            self.keys.costmap,
            lambda k, p: latest.__setitem__("map", decode(p, Costmap)),
            capacity=64,
        )
        try:
            for node in nodes:
                await node.start()
            t0 = time.perf_counter()
            outcome = await self._loop(bus, latest)
            wall = time.perf_counter() - t0
        finally:
            for node in nodes:
                await node.on_stop()
            await bus.close()
            unregister_truth(self.truth_name)
        patches_node = next(n for n in nodes if n.name == "patches")
        record = TrialRecord(
            layout=self.layout.name,
            config=self.spec.configuration,
            seed=self.spec.seed,
            reached_goal=outcome["reached"],
            collided=outcome["collided"],
            collision_with=outcome["collision_with"],
            curtain_ok=outcome["curtain_ok"],
            timed_out=outcome["timed_out"],
            events=tuple(events),
            observations_routed=patches_node.core.counters["observations_routed"],
            observations_changed=patches_node.core.counters["observations_changed"],
            stage_ms=outcome["stage_ms"],
            objects=tuple(self._objects(outcome["seen"])),
        )
        return TrialResult(
            record,
            np.array(outcome["path"]),
            latest.get("map"),
            events,
            outcome["t"],
            wall,
            {"frames": outcome["frames"]},
        )

    def _objects(self, seen: set[int]) -> list[GroundTruthObject]:
        return [
            GroundTruthObject(i, o.category, o.action, self.world.footprints[i], i in seen)
            for i, o in enumerate(self.layout.objects)
        ]

    async def _loop(self, bus: InprocBus, latest: dict[str, Costmap]) -> dict[str, Any]:
        spec, k = self.spec, self.keys
        pubs = {key: bus.publisher(key) for key in (k.pose, k.lidar, k.depth, k.rgb)}
        start = self.layout.start
        robot = Robot(start.x_m, start.y_m, math.radians(start.yaw_deg))
        nav = NavigationController()
        nav.set_goal(self.layout.goal.xy)
        must_pass = {f"object/{o.name}/" for o in self.layout.objects if o.must_pass}
        passed: set[str] = set()
        seen: set[int] = set()
        stage_ms: dict[str, list[float]] = defaultdict(list)
        path, seq, step = [], 0, 0
        next_cam = next_lidar = 0.0
        collided, collision_with, t = False, None, 0.0
        while t <= spec.timeout_s:
            x, y, yaw = robot.pose
            true_pose = Transform.from_xy_yaw(x, y, yaw)
            pose = self.localizer.pose(true_pose, t, self.rng)
            pubs[k.pose].put(encode(pose))
            if t >= next_lidar - 1e-9:
                pubs[k.lidar].put(encode(self.lidar.scan(true_pose, t, self.rng)))
                next_lidar += 1.0 / spec.lidar_hz
            if t >= next_cam - 1e-9:
                tc = time.perf_counter()
                rgb, depth, inst = self.camera.capture(true_pose, t, self.rng, seq=seq)
                stage_ms["sim_camera"].append((time.perf_counter() - tc) * 1e3)
                seen |= {int(i) - 1 for i in np.unique(inst) if i > 0}
                self.truth.put(
                    frame_truth(self.world, seq, t, inst, depth.depth_m, np.array([x, y]), yaw)
                )
                pubs[k.depth].put(encode(depth))
                pubs[k.rgb].put(encode(rgb))
                seq += 1
                next_cam += 1.0 / spec.camera_hz
            tp = time.perf_counter()
            await bus.drain()
            stage_ms["pipeline_step"].append((time.perf_counter() - tp) * 1e3)
            p = pose.pose
            v, w = nav.update(t, p.translation[0], p.translation[1], p.yaw, latest.get("map"))
            if nav.status is NavStatus.REACHED:
                break
            robot.step(v, w, spec.control_dt_s)
            path.append(robot.pose)
            hit = check(
                robot.footprint(),
                self.world.hard_obstacles,
                self.world.keepout_shapes,
                self.world.passable,
            )
            passed |= {
                key for key in hit["passable_overlaps"] for m in must_pass if str(key).startswith(m)
            }
            if hit["collision"]:
                collided = True
                collision_with = ", ".join(map(str, hit["hard_hits"] + hit["keepout_hits"]))
                break
            step += 1
            t = step * spec.control_dt_s
        reached = nav.status is NavStatus.REACHED
        curtain_ok = None
        if must_pass:
            curtain_ok = all(any(str(p).startswith(m) for p in passed) for m in must_pass)
        stage_ms["plan"] = list(nav.plan_ms)
        return {
            "reached": reached,
            "collided": collided,
            "collision_with": collision_with,
            "curtain_ok": curtain_ok,
            "timed_out": not reached and not collided,
            "stage_ms": dict(stage_ms),
            "seen": seen,
            "path": path,
            "t": t,
            "frames": seq,
        }


def run_trial(spec: TrialSpec, out: Path) -> TrialResult:
    """Run one trial in this process."""
    return asyncio.run(ClosedLoop(spec, out).run())


def default_settings() -> NavPatchSettings:
    return load_settings()
