"""The pinhole camera model every simulated camera and the geometry stage agree on.

Optical frame: z forward, x right, y down. Pixel (c, r) spans u in [c, c+1), v in [r, r+1), so a
ray through its centre has u = c + 0.5; the optical axis passes through the image centre
(cx = W/2, cy = H/2). A level camera looking along the robot's +x has the optical-to-base
rotation ``OPTICAL_IN_BASE``.
"""

from __future__ import annotations

import math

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
