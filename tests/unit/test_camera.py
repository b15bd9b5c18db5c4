"""The shared pinhole model: intrinsics from the field of view, pixel-centre rays, the mount, and
the two simulated cameras built on it."""

import numpy as np
import pytest

from navpatch.shared.camera import PinholeCamera, intrinsics_from_fov, level_mount, pixel_rays
from navpatch.sim.sensors import SimCamera
from navpatch.synthetic.sensors import Camera


def test_d435_like_intrinsics_by_hand():
    k = intrinsics_from_fov(424, 240, 87.0, 58.0)
    # fx = 212 / tan(43.5 deg) = 212 / 0.94896 = 223.40; fy = 120 / tan(29 deg) = 216.49
    assert k.fx == pytest.approx(223.40, abs=0.01)
    assert k.fy == pytest.approx(216.49, abs=0.01)
    assert (k.cx, k.cy) == (212.0, 120.0)


def test_rays_pass_through_pixel_centres():
    k = intrinsics_from_fov(4, 2, 90.0, 90.0)  # fx = 2, fy = 1, cx = 2, cy = 1
    rays = pixel_rays(k)
    assert rays.shape == (8, 3)
    # pixel (c=0, r=0): u = 0.5 -> x = (0.5 - 2) / 2 = -0.75; v = 0.5 -> y = (0.5 - 1) / 1 = -0.5
    np.testing.assert_allclose(rays[0], [-0.75, -0.5, 1.0])
    np.testing.assert_allclose(rays[-1], [0.75, 0.5, 1.0])  # pixel (3, 1), the mirror image


def test_level_mount_looks_along_base_x():
    m = level_mount((0.35, 0.0, 0.45)).matrix()
    np.testing.assert_allclose(m[:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # optical z -> +x
    np.testing.assert_allclose(m[:3, :3] @ [0, 1, 0], [0, 0, -1], atol=1e-12)  # optical y -> down
    np.testing.assert_allclose(m[:3, 3], [0.35, 0.0, 0.45])


def test_both_simulated_cameras_are_the_shared_pinhole():
    model = PinholeCamera()
    synthetic, sim = Camera(), SimCamera(world=None)
    assert isinstance(synthetic, PinholeCamera) and sim.pinhole == model
    assert synthetic.intrinsics == sim.intrinsics == model.intrinsics
    assert synthetic.extrinsic == sim.extrinsic == model.extrinsic
    # the synthetic caster's float32 rays round the shared float64 ones
    np.testing.assert_array_equal(synthetic._rays, model.rays.T.astype(np.float32))
    assert not model.rays.flags.writeable and not model.ray_norms.flags.writeable


def test_pose_in_map_composes_base_and_mount():
    cam = PinholeCamera(mount_xyz=(0.35, 0.0, 0.45))
    base = np.eye(4)
    base[:3, 3] = (2.0, 1.0, 0.0)  # robot at (2, 1) facing +x: the camera 0.35 m ahead, 0.45 up
    np.testing.assert_allclose(cam.pose_in_map(base)[:3, 3], [2.35, 1.0, 0.45])
    shifted = cam.extrinsic.matrix().copy()
    shifted[0, 3] += 0.01  # a mount 1 cm off its calibration
    np.testing.assert_allclose(cam.pose_in_map(base, shifted)[:3, 3], [2.36, 1.0, 0.45])
