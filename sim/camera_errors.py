"""The RGB-D camera's physical errors (error models v2, ``camera`` in ``error_models.yaml``).

A true detection lands in the wrong place for reasons no detector controls; each is drawn here
from the caller's generator, so a seeded trial repeats:

* stereo depth noise, RMS ``k z^2`` with ``k = subpixel / (focal x baseline)`` (Intel's D4xx
  tuning guide: 1.4 cm at 2 m, 5.7 cm at 4 m for a D435's 848 px depth stream);
* invalid depth where stereo fails: scattered dropouts, the shadow beside a nearer edge (a
  pixel whose 3 x 3 neighbourhood holds a surface ``edge_jump_m`` nearer), dark surfaces;
* the camera mount off its calibrated extrinsic by a few tenths of a degree and millimetres,
  once per trial (the LiDAR points then project slightly off the masks);
* the image taken a few milliseconds before or after the pose it is stamped with, which at
  0.8 m/s or while turning moves the whole frame by millimetres to centimetres.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from navpatch.shared.schemas import Transform

from .error_models import CameraErrors, DepthPhysics


def depth_noise(z: np.ndarray, valid: np.ndarray, k: float, rng: np.random.Generator):
    """``z`` plus Gaussian noise of standard deviation ``k z^2`` where ``valid``."""
    return z + rng.normal(0.0, 1.0, z.shape) * (k * np.where(valid, z, 0.0) ** 2)


def stereo_invalid(
    z: np.ndarray,
    valid: np.ndarray,
    luminance: np.ndarray,
    physics: DepthPhysics,
    rng: np.random.Generator,
) -> np.ndarray:
    """Boolean (H, W) of the pixels stereo loses: in a nearer edge's shadow, on dark surfaces
    (each with its probability) and scattered dropouts (``invalid_fraction``)."""
    far = np.where(valid, z, 1e6).astype(np.float32)  # invalid pixels: never a nearer edge
    nearest = cv2.erode(far, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    shadow = valid & (far - nearest > physics.edge_jump_m)
    dark = valid & (luminance < physics.dark_luminance)
    draw = rng.random(z.shape)
    lost = draw < physics.invalid_fraction
    lost |= shadow & (draw < physics.edge_invalid_probability)
    lost |= dark & (rng.random(z.shape) < physics.dark_invalid_probability)
    return lost


def draw_mount_error(rng: np.random.Generator, errors: CameraErrors) -> np.ndarray:
    """4 x 4 transform from the calibrated optical frame to the true one: small rotations
    about each axis and a small translation, each Gaussian."""
    e = errors.extrinsic
    rx, ry, rz = np.radians(rng.normal(0.0, e.rotation_sigma_deg, 3))
    cx, sx, cy, sy, cz, sz = (math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry),
                              math.cos(rz), math.sin(rz))  # fmt: skip
    rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    m = np.eye(4)
    m[:3, :3] = rot_z @ rot_y @ rot_x
    m[:3, 3] = rng.normal(0.0, e.translation_sigma_m, 3)
    return m


def draw_time_offset_s(rng: np.random.Generator, errors: CameraErrors, bias_s: float) -> float:
    """One frame's offset (s) between its exposure and its stamp: the trial's bias plus jitter."""
    return bias_s + 1e-3 * errors.time_offset.jitter_sigma_ms * float(rng.standard_normal())


def pose_at_offset(
    pose: Transform, previous: tuple[float, Transform] | None, stamp: float, offset_s: float
) -> Transform:
    """The planar base pose ``offset_s`` before ``stamp`` (negative: after), extrapolated at
    the velocity between the ``previous`` (stamp, pose) and this one; ``pose`` itself when
    there is no previous frame or the robot stood still."""
    if previous is None or offset_s == 0.0:
        return pose
    t0, p0 = previous
    dt = stamp - t0
    if dt <= 0:
        return pose
    (x0, y0, _), (x1, y1, _) = p0.translation, pose.translation
    dyaw = math.remainder(pose.yaw - p0.yaw, math.tau)
    if x0 == x1 and y0 == y1 and dyaw == 0.0:
        return pose
    f = -offset_s / dt
    return Transform.from_xy_yaw(x1 + f * (x1 - x0), y1 + f * (y1 - y0), pose.yaw + f * dyaw)
