"""Simulated sensors that cast through ``SimWorld``: a D435-like RGB-D camera, a MID-360-like
LiDAR and a localizer with small pose noise.

The camera is the synthetic world's (``shared.camera.PinholeCamera``): optical frame z forward, x
right, y down; pixel (c, r) spans u in [c, c+1), so its ray goes through u = c + 0.5;
cx = W/2, cy = H/2; depth is z-depth in float32 metres, 0 where invalid. It casts in float64 (the
synthetic caster in float32) and cuts depth at 10 m (the synthetic one at 6 m). It sits level at
the robot front (0.35, 0, 0.45) m, the LiDAR level on top at (0.2, 0, 0.6) m with beams from 7
degrees below to 52 degrees above horizontal, all around. That lowest beam is the physics SPEC asks
to keep: at distance d it passes 0.6 - d tan(7 deg) above the floor, so a 2 cm cable is never seen
by the LiDAR, while the camera's depth sees it.

Noise models (all drawn from the caller's ``rng``, so a seeded run repeats exactly):
* depth: Gaussian, sigma = ``depth_noise_k`` z^2, k = 0.005 /m by default, i.e. 2 cm (1 %) at
  2 m, the low end of a D435's 1-2 % at 2 m; plus a fraction of pixels dropped to 0 (invalid);
* LiDAR: Gaussian range noise, 2 cm (the MID-360's stated 1-sigma range precision);
* pose: Gaussian in x, y (2 cm) and yaw (0.5 degree) on the true base pose.
RGB is rendered from the hits: the geom's colour, Lambert shading by the hit normal (a light at
the camera plus one from above) and a gentle darkening with range, so that a real detector and a
VLM can be fed the same frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from navpatch.shared.camera import PinholeCamera
from navpatch.shared.messages import DepthImage, LidarScan, Pose, RgbImage
from navpatch.shared.schemas import Intrinsics, Transform
from navpatch.synthetic.sensors import GOLDEN_ANGLE

from .camera_errors import (
    depth_noise,
    draw_mount_error,
    draw_time_offset_s,
    pose_at_offset,
    stereo_invalid,
)
from .error_models import CameraErrors
from .world import SimWorld

MISS_RGB = (228, 228, 232)
"""Colour of a camera ray that hits nothing (above the walls of a room without a ceiling)."""
PHI = (math.sqrt(5.0) - 1.0) / 2.0
PINHOLE = PinholeCamera()
"""The default camera, one instance: its rays are computed once for every trial of a process."""


@dataclass(eq=False)
class SimCamera:
    """A level RGB-D camera (D435-like: 87 x 58 degrees, 424 x 240, about 6 Hz).

    The scene is static, so a frame taken from the pose of the previous one reuses its ray hits
    (a robot holding still); the depth noise is drawn afresh for every frame."""

    world: SimWorld
    pinhole: PinholeCamera = PINHOLE
    """Size, fields of view and mount: the synthetic world's camera (``shared.camera``)."""
    min_depth_m: float = 0.17
    max_depth_m: float = 10.0
    depth_noise_k: float = 0.005
    invalid_fraction: float = 0.005
    rate_hz: float = 6.0
    _seq: int = field(default=0, init=False, repr=False)
    shade: bool = True
    """False: RGB in flat geom colours, unlit (for runs whose detector reads the ray-hit ids,
    not the pixels: about 6 ms a frame less)."""
    _last_cast: tuple | None = field(default=None, init=False, repr=False)
    errors: CameraErrors | None = None
    """Error models v2 (``camera_errors``): physical depth noise and invalid pixels, a mount
    error and an image/pose time offset drawn from the first capture's generator; None: the
    ideal camera above (``depth_noise_k``, ``invalid_fraction``), exact mount and stamps."""
    _mount_error: np.ndarray | None = field(default=None, init=False, repr=False)
    _bias_s: float = field(default=0.0, init=False, repr=False)
    _previous: tuple | None = field(default=None, init=False, repr=False)

    @property
    def intrinsics(self) -> Intrinsics:
        return self.pinhole.intrinsics

    @property
    def extrinsic(self) -> Transform:
        """Optical frame pose in base_link."""
        return self.pinhole.extrinsic

    def capture(
        self, robot_pose: Transform, stamp: float, rng: np.random.Generator, seq: int | None = None
    ) -> tuple[RgbImage, DepthImage, np.ndarray]:
        """RGB, noisy depth and the instance image (H, W) int32 (object index + 1, 0 for floor,
        walls, plain obstacles and misses) seen from the base pose ``robot_pose`` in the map."""
        mount = self.extrinsic.matrix()
        if self.errors is not None:
            robot_pose, mount = self._physical(robot_pose, stamp, rng)
        cam = self.pinhole.pose_in_map(robot_pose.matrix(), mount)
        cached = self._last_cast
        if cached is not None and np.array_equal(cached[0], cam):
            _, dirs, hits, rgb = cached  # the scene is static: the same pose sees the same hits
        else:
            dirs = rotate(self.pinhole.rays, cam[:3, :3])
            hits = self.world.cast(cam[:3, 3], dirs, with_normals=self.shade, cutoff_m=100.0)
            rgb = None
        z = hits.dist
        valid = hits.hit & (z >= self.min_depth_m) & (z <= self.max_depth_m)
        shape = (self.pinhole.height, self.pinhole.width)
        if self.errors is None:
            noisy = depth_noise(z, valid, self.depth_noise_k, rng)
            valid &= rng.random(z.shape) >= self.invalid_fraction
        else:
            physics = self.errors.depth
            noisy = depth_noise(z, valid, physics.noise_k, rng)
            lum = self._luminance[hits.geom_id]
            lost = stereo_invalid(
                z.reshape(shape), valid.reshape(shape), lum.reshape(shape), physics, rng
            )
            valid &= ~lost.reshape(-1)
        depth = np.where(valid, noisy, 0.0).astype(np.float32).reshape(shape)
        if rgb is None:
            rgb = (self._shade(hits, dirs) if self.shade else self._flat(hits)).reshape(*shape, 3)
        self._last_cast = (cam, dirs, hits, rgb)
        instances = (hits.object_index + 1).astype(np.int32).reshape(shape)
        if seq is None:
            seq, self._seq = self._seq, self._seq + 1
        common = dict(stamp=stamp, frame_id=self.pinhole.frame_id, intrinsics=self.intrinsics)
        return (
            RgbImage(**common, seq=seq, extrinsic=self.extrinsic, image=rgb),
            DepthImage(**common, extrinsic=self.extrinsic, depth_m=depth),
            instances,
        )

    def _physical(self, robot_pose: Transform, stamp: float, rng: np.random.Generator):
        """(pose the image was really taken from, true mount) under ``errors``: the mount error
        and the clock bias are drawn at the first capture, the jitter at every one."""
        if self._mount_error is None:
            self._mount_error = draw_mount_error(rng, self.errors)
            self._bias_s = 1e-3 * self.errors.time_offset.bias_sigma_ms * float(rng.normal())
        offset = draw_time_offset_s(rng, self.errors, self._bias_s)
        taken = pose_at_offset(robot_pose, self._previous, stamp, offset)
        self._previous = (stamp, robot_pose)
        return taken, self.extrinsic.matrix() @ self._mount_error

    @cached_property
    def _palette(self) -> np.ndarray:
        """Geom colours, then the colour of a miss (geom -1 indexes the last row)."""
        return np.vstack([self.world.geom_rgb, np.asarray(MISS_RGB, np.float32)])

    @cached_property
    def _flat_palette(self) -> np.ndarray:
        return np.rint(self._palette).astype(np.uint8)

    @cached_property
    def _luminance(self) -> np.ndarray:
        """Luma (0-255) of each geom colour, the stereo camera's dark-surface test (per geom,
        once, instead of per pixel every frame)."""
        return self._flat_palette.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)

    def _flat(self, hits) -> np.ndarray:
        """Each pixel in its geom's colour, without light."""
        return self._flat_palette[hits.geom_id]

    def _shade(self, hits, dirs: np.ndarray) -> np.ndarray:
        """Geom colour x (ambient + headlight Lambert + overhead Lambert) / (1 + 0.03 range)."""
        norm = self.pinhole.ray_norms
        cos_head = np.abs(np.einsum("ij,ij->i", hits.normal, dirs)) / norm
        overhead = np.clip(hits.normal[:, 2], 0.0, 1.0)
        rng_m = np.where(hits.hit, hits.dist * norm, 0.0)
        light = (0.30 + 0.55 * cos_head + 0.15 * overhead) / (1.0 + 0.03 * rng_m)
        colour = self._palette[hits.geom_id]  # geom -1 (a miss) takes the last row
        light[~hits.hit] = 1.0
        return np.clip(colour * light[:, None], 0, 255).astype(np.uint8)


