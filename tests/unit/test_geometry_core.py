"""End-to-end ``observe`` and ``GeometryCore`` on a tiny synthetic frame worked out by hand.

Scene: a camera and a LiDAR both 0.5 m above base_link, the camera looking along +x (optical
z = base x, x = -base y, y = -base z). A 64 x 48 image, f = 40 px, principal point (32, 24).
A box face at base x = 2.0 m, y in [-0.1, 0.1], z in [0.4, 0.6] carries 11 x 11 LiDAR points
(0.02 m apart); it projects to u = 20 * x_cam + 32 in [30, 34], v in [22, 26]. The mask covers
rows 20..28 and columns 28..36 (81 pixels, all outside the 8 px band). Three stray LiDAR points
at x = 4 m fall in the mask too. Depth: 8 pixels (rows 23..24, columns 30..33) at 2.0 m.
The robot stands at map (1.01, 2.013) with yaw 0, so the face lies at map x = 3.01.
"""

from collections import Counter

import numpy as np
import pytest

from navpatch.services.geometry.config import GeometryConfig
from navpatch.services.geometry.core import GeometryCore, GeometryResult, observe
from navpatch.services.geometry.regions import remove_region
from navpatch.shared.codec import decode, encode
from navpatch.shared.messages import (
    DepthImage,
    Detection,
    Detections,
    LidarScan,
    Mask,
    ObservationSet,
    Pose,
)
from navpatch.shared.schemas import (
    MAP_LIMIT_M,
    Action,
    ExtendMode,
    ExtentLevel,
    Intrinsics,
    Modality,
    Transform,
)

K = Intrinsics(fx=40.0, fy=40.0, cx=32.0, cy=24.0, width=64, height=48)
CFG = GeometryConfig()
ROBOT = Transform.from_xy_yaw(1.01, 2.013, 0.0)


