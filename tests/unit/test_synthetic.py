"""The synthetic world, sensors and scenario, pinned to hand-computed geometry.

Over 300 lines because each sensor and ray cast is pinned to hand-computed geometry.

Ray casting is checked against hits worked out by hand (a box face, a miss, the floor seen from a
known height and angle, a cylinder, a turned box); the sensors against the physics the paper
relies on (the LiDAR's lowest beam passes over a 2 cm cable that depth sees); the scenario against
the timeline it promises the pipeline (every object visible for a stretch, the cone moved on
schedule, the cable gone for longer than the 20 s lifetime before the end).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from navpatch.shared.codec import decode, encode
from navpatch.shared.messages import DepthImage, LidarScan, Pose, RgbImage
from navpatch.shared.schemas import Action
from navpatch.synthetic.scenario import (
    CABLE_ID,
    CONE_ID,
    CONE_MOVE_AT_S,
    CURTAIN_ID,
    SyntheticScenario,
    build_world,
)
from navpatch.synthetic.sensors import Camera, Lidar
from navpatch.synthetic.shapes import Box, Cylinder
from navpatch.synthetic.world import FLOOR, ROOM, Move, Room, World, WorldObject

BORDER_PX = 8  # SPEC's image-border band


def _world(*objects: WorldObject) -> World:
    return World(room=Room(size_x_m=10.0, size_y_m=10.0, wall_height_m=2.5), objects=objects)


def _obj(instance_id: int, shape, **kw) -> WorldObject:
    return WorldObject(instance_id, f"thing{instance_id}", "a thing", shape, (1, 2, 3), **kw)


def _cast(world: World, origin, dirs, t: float = 0.0):
    return world.at(t).cast(np.asarray(origin, float), np.asarray(dirs, float).reshape(-1, 3))


@pytest.fixture(scope="module")
def scenario() -> SyntheticScenario:
    return SyntheticScenario(seed=0)


@pytest.fixture(scope="module")
def visible(scenario) -> dict[int, np.ndarray]:
    return scenario.visible_pixels()


# world: ray casting ---------------------------------------------------------------------------


def test_ray_straight_at_a_box_face_hits_at_the_face():
    world = _world(_obj(7, Box(center=(5.0, 5.0, 0.5), size=(1.0, 1.0, 1.0))))
    hits = _cast(world, (2.0, 5.0, 0.5), [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    # face at x = 4.5, 2.5 m away; a direction twice as long halves the ray parameter
    np.testing.assert_allclose(hits.t, [2.5, 1.25])
    assert hits.instance.tolist() == [7, 7]


def test_ray_passing_beside_a_box_goes_on_to_the_wall_and_one_upward_misses():
    world = _world(_obj(7, Box(center=(5.0, 5.0, 0.5), size=(1.0, 1.0, 1.0))))
    hits = _cast(world, (2.0, 5.6, 0.5), [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert hits.t[0] == pytest.approx(8.0)  # the wall at x = 10
    assert hits.prim[0] == ROOM and hits.instance[0] == 0
    assert hits.prim[1] == -1 and np.isinf(hits.t[1]) and hits.instance[1] == 0


def test_floor_at_the_range_given_by_height_and_angle():
    down = math.radians(7.0)
    hits = _cast(_world(), (1.0, 5.0, 0.6), [math.cos(down), 0.0, -math.sin(down)])
    assert hits.prim[0] == FLOOR and hits.instance[0] == 0
    assert hits.t[0] == pytest.approx(0.6 / math.sin(down))  # 4.923 m
    assert 1.0 + hits.t[0] * math.cos(down) == pytest.approx(1.0 + 0.6 / math.tan(down))


def test_cylinder_side_and_top_cap():
    world = _world(_obj(3, Cylinder(center_xy=(5.0, 5.0), radius=0.15, z0=0.0, z1=0.5)))
    side = _cast(world, (2.0, 5.0, 0.25), [1.0, 0.0, 0.0])
    assert side.t[0] == pytest.approx(2.85) and side.instance[0] == 3
    top = _cast(world, (5.05, 5.0, 2.0), [0.0, 0.0, -1.0])
    assert top.t[0] == pytest.approx(1.5) and top.instance[0] == 3
    beside = _cast(world, (2.0, 5.2, 0.25), [1.0, 0.0, 0.0])
    assert beside.instance[0] == 0


def test_turned_box_is_hit_along_its_turned_extent():
    # a 1.2 m x 0.03 m cable turned by 90 degrees lies along y
    cable = Box(center=(5.0, 5.0, 0.01), size=(1.2, 0.03, 0.02), yaw=math.pi / 2)
    world = _world(_obj(4, cable))
    hits = _cast(world, [[4.0, 5.5, 0.01], [4.0, 5.7, 0.01]], [[1.0, 0, 0], [1.0, 0, 0]])
    assert hits.instance.tolist() == [4, 0]
    assert hits.t[0] == pytest.approx(1.0 - 0.015)
    np.testing.assert_allclose(cable.footprint()[:, 1].min(), 4.4)


def test_objects_move_and_disappear_on_schedule():
    cone = _obj(
        1,
        Cylinder(center_xy=(5.0, 5.0), radius=0.15, z0=0.0, z1=0.5),
        moves=(Move(10.0, 0.0, 0.45),),
        removed_at_s=20.0,
    )
    world = _world(cone)
    ray = ((2.0, 5.0, 0.25), [1.0, 0.0, 0.0])
    assert _cast(world, *ray, t=9.9).instance[0] == 1
    assert _cast(world, *ray, t=10.0).instance[0] == 0
    assert _cast(world, (2.0, 5.45, 0.25), [1.0, 0.0, 0.0], t=10.0).instance[0] == 1
    assert not world.at(20.0).shapes
    np.testing.assert_allclose(cone.footprint(15.0).mean(axis=0), (5.0, 5.45), atol=1e-9)


def test_rays_from_outside_the_room_hit_the_outer_wall_faces():
    hits = _cast(_world(), (-1.0, 5.0, 1.0), [1.0, 0.0, 0.0])
    assert hits.prim[0] == ROOM and hits.t[0] == pytest.approx(0.9)  # wall box x in [-0.1, 0]


def test_culled_shared_origin_cast_equals_the_exhaustive_cast():
    """The bounding-sphere culling of a shared origin never drops or changes a hit."""
    world = build_world()
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(20000, 3))
    dirs[:, 2] = np.abs(dirs[:, 2]) * rng.choice([-0.3, 1.0], size=len(dirs))
    for t, origin in ((0.0, (1.2, 3.0, 0.45)), (20.0, (2.9, 3.0, 0.3))):
        snap = world.at(t)
        culled = snap.cast(np.asarray(origin), dirs)
        exhaustive = snap.cast(np.tile(origin, (len(dirs), 1)), dirs)
        np.testing.assert_array_equal(culled.prim, exhaustive.prim)
        np.testing.assert_allclose(culled.t, exhaustive.t)
        assert {CONE_ID, CURTAIN_ID, CABLE_ID} <= set(np.unique(culled.instance))


# sensors ----------------------------------------------------------------------------------------


def test_lidar_misses_the_cable_at_2m_but_sees_curtain_and_cone():
    world = build_world()
    cable = world.object(CABLE_ID).shape
    lidar = Lidar(n_rays=20000, noise_sigma_m=0.0)
    # the LiDAR 2 m before the cable's centre, looking along +x
    lidar_xy = (cable.center[0] - 2.0, cable.center[1])
    base = np.eye(4)
    base[:2, 3] = (lidar_xy[0] - lidar.mount_xyz[0], lidar_xy[1])
    ids = lidar.scan(world.at(0.0), base).instances
    assert np.sum(ids == CABLE_ID) == 0
    assert np.sum(ids == CURTAIN_ID) > 50
    assert np.sum(ids == CONE_ID) > 8
    # the reason: the lowest beam is still 0.35 m above the floor at 2 m
    assert 0.6 - 2.0 * math.tan(math.radians(7.0)) > 0.3


def test_lidar_pattern_stays_in_its_vertical_field_of_view():
    lidar = Lidar(n_rays=4000)
    for scan in (0, 1):
        d = lidar.directions(scan)
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
        elevation = np.degrees(np.arcsin(d[:, 2]))
        assert elevation.min() >= -7.0 and elevation.max() <= 52.0
    assert not np.allclose(lidar.directions(0), lidar.directions(1))  # non-repetitive


def test_camera_intrinsics_follow_the_d435_field_of_view():
    k = Camera().intrinsics
    assert (k.width, k.height) == (424, 240)
    assert k.fx == pytest.approx(212 / math.tan(math.radians(43.5)))
    assert 2 * math.degrees(math.atan(120 / k.fy)) == pytest.approx(58.0)


def test_depth_sees_the_cable_and_back_projects_onto_it(scenario):
    frame = scenario.frame(int(2.0 * scenario.rate_hz))
    mask = frame.instances == CABLE_ID
    assert mask.sum() > 100
    v, u = np.nonzero(mask)
    z = frame.depth.depth_m[v, u].astype(float)
    assert (z > 0.5).all() and (z < 6.0).all()
    k = frame.depth.intrinsics
    cam = np.stack([(u + 0.5 - k.cx) / k.fx * z, (v + 0.5 - k.cy) / k.fy * z, z, np.ones_like(z)])
    in_map = frame.pose.pose.matrix() @ frame.depth.extrinsic.matrix() @ cam
    assert in_map[2].min() > -1e-3 and in_map[2].max() < 0.021  # on the 2 cm cable
    centre = np.asarray(scenario.world.object(CABLE_ID).shape.center[:2])
    assert np.linalg.norm(in_map[:2].T - centre, axis=1).max() < 0.62
    assert np.sum(frame.lidar_instances == CABLE_ID) == 0


def test_lidar_floor_points_lie_on_the_floor(scenario):
    frame = scenario.frame(0)
    pts = np.c_[frame.lidar.points, np.ones(len(frame.lidar.points))].T
    in_map = frame.pose.pose.matrix() @ frame.lidar.extrinsic.matrix() @ pts
    x, y = in_map[0], in_map[1]
    away_from_walls = (x > 0.2) & (x < 7.8) & (y > 0.2) & (y < 5.8)
    floor_hits = (in_map[2] < 0.2) & away_from_walls & (frame.lidar_instances == 0)
    assert floor_hits.sum() > 10
    assert np.abs(in_map[2, floor_hits]).max() < 0.01  # 1 cm range noise at a shallow angle


# scenario ----------------------------------------------------------------------------------------


def test_frames_are_deterministic_by_seed():
    a, b = SyntheticScenario(seed=3), SyntheticScenario(seed=3)
    for k in (0, 40):
        fa, fb = a.frame(k), b.frame(k)
        np.testing.assert_array_equal(fa.lidar.points, fb.lidar.points)
        np.testing.assert_array_equal(fa.depth.depth_m, fb.depth.depth_m)
        np.testing.assert_array_equal(fa.rgb.image, fb.rgb.image)
        np.testing.assert_array_equal(fa.instances, fb.instances)
    other = SyntheticScenario(seed=4).frame(40)
    assert not np.array_equal(other.lidar.points, a.frame(40).lidar.points)
    np.testing.assert_array_equal(other.depth.depth_m, a.frame(40).depth.depth_m)


def test_frame_messages_pass_validation_and_share_the_stamp(scenario):
    frame = scenario.frame(10)
    assert frame.stamp == pytest.approx(10 / 6.0)
    assert frame.rgb.seq == 10
    for msg, cls in (
        (frame.rgb, RgbImage),
        (frame.depth, DepthImage),
        (frame.lidar, LidarScan),
        (frame.pose, Pose),
    ):
        back = decode(encode(msg), cls)
        assert back.stamp == frame.stamp
    assert frame.pose.frame_id == "map" and frame.pose.child_frame_id == "base_link"
    assert frame.instances.shape == frame.depth.depth_m.shape == (240, 424)
    assert frame.instances.dtype == np.int32


def test_every_object_is_clearly_visible_for_a_stretch(scenario, visible):
    """After the first VLM answer (1.8 s) each NavPatch object is in view, off the border band,
    with enough pixels, for at least 2 s of frames in a row."""
    first = math.ceil(1.8 * scenario.rate_hz)
    for obj in (CONE_ID, CURTAIN_ID, CABLE_ID):
        run = best = 0
        for k in range(first, scenario.n_frames):
            mask = scenario.instance_image(k) == obj if visible[obj][k] >= 200 else None
            ok = (
                mask is not None
                and mask[BORDER_PX:-BORDER_PX, BORDER_PX:-BORDER_PX].sum() > 0.95 * mask.sum()
            )
            run = run + 1 if ok else 0
            best = max(best, run)
            if best >= 2 * scenario.rate_hz:
                break
        assert best >= 2 * scenario.rate_hz, f"object {obj} never clearly visible for 2 s"


def test_cable_leaves_the_view_for_longer_than_the_lifetime(scenario, visible):
    seen = np.flatnonzero(visible[CABLE_ID] > 0)
    last_seen_s = scenario.stamp(int(seen.max()))
    assert scenario.stamp(int(seen.min())) == 0.0
    assert scenario.duration_s - last_seen_s > 20.0 + 2.0  # lifetime 20 s, with a margin


def test_cone_moves_at_its_scheduled_time_while_in_view(scenario, visible):
    k = round(CONE_MOVE_AT_S * scenario.rate_hz)
    assert scenario.stamp(k) == pytest.approx(CONE_MOVE_AT_S)
    before, after = scenario.instance_image(k - 1), scenario.instance_image(k)
    assert visible[CONE_ID][k - 1] > 1000 and visible[CONE_ID][k] > 1000
    cu_before = np.nonzero(before == CONE_ID)[1].mean()
    cu_after = np.nonzero(after == CONE_ID)[1].mean()
    assert abs(cu_after - cu_before) > 10  # the cone jumps in the image
    cone = scenario.world.object(CONE_ID)
    shift = cone.footprint(CONE_MOVE_AT_S).mean(0) - cone.footprint(0.0).mean(0)
    assert 0.40 <= np.linalg.norm(shift) <= 0.50
    # and the pose did not change between those two frames
    p0, p1 = scenario.pose_at(scenario.stamp(k - 1)), scenario.pose_at(scenario.stamp(k))
    np.testing.assert_allclose(p0.translation, p1.translation)


def test_static_map_holds_the_room_only(scenario):
    spec, costs = scenario.static_map()
    assert spec.frame_id == "map" and spec.resolution_m == 0.05
    assert costs.shape == spec.shape and costs.dtype == np.uint8

    def cost(x, y):
        rows, cols = spec.world_to_cell(np.array([[x, y]]))
        return int(costs[rows[0], cols[0]])

    assert cost(-0.05, 3.0) == 254 and cost(8.05, 3.0) == 254 and cost(4.0, 6.05) == 254
    assert cost(4.0, 3.0) == 0 and cost(4.0, 2.45) == 0  # the cone is no part of the map
    assert cost(-0.4, -0.4) == 255
    assert set(np.unique(costs)) == {0, 254, 255}


def test_vlm_script_names_the_objects_and_a_low_confidence_box(scenario, tmp_path):
    script = scenario.vlm_script()
    first = script["answers"][0]
    assert first["stamp"] == 0.0 and first["latency_s"] == pytest.approx(1.8)
    by_category = {p["category"]: p for p in first["proposals"]}
    for obj in scenario.objects:
        if obj.action is not None:
            p = by_category[obj.category]
            assert p["action"] == obj.action.value and p["confidence"] >= 0.65
    assert by_category["box"]["confidence"] < 0.65
    assert by_category["traffic cone"]["mode"] == "AROUND"
    assert {o.action for o in scenario.objects} >= {Action.ADD, Action.REMOVE, Action.EXTEND}
    path = scenario.write_vlm_script(tmp_path / "vlm.yaml")
    import yaml

    assert yaml.safe_load(path.read_text()) == script