@dataclass(eq=False)
class SimLidar:
    """A 360 x 59 degree LiDAR (MID-360-like: 10 Hz, about 20k points a scan, 40 m)."""

    world: SimWorld
    n_rays: int = 20000
    fov_down_deg: float = -7.0
    fov_up_deg: float = 52.0
    min_range_m: float = 0.1
    max_range_m: float = 40.0
    noise_sigma_m: float = 0.02
    mount_xyz: tuple[float, float, float] = (0.2, 0.0, 0.6)
    rate_hz: float = 10.0
    frame_id: str = "lidar"

    @cached_property
    def extrinsic(self) -> Transform:
        """LiDAR frame pose in base_link (axes parallel to base_link)."""
        return Transform(translation=self.mount_xyz)

    def directions(self, n_rays: int, scan_index: int) -> np.ndarray:
        """(N, 3) unit directions in the LiDAR frame: a golden-angle spiral, uniform over the
        band's solid angle, turned in azimuth and shifted in elevation by irrational steps each
        scan, so consecutive scans cover different directions (a non-repetitive pattern)."""
        i = np.arange(n_rays, dtype=np.float64)
        lo, hi = math.sin(math.radians(self.fov_down_deg)), math.sin(math.radians(self.fov_up_deg))
        phase = (scan_index * PHI) % 1.0
        sin_el = lo + (i + phase) / n_rays * (hi - lo)
        az = i * GOLDEN_ANGLE + scan_index * GOLDEN_ANGLE * 0.5
        cos_el = np.sqrt(1.0 - sin_el**2)
        return np.stack([cos_el * np.cos(az), cos_el * np.sin(az), sin_el], axis=1)

    def scan(
        self,
        robot_pose: Transform,
        stamp: float,
        rng: np.random.Generator,
        n_rays: int | None = None,
    ) -> LidarScan:
        """One sweep from the base pose ``robot_pose``: points in the LiDAR frame."""
        return self.scan_labeled(robot_pose, stamp, rng, n_rays)[0]

    def scan_labeled(
        self,
        robot_pose: Transform,
        stamp: float,
        rng: np.random.Generator,
        n_rays: int | None = None,
    ) -> tuple[LidarScan, np.ndarray]:
        """``scan`` and the object index each point hit (-1 for floor, walls, obstacles). The
        pattern's turn comes from the stamp (scan index = stamp x rate), so it repeats exactly."""
        pose = robot_pose.matrix() @ self.extrinsic.matrix()
        local = self.directions(n_rays or self.n_rays, round(stamp * self.rate_hz))
        hits = self.world.cast(pose[:3, 3], rotate(local, pose[:3, :3]), cutoff_m=self.max_range_m)
        keep = hits.hit & (hits.dist >= self.min_range_m) & (hits.dist <= self.max_range_m)
        rng_m = hits.dist[keep] + rng.normal(0.0, self.noise_sigma_m, int(keep.sum()))
        points = (local[keep] * rng_m[:, None]).astype(np.float32)
        scan = LidarScan(
            stamp=stamp, frame_id=self.frame_id, extrinsic=self.extrinsic, points=points
        )
        return scan, hits.object_index[keep]