def _camera_extrinsic() -> Transform:
    m = np.eye(4)
    m[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    m[:3, 3] = (0.0, 0.0, 0.5)
    return Transform.from_matrix(m)


def _box_points() -> np.ndarray:
    g = np.round(np.arange(-0.1, 0.1001, 0.02), 6)
    y, z = np.meshgrid(g, g)
    face = np.c_[np.full(y.size, 2.0), y.ravel(), z.ravel()]  # lidar frame = base minus 0.5 z
    strays = np.array([[4.0, 0.0, 0.0], [4.0, 0.05, 0.0], [4.0, -0.05, 0.0]])
    background = np.array([[5.0, 1.5, 0.0], [-3.0, 0.0, 0.0], [1.0, 0.0, -0.5]])
    return np.vstack([face, strays, background])


def lidar(points=None, t=1.0) -> LidarScan:
    pts = _box_points() if points is None else points
    return LidarScan(
        stamp=t, frame_id="lidar", extrinsic=Transform(translation=(0, 0, 0.5)), points=pts
    )


def depth(t=1.0, shape=(48, 64)) -> DepthImage:
    d = np.zeros(shape, np.float32)
    d[23:25, 30:34] = 2.0
    k = K.model_copy(update={"width": shape[1], "height": shape[0]})
    return DepthImage(
        stamp=t, frame_id="cam", intrinsics=k, extrinsic=_camera_extrinsic(), depth_m=d
    )


def box_mask() -> np.ndarray:
    m = np.zeros((48, 64), bool)
    m[20:29, 28:37] = True
    return m


def detection(action=Action.ADD, mask=None, mode=None, extent=None) -> Detection:
    m = box_mask() if mask is None else mask
    return Detection(
        box=(28, 20, 37, 29),
        mask=Mask.from_array(m),
        phrase="white box",
        category="box",
        action=action,
        mode=mode,
        extent=extent,
        score=0.8,
    )


def detections(*dets: Detection, t=1.0) -> Detections:
    return Detections(
        stamp=t,
        frame_id="cam",
        image_seq=7,
        image_width=64,
        image_height=48,
        intrinsics=K,
        camera_extrinsic=_camera_extrinsic(),
        proposal_seq=3,
        detections=list(dets),
    )


def cells(region_msg) -> set[tuple[int, int]]:
    return set(map(tuple, region_msg.to_region().cells.tolist()))


FACE = {(60, j) for j in range(38, 43)}  # x 3.01 -> i 60; y 1.913..2.113 -> j 38..42
Q_LIDAR = (81.5 / 82) * (16.5 / 17) * (121.5 / 125)  # N_cand 124 (121 face + 3 strays)
Q_DEPTH = (81.5 / 82) * (8.5 / 17) * (8.5 / 9)  # 8 candidates, all in the cluster: 0.4693


def test_add_end_to_end_by_hand():
    out = observe(detections(detection()), lidar(), depth(), ROBOT, CFG)
    assert (out.stamp, out.frame_id, out.image_seq, out.robot_xy) == (1.0, "map", 7, (1.01, 2.013))
    (obs,) = out.observations
    assert (obs.detection_index, obs.category, obs.action, obs.score) == (0, "box", "ADD", 0.8)
    li, de = obs.modalities
    assert (li.modality, de.modality) == (Modality.LIDAR, Modality.DEPTH)
    assert (li.n_tot_px, li.n_int_px, li.n_cand, li.n_clu) == (81, 81, 124, 121)
    assert li.q == pytest.approx(Q_LIDAR) and li.passed
    assert li.q_bnd == pytest.approx(81.5 / 82) and li.q_clu == pytest.approx(121.5 / 125)
    assert (de.n_cand, de.n_clu) == (8, 8)
    assert de.q == pytest.approx(Q_DEPTH) and de.passed
    assert cells(li.region) == FACE
    # depth: y_base = -x_cam in +-0.025, +-0.075 -> map y 1.938..2.088 -> j 38..41
    assert cells(de.region) == {(60, j) for j in range(38, 42)}
    assert obs.admitted and cells(obs.region) == FACE and cells(obs.candidate_region) == FACE
    assert obs.weight == pytest.approx(Q_LIDAR)  # max of the passing q
    assert obs.anchor_xy == pytest.approx((3.01, 2.013), abs=1e-6)  # LiDAR has the best q


def test_map_transform_follows_the_robot_yaw():
    robot = Transform.from_xy_yaw(1.01, 2.013, np.pi / 2)  # base x = map +y
    (obs,) = observe(detections(detection()), lidar(), depth(), robot, CFG).observations
    assert obs.anchor_xy == pytest.approx((1.01, 4.013), abs=1e-6)


def test_remove_uses_lidar_only():
    (obs,) = observe(
        detections(detection(Action.REMOVE)), lidar(), depth(), ROBOT, CFG
    ).observations
    li, de = obs.modalities
    # a vertical line of 5 cells, closed (unchanged) and grown by the radius-2 disc:
    # along the line 5 + 4 = 9, one column off 5 + 2 = 7 (x2), two columns off 5 (x2) -> 33
    assert len(li.region.to_region()) == 33
    xy = np.c_[np.full(5, 3.025), (np.arange(38, 43) + 0.5) * 0.05]
    assert li.region.to_region().same_cells(remove_region(xy, 0.05, 3, 0.10))
    assert de.region is None and not de.passed and de.q == pytest.approx(Q_DEPTH)
    assert obs.admitted and obs.weight == pytest.approx(Q_LIDAR) and len(obs.region.indices) == 33
    # depth alone cannot make a REMOVE region: nothing is admitted, no candidate either
    (obs,) = observe(detections(detection(Action.REMOVE)), None, depth(), ROBOT, CFG).observations
    assert not obs.admitted and obs.candidate_region is None and obs.anchor_xy is None


def test_extend_around_contains_footprint_and_reaches_extent():
    det = detection(Action.EXTEND, mode=ExtendMode.AROUND, extent=ExtentLevel.MEDIUM)
    (obs,) = observe(detections(det), lidar(), None, ROBOT, CFG).observations
    region = obs.region.to_region()
    assert cells(obs.region) >= FACE  # the footprint is inside
    # r_obj = 0.1 (face half-width), e = 0.8: every cell centre within 0.9 m of the anchor
    dist = np.linalg.norm(region.centers - np.array([3.01, 2.013]), axis=1)
    assert dist.max() <= 0.9 + 1e-9 and dist.max() > 0.85
    assert len(region) == pytest.approx(np.pi * 0.9**2 / 0.05**2, rel=0.05)


def test_selected_cluster_under_eight_points_has_no_region():
    pts = np.c_[np.full(5, 2.0), np.arange(5) * 0.02 - 0.04, np.zeros(5)]
    (obs,) = observe(detections(detection()), lidar(pts), None, ROBOT, CFG).observations
    (li,) = obs.modalities
    assert (li.n_cand, li.n_clu) == (5, 5) and li.region is None and not li.passed
    assert li.q_pts == pytest.approx(5.5 / 17) and li.q_clu == pytest.approx(5.5 / 6)
    assert not obs.admitted and obs.candidate_region is None and obs.anchor_xy is None


def test_border_mask_is_rejected_by_quality_but_keeps_its_candidate_region():
    mask = box_mask()
    mask[:8, :] = True  # 512 more pixels, all in the band: N_tot 593, N_int 81
    (obs,) = observe(detections(detection(mask=mask)), lidar(), depth(), ROBOT, CFG).observations
    li, de = obs.modalities
    assert li.q_bnd == pytest.approx(81.5 / 594)
    assert not li.passed and not de.passed and not obs.admitted
    assert obs.region is None and obs.weight == 0.0
    assert cells(obs.candidate_region) == FACE and obs.anchor_xy is not None


def test_no_detections_and_skipped_inputs():
    out = observe(detections(), lidar(), depth(), ROBOT, CFG)
    assert out.observations == [] and out.robot_xy == (1.01, 2.013)
    counters: Counter[str] = Counter()
    det = detection(Action.EXTEND)  # EXTEND without mode / extent
    (obs,) = observe(
        detections(det), lidar(), depth(shape=(24, 32)), ROBOT, CFG, counters
    ).observations
    assert counters == {"depth_size_mismatch": 1, "extend_without_mode": 1}
    assert [m.modality for m in obs.modalities] == [Modality.LIDAR] and not obs.admitted


def test_returns_beyond_any_sensor_range_are_dropped_and_counted():
    # two returns straight ahead through the box's mask, 100 km and 3e38 m out (a corrupt scan):
    # dropped before clustering, whose voxel keys would overflow; the box is found as before
    far = np.vstack([_box_points(), [[1.0e5, 0.0, 0.0], [3.0e38, 0.0, 0.0]]])
    counters: Counter[str] = Counter()
    (obs,) = observe(detections(detection()), lidar(far), None, ROBOT, CFG, counters).observations
    assert counters == {"points_beyond_range": 2}
    assert obs.admitted and obs.modalities[0].n_cand == 124
    assert obs.modalities[0].q == pytest.approx(Q_LIDAR)


def test_observation_set_survives_the_codec():
    out = observe(detections(detection(), detection(Action.REMOVE)), lidar(), depth(), ROBOT, CFG)
    back = decode(encode(out), ObservationSet)
    assert [o.admitted for o in back.observations] == [True, True]
    assert cells(back.observations[1].region) == cells(out.observations[1].region)


def test_core_emits_when_the_frame_is_complete():
    core = GeometryCore(CFG)
    nothing = GeometryResult()
    assert core.push_pose(Pose(stamp=0.98, frame_id="map", pose=ROBOT)) == nothing
    assert core.push_detections(detections(detection())) == nothing
    assert core.push_lidar(lidar()) == nothing
    assert core.push_depth(depth()) == nothing
    done = core.push_pose(Pose(stamp=1.02, frame_id="map", pose=ROBOT))
    (out,) = done.observations
    assert done.rejected is None and done.discarded == {}
    assert out.observations[0].admitted and out.robot_xy == pytest.approx((1.01, 2.013))
    assert core.counts["frames"] == 1 and core.counts["admitted"] == 1
    # a frame that never gets a pose is dropped once it expires, and returned as discarded
    assert core.push_detections(detections(detection(), t=5.0)) == nothing
    assert core.push_lidar(lidar(t=5.6)) == GeometryResult(discarded=Counter(no_pose=1))
    assert core.flush() == nothing


def test_core_returns_what_it_refuses_and_discards():
    core = GeometryCore(CFG)
    assert core.push_lidar(lidar(t=10.0)).rejected is None
    stale = core.push_lidar(lidar(t=7.9))  # 2.1 s older than the newest: outside buffer_s
    assert stale == GeometryResult(rejected="stale_stamp_lidar")
    assert core.push_detections(detections(detection(), t=10.0)).rejected is None
    assert core.push_detections(detections(detection(), t=7.9)).rejected == (
        "stale_stamp_detections"
    )
    # the frame at 10 s has no pose: flushed, it is discarded, not processed
    assert core.flush() == GeometryResult(discarded=Counter(no_pose=1))
    assert core.counts["frames"] == 0


@pytest.mark.parametrize("action", [Action.ADD, Action.REMOVE, Action.EXTEND])
def test_a_pose_beyond_any_map_gives_no_region_instead_of_a_crash(action):
    # a pose at the schema's limit, looking outwards: the support is counted, but its ground
    # points lie beyond the map limit, so they are dropped with a reason and the frame still
    # goes through (the lattice keys would overflow much further out)
    kw = {"mode": ExtendMode.AROUND, "extent": ExtentLevel.SMALL} if action is Action.EXTEND else {}
    far = Transform.from_xy_yaw(MAP_LIMIT_M, 2.0, 0.0)
    counters = Counter()
    out = observe(detections(detection(action, **kw)), lidar(), depth(), far, CFG, counters)
    (obs,) = out.observations
    assert all(m.region is None for m in obs.modalities) and obs.candidate_region is None
    assert obs.modalities[0].n_clu == 121 and counters["points_beyond_map_limit"] >= 121


@pytest.mark.parametrize("action", [Action.REMOVE, Action.EXTEND])
def test_extend_and_remove_leave_the_floor_band_out(action):
    # the face's 11 rows of points lie at map z 0.40, 0.42, .., 0.60. A band of 0.59 m leaves
    # the top row, 11 points >= 8: still a region. A band of 0.61 m leaves nothing: no region,
    # counted as ``cluster_on_floor``, while n_clu and q stay the cluster's (121 points)
    kw = {"mode": ExtendMode.AROUND, "extent": ExtentLevel.SMALL} if action is Action.EXTEND else {}
    det = detections(detection(action, **kw))
    (obs,) = observe(det, lidar(), None, ROBOT, GeometryConfig(floor_band_m=0.59)).observations
    assert obs.admitted and cells(obs.region) >= FACE
    counters: Counter[str] = Counter()
    cfg = GeometryConfig(floor_band_m=0.61)
    (obs,) = observe(det, lidar(), None, ROBOT, cfg, counters).observations
    (li,) = obs.modalities
    assert li.region is None and not obs.admitted and obs.anchor_xy is None
    assert li.n_clu == 121 and li.q == pytest.approx(Q_LIDAR)
    assert counters == {"cluster_on_floor": 1}


def test_add_keeps_points_of_the_floor_band():
    # ADD: flat objects are all floor-level points, so no band applies
    cfg = GeometryConfig(floor_band_m=0.61)
    (obs,) = observe(detections(detection()), lidar(), None, ROBOT, cfg).observations
    assert obs.admitted and cells(obs.region) == FACE
