"""Synthetic sensors: a D435-like RGB-D camera and a MID-360-like LiDAR, both ray casters.

The camera casts one ray per pixel through the shared pinhole model (``shared.camera``: optical
frame z forward, x right, y down; ``u = fx x / z + cx``) and returns aligned z-depth (float32
metres, 0 where invalid), the instance id image and a shaded RGB image. The LiDAR casts a fixed
number of rays in a band from 7 degrees below to 52 degrees above horizontal, all around; its
lowest beam is what makes a 2 cm floor cable invisible to it at any useful range, the physics
NavPatch relies on. The pattern is a golden-angle spiral, uniform over the band's solid angle,
turned by an irrational angle every scan so that consecutive scans cover different directions, as a
non-repetitive scanner does. Both sensors take the robot's base pose in the map as a 4x4 matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from navpatch.shared.camera import PinholeCamera
from navpatch.shared.schemas import Transform

from .world import ROOM, Snapshot

GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))
"""Azimuth step of the spiral pattern (radians); successive rays never line up."""


FLOOR_RGB = (128, 126, 120)
WALL_RGB = (196, 188, 170)
MISS_RGB = (228, 228, 232)


@dataclass(frozen=True)
class CameraView:
    """One camera frame: aligned depth, instance ids and colour, all (H, W)."""

    depth_m: np.ndarray
    instances: np.ndarray
    rgb: np.ndarray


@dataclass(frozen=True)
class Camera(PinholeCamera):
    """The shared D435-like pinhole camera (``PinholeCamera``: 424 x 240, level at the robot
    front) as the synthetic world's ray caster, with depth cut at ``max_depth_m``."""

    max_depth_m: float = 6.0

    @cached_property
    def _rays(self) -> np.ndarray:
        """(3, H*W) float32 ``rays``, rows of components: this caster works in float32 (the
        simulator's in float64), so its directions and norms are its own roundings."""
        return np.ascontiguousarray(self.rays.T, dtype=np.float32)

    @cached_property
    def _ray_norms(self) -> np.ndarray:
        return np.sqrt((self._rays.astype(np.float64) ** 2).sum(axis=0)).astype(np.float32)

    def render(
        self,
        snapshot: Snapshot,
        base_in_map: np.ndarray,
        colors: dict[int, tuple[int, int, int]],
        with_rgb: bool = True,
    ) -> CameraView:
        """Depth, instances and RGB seen from the robot pose ``base_in_map`` (4x4).

        ``colors`` maps instance id -> RGB of each object; floor and walls are plain. Without
        ``with_rgb`` the colour image is all zeros (ground-truth lookups skip the shading).
        """
        cam = self.pose_in_map(base_in_map)
        origin = cam[:3, 3].astype(np.float32)
        dirs = (cam[:3, :3].astype(np.float32) @ self._rays).T  # (N, 3) view of (3, N) rows
        hits = snapshot.cast(origin, dirs, self._ray_norms)
        depth = np.where(hits.hit & (hits.t <= self.max_depth_m), hits.t, 0.0)
        if with_rgb:
            rgb = self._shade(snapshot, origin, dirs, hits, colors)
        else:
            rgb = np.zeros((len(hits.t), 3), dtype=np.uint8)
        shape = (self.height, self.width)
        return CameraView(
            depth_m=depth.astype(np.float32).reshape(shape),
            instances=hits.instance.reshape(shape),
            rgb=rgb.reshape(*shape, 3),
        )

    def _shade(self, snapshot, origin, dirs, hits, colors) -> np.ndarray:
        """Flat colours, Lambert-like shading by the normal and a gentle darkening with range."""
        objects = [colors.get(int(i), (200, 0, 200)) for i in snapshot.ids[2:]]
        palette = np.asarray([FLOOR_RGB, WALL_RGB, *objects, MISS_RGB], dtype=np.float32)
        prim = np.where(hits.hit, hits.prim, len(palette) - 1)
        norm = self._ray_norms
        d = dirs.T  # (3, N) rows
        cos_in = np.abs(d[2]) / norm  # the floor's normal is z
        walls = np.flatnonzero(prim == ROOM)
        if walls.size:
            # inner wall faces: Room.normals' rule (nearest face) on component rows, far faster
            room, tw = snapshot.room, hits.t[walls]
            px, py = origin[0] + tw * d[0, walls], origin[1] + tw * d[1, walls]
            on_x = np.minimum(px, room.size_x_m - px) < np.minimum(py, room.size_y_m - py)
            along = np.where(on_x, np.abs(d[0, walls]), np.abs(d[1, walls])) / norm[walls]
            cos_in[walls] = 0.6 + 0.4 * along
        rest = np.flatnonzero(hits.prim >= 2)
        if rest.size:
            points = origin + hits.t[rest, None] * dirs[rest]
            normals = snapshot.normals(points, hits.prim[rest]).astype(np.float32)
            cos_in[rest] = np.abs(np.einsum("ij,ij->i", normals, dirs[rest])) / norm[rest]
        light = (0.45 + 0.55 * cos_in) / (1.0 + 0.04 * np.where(hits.hit, hits.t * norm, 0.0))
        light[~hits.hit] = 1.0  # light <= 1, so the colours stay within 0..255
        return (palette.take(prim, axis=0) * light[:, None]).astype(np.uint8)