def rotate(vectors: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """(N, 3) ``vectors @ rotation.T``, one column at a time without BLAS: a threaded BLAS on a
    shared machine turns this 1 ms product on 100k rays into tens of milliseconds now and then."""
    out = np.empty(vectors.shape, dtype=np.float64)
    x, y, z = (np.ascontiguousarray(vectors[:, k]) for k in range(3))
    for i in range(3):
        col = out[:, i]
        np.multiply(x, rotation[i, 0], out=col)
        col += y * rotation[i, 1]
        col += z * rotation[i, 2]
    return out


@dataclass(frozen=True)
class SimLocalizer:
    """The robot's localization: the true base pose with small Gaussian noise."""

    sigma_xy_m: float = 0.02
    sigma_yaw_rad: float = math.radians(0.5)
    frame_id: str = "map"

    def pose(self, true_pose: Transform, stamp: float, rng: np.random.Generator) -> Pose:
        x, y, z = true_pose.translation
        dx, dy = rng.normal(0.0, self.sigma_xy_m, 2)
        yaw = true_pose.yaw + rng.normal(0.0, self.sigma_yaw_rad)
        noisy = Transform.from_xy_yaw(x + dx, y + dy, yaw, z)
        return Pose(stamp=stamp, frame_id=self.frame_id, pose=noisy)
