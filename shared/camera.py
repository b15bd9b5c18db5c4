"""The pinhole camera model every simulated camera and the geometry stage agree on.

Optical frame: z forward, x right, y down. Pixel (c, r) spans u in [c, c+1), v in [r, r+1), so a
ray through its centre has u = c + 0.5; the optical axis passes through the image centre
(cx = W/2, cy = H/2). A level camera looking along the robot's +x has the optical-to-base
rotation ``OPTICAL_IN_BASE``. ``PinholeCamera`` is the one camera both simulated worlds render
through (the synthetic scenario's ray caster and the MuJoCo simulator's): size, fields of view,
mount and what follows from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .schemas import Intrinsics, Transform

OPTICAL_IN_BASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation of a level, forward-looking optical frame (z fwd, x right, y down) into base_link."""


def intrinsics_from_fov(width: int, height: int, hfov_deg: float, vfov_deg: float) -> Intrinsics:
    """Intrinsics of an image of ``width`` x ``height`` with the given fields of view."""
    return Intrinsics(
        fx=(width / 2) / math.tan(math.radians(hfov_deg) / 2),
        fy=(height / 2) / math.tan(math.radians(vfov_deg) / 2),
        cx=width / 2,
        cy=height / 2,
        width=width,
        height=height,
    )


def level_mount(mount_xyz: tuple[float, float, float]) -> Transform:
    """Pose in base_link of a level, forward-looking optical frame mounted at ``mount_xyz``."""
    m = np.eye(4)
    m[:3, :3] = OPTICAL_IN_BASE
    m[:3, 3] = mount_xyz
    return Transform.from_matrix(m)


def pixel_rays(k: Intrinsics) -> np.ndarray:
    """(H*W, 3) optical-frame rays (x/z, y/z, 1) through the pixel centres, row-major: a ray's
    parameter along it is the z-depth."""
    v, u = np.mgrid[0 : k.height, 0 : k.width].astype(np.float64)
    x, y = (u + 0.5 - k.cx) / k.fx, (v + 0.5 - k.cy) / k.fy
    return np.stack([x.ravel(), y.ravel(), np.ones(x.size)], axis=1)


@dataclass(frozen=True)
class PinholeCamera:
    """A level, forward-looking pinhole camera on the robot (D435-like colour stream by default:
    424 x 240, 87 x 58 degrees, at the robot front). Its arrays are computed once and read-only.
    """

    width: int = 424
    height: int = 240
    hfov_deg: float = 87.0
    vfov_deg: float = 58.0
    mount_xyz: tuple[float, float, float] = (0.35, 0.0, 0.45)
    frame_id: str = "camera_color_optical_frame"

    @cached_property
    def intrinsics(self) -> Intrinsics:
        return intrinsics_from_fov(self.width, self.height, self.hfov_deg, self.vfov_deg)

    @cached_property
    def extrinsic(self) -> Transform:
        """Optical frame pose in base_link."""
        return level_mount(self.mount_xyz)

    @cached_property
    def rays(self) -> np.ndarray:
        """(H*W, 3) float64 optical-frame rays (x/z, y/z, 1) through the pixel centres,
        row-major: a ray's parameter is its z-depth."""
        return _read_only(pixel_rays(self.intrinsics))

    @cached_property
    def ray_norms(self) -> np.ndarray:
        """(H*W,) length of each ray: range = z-depth x norm (a rotation keeps it)."""
        return _read_only(np.sqrt(np.einsum("ij,ij->i", self.rays, self.rays)))

    def pose_in_map(self, base_in_map: np.ndarray, mount: np.ndarray | None = None) -> np.ndarray:
        """4x4 optical frame pose in the map of a robot at ``base_in_map`` (4x4); ``mount``: the
        optical frame in base_link when it is off the calibrated ``extrinsic``."""
        return base_in_map @ (self.extrinsic.matrix() if mount is None else mount)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a