@dataclass(frozen=True)
class LidarReturns:
    """Points of one scan in the LiDAR frame and the instance id each one hit."""

    points: np.ndarray
    instances: np.ndarray


@dataclass(frozen=True)
class Lidar:
    """A 360 x 59 degree LiDAR mounted level on top of the robot (MID-360-like)."""

    n_rays: int = 4000
    fov_down_deg: float = -7.0
    fov_up_deg: float = 52.0
    max_range_m: float = 20.0
    min_range_m: float = 0.1
    noise_sigma_m: float = 0.01
    mount_xyz: tuple[float, float, float] = (0.2, 0.0, 0.6)
    rotate_pattern: bool = True
    frame_id: str = "lidar"

    @cached_property
    def extrinsic(self) -> Transform:
        """LiDAR frame pose in base_link (axes parallel to base_link)."""
        return Transform(translation=self.mount_xyz)

    def directions(self, scan_index: int = 0) -> np.ndarray:
        """(N, 3) unit ray directions in the LiDAR frame for scan ``scan_index``."""
        i = np.arange(self.n_rays, dtype=np.float64)
        lo, hi = math.sin(math.radians(self.fov_down_deg)), math.sin(math.radians(self.fov_up_deg))
        sin_el = lo + (i + 0.5) / self.n_rays * (hi - lo)
        turn = scan_index * GOLDEN_ANGLE * 0.5 if self.rotate_pattern else 0.0
        az = i * GOLDEN_ANGLE + turn
        cos_el = np.sqrt(1.0 - sin_el**2)
        return np.stack([cos_el * np.cos(az), cos_el * np.sin(az), sin_el], axis=1)

    def scan(
        self,
        snapshot: Snapshot,
        base_in_map: np.ndarray,
        scan_index: int = 0,
        rng: np.random.Generator | None = None,
    ) -> LidarReturns:
        """Cast the scan's rays; keep returns within range, with Gaussian range noise."""
        pose = base_in_map @ self.extrinsic.matrix()
        local = self.directions(scan_index)
        hits = snapshot.cast(pose[:3, 3], local @ pose[:3, :3].T)
        rng_m = hits.t
        if rng is not None and self.noise_sigma_m > 0:
            rng_m = rng_m + rng.normal(0.0, self.noise_sigma_m, size=rng_m.shape)
        keep = hits.hit & (hits.t >= self.min_range_m) & (hits.t <= self.max_range_m)
        points = local[keep] * rng_m[keep, None]
        return LidarReturns(points=points.astype(np.float32), instances=hits.instance[keep])
