"""The synthetic scenario: one room, three NavPatch objects, a scripted drive, every sensor.

Over 300 lines because the world, drive and sensors are tuned together to SPEC's numbers.

What it is for: ``navpatch replay --synthetic`` runs the whole pipeline on it, so the scenario is
built to make SPEC's numbers produce every kind of patch event within about half a minute:

* the floor cable (ADD) lies left of the path; only depth sees it (the LiDAR's lowest beam passes
  over a 2 cm object); the robot drives past it and it leaves the camera's view early, then stays
  unseen for longer than the 20 s lifetime: its patch is committed, then revoked;
* the curtain (REMOVE) hangs across the path; the LiDAR sees it as a wall: REMOVE from LiDAR,
  once the robot is within about 2.9 m, where 4000 rays land closer together on it than the
  0.12 m cluster distance;
* the traffic cone (EXTEND, AROUND, medium) stands right of the path; it is moved 0.45 m while in
  view: its keep-out disc overlaps the old one (same instance) but its centre moves >= 0.20 m, so
  the patch is held and then replaced;
* a cardboard box the VLM names with confidence 0.5 must be dropped by the 0.65 threshold.

The robot pose is scripted (not closed loop): it waits 2.5 s (the first VLM answer is valid at
1.8 s), drives forward at 0.25 m/s for 7 s (the cable leaves the view at about 8 s), stands while
the cone is moved at 13 s, turns slowly right from 20 s to 28 s, and the run ends at 31 s. All
sensors of frame k share the stamp ``k / rate_hz``; everything is a pure function of the seed and
the frame index, so frames can be generated in order or looked up at random.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from navpatch.shared.grid import GridSpec
from navpatch.shared.messages import DepthImage, LidarScan, Pose, RgbImage
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel, Transform

from .sensors import Camera, Lidar
from .shapes import Box, Cylinder
from .world import Move, Room, World, WorldObject

CONE_ID, CURTAIN_ID, CABLE_ID, BOX_ID = 1, 2, 3, 4

CONE_MOVE_AT_S = 13.0
"""Sensor time at which the cone is moved (while in view)."""
CONE_MOVE_XY_M = (0.35, -0.30)
"""The cone's displacement: 0.45 m, more than the 0.20 m replace threshold."""

POSE_KEYFRAMES = (
    # t (s), x (m), y (m), yaw (rad) of base_link in the map; linear in between
    (0.0, 0.8, 3.0, 0.0),
    (2.5, 0.8, 3.0, 0.0),
    (9.5, 2.55, 3.0, 0.0),
    (20.0, 2.55, 3.0, 0.0),
    (28.0, 2.55, 3.0, -0.25),
)

VLM_LATENCY_S = 1.8
"""Latency of every scripted VLM answer (the paper's remote call: 1.801 s)."""
VLM_PERIOD_S = 5.0


def build_world() -> World:
    """The room with the cone, the curtain, the floor cable and a distractor box."""
    return World(
        room=Room(size_x_m=8.0, size_y_m=6.0, wall_thickness_m=0.1, wall_height_m=2.5),
        objects=(
            WorldObject(
                CONE_ID,
                "traffic cone",
                "orange traffic cone",
                Cylinder(center_xy=(4.0, 2.45), radius=0.15, z0=0.0, z1=0.5),
                color_rgb=(255, 110, 20),
                action=Action.EXTEND,
                mode=ExtendMode.AROUND,
                extent=ExtentLevel.MEDIUM,
                moves=(Move(CONE_MOVE_AT_S, *CONE_MOVE_XY_M),),
            ),
            WorldObject(
                CURTAIN_ID,
                "curtain",
                "hanging fabric curtain",
                Box(center=(5.0, 3.3, 1.025), size=(0.04, 1.2, 1.95)),
                color_rgb=(140, 50, 80),
                action=Action.REMOVE,
            ),
            WorldObject(
                CABLE_ID,
                "floor cable",
                "black cable on the floor",
                Box(center=(3.1, 3.75, 0.01), size=(1.2, 0.03, 0.02), yaw=0.5),
                color_rgb=(25, 25, 25),
                action=Action.ADD,
            ),
            WorldObject(
                BOX_ID,
                "box",
                "cardboard box",
                Box(center=(6.6, 5.0, 0.175), size=(0.4, 0.4, 0.35)),
                color_rgb=(175, 135, 85),
            ),
        ),
    )


