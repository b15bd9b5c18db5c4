"""The simulated camera, LiDAR and localizer, pinned to the physics the evaluation relies on.

The LiDAR at 0.6 m with its lowest beam 7 degrees down passes over a 2 cm cable at 2 m but sees a
cone and a curtain; the camera's depth sees the cable; the pinhole convention puts a box edge on
the column worked out by hand; the noise models have the spreads their docstrings state; a seeded
run repeats exactly and consecutive LiDAR scans cover different directions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from navpatch.shared.messages import DepthImage, LidarScan, RgbImage
from navpatch.shared.schemas import Transform
from navpatch.sim.layout import Layout, load_layout
from navpatch.sim.sensors import SimCamera, SimLidar, SimLocalizer
from navpatch.sim.world import SimWorld

CONE_PARTS = [
    {"shape": "cylinder", "size_m": [0.30, 0.30, 0.03]},
    {"shape": "cone", "size_m": [0.26, 0.26, 0.60], "z_m": 0.03, "top_diameter_m": 0.04},
]
CABLE, CONE, CURTAIN, CRATE = 0, 1, 2, 3
ROBOT = Transform.from_xy_yaw(4.8, 5.0, 0.0)  # LiDAR at x 5.0, camera at x 5.15, facing +x


def _obj(name, action, x, y, parts, color, yaw=0.0, **kw):
    return {
        "name": name,
        "category": name,
        "phrase": name,
        "action": action,
        "pose": {"x_m": x, "y_m": y, "yaw_deg": yaw},
        "color_rgb": color,
        "parts": parts,
        **kw,
    }


@pytest.fixture(scope="module")
def world() -> SimWorld:
    """A 10 x 10 m room; from the LiDAR at (5, 5, 0.6): a 2 cm cable across +x at 2 m, a cone
    3 m to the left (+y), a curtain 3 m to the right (-y), a crate 3 m behind (-x)."""
    cone_zone = {"kind": "disc", "center_m": [5.0, 8.0], "radius_m": 0.45}
    layout = Layout.model_validate(
        {
            "name": "sensors",
            "room": {"size_m": [10.0, 10.0]},
            "objects": [
                _obj(
                    "cable",
                    "ADD",
                    7.0,
                    5.0,
                    [{"size_m": [1.5, 0.03, 0.02]}],
                    [20, 20, 20],
                    yaw=90.0,
                ),
                _obj(
                    "cone",
                    "EXTEND",
                    5.0,
                    8.0,
                    CONE_PARTS,
                    [255, 105, 20],
                    mode="AROUND",
                    extent="small",
                    keepout=[cone_zone],
                ),
                _obj(
                    "curtain",
                    "REMOVE",
                    5.0,
                    2.0,
                    [{"size_m": [1.2, 0.03, 1.95], "z_m": 0.05}],
                    [120, 40, 60],
                ),
                _obj("crate", "ADD", 1.5, 5.0, [{"size_m": [0.6, 1.0, 0.5]}], [40, 160, 60]),
            ],
            "start": {"x_m": 1.0, "y_m": 1.0},
            "goal": {"x_m": 9.0, "y_m": 9.0},
        }
    )
    return SimWorld(layout)


def test_lidar_misses_the_cable_but_sees_cone_and_curtain(world):
    # the lowest beam is 0.6 - 2 tan(7 deg) = 0.35 m above the floor at the cable
    assert 0.6 - 2.0 * math.tan(math.radians(7.0)) > 0.3
    lidar = SimLidar(world)
    seen = set()
    for k in range(3):
        scan, labels = lidar.scan_labeled(ROBOT, k / lidar.rate_hz, np.random.default_rng(k))
        seen |= set(labels.tolist())
        cone_pts = scan.points[labels == CONE]
        assert len(cone_pts) >= 8  # the geometry stage's minimum cluster
        assert np.median(cone_pts[:, 1]) == pytest.approx(3.0 - 0.1, abs=0.06)  # sensor frame
    assert CABLE not in seen and {CONE, CURTAIN, CRATE} <= seen


def test_lidar_scan_message_and_pattern(world):
    lidar = SimLidar(world)
    scan = lidar.scan(ROBOT, 0.0, np.random.default_rng(0))
    assert isinstance(scan, LidarScan) and scan.frame_id == "lidar"
    assert scan.points.dtype == np.float32 and np.isfinite(scan.points).all()
    assert 5_000 < len(scan.points) <= 20_000  # rays above the walls leave an open room
    r = np.linalg.norm(scan.points, axis=1)
    assert r.min() >= lidar.min_range_m - 0.1 and r.max() <= lidar.max_range_m
    el = np.degrees(np.arcsin(scan.points[:, 2] / r))
    assert el.min() >= -7.5 and el.max() <= 52.5
    d0, d1 = lidar.directions(20000, 0), lidar.directions(20000, 1)
    np.testing.assert_allclose(np.linalg.norm(d0, axis=1), 1.0)
    nearest = np.abs(d1[:50, None, :] - d0[None, :, :]).sum(axis=2).min()  # a new pattern
    assert nearest > 1e-6
    again = lidar.scan(ROBOT, 0.0, np.random.default_rng(0))
    assert np.array_equal(again.points, scan.points)


def test_lidar_range_noise_has_the_stated_spread(world):
    lidar = SimLidar(world)
    pose = ROBOT.matrix() @ lidar.extrinsic.matrix()
    local = lidar.directions(lidar.n_rays, 3)
    truth = world.cast(pose[:3, 3], local @ pose[:3, :3].T).dist
    keep = np.isfinite(truth) & (truth >= lidar.min_range_m)
    scan = lidar.scan(ROBOT, 3 / lidar.rate_hz, np.random.default_rng(5))
    err = np.linalg.norm(scan.points, axis=1) - truth[keep]
    assert abs(err.mean()) < 0.002 and err.std() == pytest.approx(lidar.noise_sigma_m, rel=0.2)


@pytest.fixture(scope="module")
def frame(world):
    cam = SimCamera(world)
    return cam, *cam.capture(ROBOT, 1.0, np.random.default_rng(3))


def test_camera_messages_and_conventions(frame):
    cam, rgb, depth, instances = frame
    assert isinstance(rgb, RgbImage) and isinstance(depth, DepthImage)
    assert rgb.image.shape == (240, 424, 3) and depth.depth_m.shape == (240, 424)
    assert instances.dtype == np.int32 and instances.shape == (240, 424)
    k = cam.intrinsics
    assert (k.cx, k.cy) == (212.0, 120.0)
    assert k.fx == pytest.approx(212.0 / math.tan(math.radians(43.5)))
    # the cable spans y 4.25..5.75 at x 7.0 (z = 1.85 from the camera); its left end at
    # lateral X = -0.75 projects to u = fx X / z + cx: the first column holding it
    cols = np.flatnonzero((instances == CABLE + 1).any(axis=0))
    u_left = k.fx * -0.75 / (7.0 - 0.015 - 5.15) + k.cx
    assert cols.min() == pytest.approx(math.floor(u_left), abs=1)


def test_depth_sees_the_cable(frame):
    _, _, depth, instances = frame
    on_cable = instances == CABLE + 1
    assert on_cable.sum() >= 30
    z = depth.depth_m[on_cable]
    z = z[z > 0]
    assert np.median(z) == pytest.approx(7.0 - 5.15, abs=0.05)  # near face at x 6.985


def test_rgb_is_shaded_object_colour(frame, world):
    _, rgb, _, instances = frame
    cable = rgb.image[instances == CABLE + 1].astype(int)
    assert len(cable) and (cable <= 20).all()  # the cable's (20, 20, 20), only ever darkened
    walls = (instances == 0) & (rgb.image.sum(axis=2) < 3 * 220)  # not the open sky
    wall_rgb = np.asarray(world.layout.room.wall_rgb, float)
    px = rgb.image[walls & (np.arange(240) < 100)[:, None]].astype(float)  # above the floor
    ratio = px / wall_rgb  # colour x light: one light factor for all three channels
    assert np.ptp(ratio, axis=1).max() < 0.02 and ratio.min() > 0.2 and ratio.max() <= 1.0
    assert ratio.std() > 0.01  # the light varies with range and incidence


def test_lidar_forgets_the_low_box_up_close():
    """Mixed-B's 0.40 m box: the lowest beam is below its top from 2.5 m (0.29 m), above it
    from 0.8 m on to its far face (0.6 - 1.35 tan 7 deg = 0.43 m)."""
    world = SimWorld(load_layout("mixed_b"))
    box = next(i for i, o in enumerate(world.objects) if o.name == "low_box")
    lidar = SimLidar(world)
    for gap_m, seen in ((2.5, True), (0.8, False)):
        base_x = 9.0 - 0.25 - gap_m - lidar.mount_xyz[0]
        hits = 0
        for k in range(3):
            pose = Transform.from_xy_yaw(base_x, 2.2, 0.0)
            _, labels = lidar.scan_labeled(pose, k / 10, np.random.default_rng(k))
            hits += int((labels == box).sum())
        assert (hits > 0) == seen, gap_m


def test_depth_noise_grows_with_the_square_of_distance(world):
    """A wall square to the optical axis: every pixel's true z-depth is the same, so the spread
    of the depth image over it is the noise."""
    cam = SimCamera(world, invalid_fraction=0.01)
    for z_true in (3.0, 5.0):  # the camera is 0.35 m ahead of the base, the wall at x 10
        pose = Transform.from_xy_yaw(10.0 - 0.35 - z_true, 5.0, 0.0)
        _, depth, inst = cam.capture(pose, 0.0, np.random.default_rng(11))
        wall = depth.depth_m[40:100, 100:324]  # rows above the floor line, all wall
        valid = wall[wall > 0]
        assert (inst[40:100, 100:324] == 0).all()
        expected = cam.depth_noise_k * z_true**2
        assert valid.mean() == pytest.approx(z_true, abs=0.01)
        assert valid.std() == pytest.approx(expected, rel=0.2)
        assert 0.005 < 1 - valid.size / wall.size < 0.02  # the invalid pixels, seeded


def test_seeded_capture_repeats(world):
    a = SimCamera(world).capture(ROBOT, 2.0, np.random.default_rng(9), seq=4)
    b = SimCamera(world).capture(ROBOT, 2.0, np.random.default_rng(9), seq=4)
    assert np.array_equal(a[1].depth_m, b[1].depth_m) and np.array_equal(a[0].image, b[0].image)
    cam = SimCamera(world)
    assert a[0].seq == 4 and cam.capture(ROBOT, 2.0, np.random.default_rng(1))[0].seq == 0


def test_a_frame_from_the_same_pose_reuses_the_hits_with_fresh_noise(world):
    # a camera holding still: the second frame is what a fresh camera would give for the
    # same random stream (the reuse is exact), and its depth noise is not the first frame's
    rng, fresh_rng = np.random.default_rng(5), np.random.default_rng(5)
    cam, fresh = SimCamera(world), SimCamera(world)
    first = cam.capture(ROBOT, 1.0, rng)
    fresh.capture(ROBOT, 1.0, fresh_rng)
    again = cam.capture(ROBOT, 1.2, rng)
    other = SimCamera(world).capture(ROBOT, 1.2, fresh_rng)
    assert np.array_equal(again[0].image, other[0].image)
    assert np.array_equal(again[1].depth_m, other[1].depth_m)
    assert np.array_equal(again[2], other[2])
    assert not np.array_equal(again[1].depth_m, first[1].depth_m)
    moved = Transform.from_xy_yaw(4.8, 5.0, 0.1)
    assert not np.array_equal(cam.capture(moved, 1.4, rng)[2], again[2])  # a new pose is cast


def test_unlit_rgb_is_the_flat_geom_colour(world, frame):
    _, lit, _, instances = frame
    flat, _, same = SimCamera(world, shade=False).capture(ROBOT, 1.0, np.random.default_rng(3))
    assert np.array_equal(same, instances)
    assert (flat.image[instances == CABLE + 1] == 20).all()  # the cable's (20, 20, 20), unlit
    assert flat.image.shape == lit.image.shape and flat.image.dtype == np.uint8


def test_localizer_noise():
    loc = SimLocalizer()
    rng = np.random.default_rng(2)
    poses = [loc.pose(ROBOT, 0.0, rng).pose for _ in range(2000)]
    xy = np.array([p.translation[:2] for p in poses]) - (4.8, 5.0)
    yaw = np.array([p.yaw for p in poses])
    assert xy.std(axis=0) == pytest.approx([loc.sigma_xy_m] * 2, rel=0.1)
    assert yaw.std() == pytest.approx(loc.sigma_yaw_rad, rel=0.1)