@dataclass(frozen=True)
class SyntheticFrame:
    """Every sensor message of one instant, plus the ground truth behind them."""

    index: int
    stamp: float
    pose: Pose
    lidar: LidarScan
    depth: DepthImage
    rgb: RgbImage
    instances: np.ndarray
    lidar_instances: np.ndarray


class SyntheticScenario:
    """The deterministic synthetic run: ``frames()`` in order, ``frame(k)`` by index.

    ``seed`` drives the LiDAR range noise (``lidar_noise_m`` sigma; the camera is noiseless);
    ``lidar_rays`` sets the rays per scan (a benchmark may ask for 20000). The default duration
    is the shortest that leaves the floor cable unseen for more than the 20 s patch lifetime
    before the end, so that its patch is revoked within the run.
    """

    def __init__(
        self,
        seed: int = 0,
        rate_hz: float = 6.0,
        lidar_rays: int = 4000,
        duration_s: float = 31.0,
        lidar_noise_m: float = 0.01,
        cache_size: int = 16,
    ):
        if rate_hz <= 0 or duration_s <= 0:
            raise ValueError("rate_hz and duration_s must be positive")
        self.seed = int(seed)
        self.rate_hz = float(rate_hz)
        self.duration_s = float(duration_s)
        self.world = build_world()
        self.camera = Camera()
        self.lidar = Lidar(n_rays=int(lidar_rays), noise_sigma_m=float(lidar_noise_m))
        self.n_frames = math.floor(self.duration_s * self.rate_hz + 1e-9) + 1
        self._cache: OrderedDict[int, SyntheticFrame] = OrderedDict()
        self._cache_size = int(cache_size)

    # ground truth --------------------------------------------------------------------------

    @property
    def objects(self) -> tuple[WorldObject, ...]:
        return self.world.objects

    @property
    def categories(self) -> dict[int, str]:
        return self.world.categories

    @property
    def events(self) -> dict[str, float]:
        """Scheduled world events, sensor time in seconds."""
        return {"cone_moved_s": CONE_MOVE_AT_S}

    def stamp(self, index: int) -> float:
        return index / self.rate_hz

    def pose_at(self, t: float) -> Transform:
        """Scripted base_link pose in the map at sensor time ``t``."""
        keys = np.asarray(POSE_KEYFRAMES)
        x, y, yaw = (float(np.interp(t, keys[:, 0], keys[:, c])) for c in (1, 2, 3))
        return Transform.from_xy_yaw(x, y, yaw)

    # frames -------------------------------------------------------------------------------

    def frames(self) -> Iterator[SyntheticFrame]:
        for k in range(self.n_frames):
            yield self.frame(k)

    def _check(self, index: int) -> None:
        if not 0 <= index < self.n_frames:
            raise IndexError(f"frame {index} outside 0..{self.n_frames - 1}")

    def frame(self, index: int) -> SyntheticFrame:
        """Frame ``index`` (0 <= index < n_frames), generated once and kept in a small cache."""
        self._check(index)
        if index in self._cache:
            self._cache.move_to_end(index)
            return self._cache[index]
        frame = self._generate(index)
        self._cache[index] = frame
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return frame

    def instance_image(self, index: int) -> np.ndarray:
        """(H, W) int32 ground-truth instance ids of frame ``index`` (0: background); cheaper
        than ``frame`` when the frame is not cached (no shading, no LiDAR, no messages)."""
        self._check(index)
        if index in self._cache:
            return self._cache[index].instances
        t = self.stamp(index)
        base = self.pose_at(t).matrix()
        return self.camera.render(self.world.at(t), base, {}, with_rgb=False).instances

    def _generate(self, index: int) -> SyntheticFrame:
        t = self.stamp(index)
        pose = self.pose_at(t)
        base = pose.matrix()
        snapshot = self.world.at(t)
        colors = {o.instance_id: o.color_rgb for o in self.objects}
        view = self.camera.render(snapshot, base, colors)
        rng = np.random.default_rng([self.seed, index])
        returns = self.lidar.scan(snapshot, base, scan_index=index, rng=rng)
        cam = self.camera
        return SyntheticFrame(
            index=index,
            stamp=t,
            pose=Pose(stamp=t, frame_id="map", pose=pose),
            lidar=LidarScan(
                stamp=t,
                frame_id=self.lidar.frame_id,
                extrinsic=self.lidar.extrinsic,
                points=returns.points,
            ),
            depth=DepthImage(
                stamp=t,
                frame_id=cam.frame_id,
                intrinsics=cam.intrinsics,
                extrinsic=cam.extrinsic,
                depth_m=view.depth_m,
            ),
            rgb=RgbImage(
                stamp=t,
                frame_id=cam.frame_id,
                seq=index,
                intrinsics=cam.intrinsics,
                extrinsic=cam.extrinsic,
                image=view.rgb,
            ),
            instances=view.instances,
            lidar_instances=returns.instances,
        )

    def visible_pixels(self) -> dict[int, np.ndarray]:
        """Instance id -> (n_frames,) count of that object's pixels in every frame."""
        counts = {o.instance_id: np.zeros(self.n_frames, dtype=np.int64) for o in self.objects}
        for k in range(self.n_frames):
            ids = np.bincount(self.instance_image(k).ravel(), minlength=max(counts) + 1)
            for i in counts:
                counts[i][k] = ids[i]
        return counts

    # maps and scripts ---------------------------------------------------------------------

    def static_map(self, resolution_m: float = 0.05, margin_m: float = 0.5):
        """The room only (not the movable objects) as Nav2 costs: walls 254, inside free 0,
        outside the walls unknown 255. Returns (GridSpec, (height, width) uint8)."""
        room = self.world.room
        width = round((room.size_x_m + 2 * margin_m) / resolution_m)
        height = round((room.size_y_m + 2 * margin_m) / resolution_m)
        spec = GridSpec("map", resolution_m, -margin_m, -margin_m, width, height)
        rows, cols = np.mgrid[0:height, 0:width]
        x = spec.origin_x_m + (cols + 0.5) * resolution_m
        y = spec.origin_y_m + (rows + 0.5) * resolution_m
        costs = np.full(spec.shape, 255, dtype=np.uint8)
        costs[room.contains(np.stack([x.ravel(), y.ravel()], 1)).reshape(spec.shape)] = 0
        for wall in room.walls():
            lo = np.asarray(wall.center[:2]) - 0.5 * np.asarray(wall.size[:2])
            hi = np.asarray(wall.center[:2]) + 0.5 * np.asarray(wall.size[:2])
            costs[(x > lo[0]) & (x < hi[0]) & (y > lo[1]) & (y < hi[1])] = 254
        return spec, costs

    def vlm_script(self) -> dict[str, Any]:
        """The scripted VLM's answers: one every 5 s of sensor time, each naming the three
        NavPatch objects (confidence >= 0.65) and the box (0.5, below the threshold)."""
        proposals = [
            {
                "category": "traffic cone",
                "phrase": "orange traffic cone",
                "action": "EXTEND",
                "confidence": 0.92,
                "mode": "AROUND",
                "extent": "medium",
            },
            {
                "category": "curtain",
                "phrase": "hanging fabric curtain",
                "action": "REMOVE",
                "confidence": 0.86,
            },
            {
                "category": "floor cable",
                "phrase": "black cable on the floor",
                "action": "ADD",
                "confidence": 0.81,
            },
            {"category": "box", "phrase": "cardboard box", "action": "ADD", "confidence": 0.5},
        ]
        stamps = np.arange(0.0, self.duration_s + 1e-9, VLM_PERIOD_S)
        answers = [
            {
                "stamp": float(s),
                "latency_s": VLM_LATENCY_S,
                "proposals": [dict(p) for p in proposals],
            }
            for s in stamps
        ]
        return {"source": "synthetic", "seed": self.seed, "answers": answers}

    def write_vlm_script(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(yaml.safe_dump(self.vlm_script(), sort_keys=False))
        return path
