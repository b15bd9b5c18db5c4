"""The view's pure core (``navpatch.view.log``) and its logger's state (``view.sink``), each case
worked by hand: a grid's rows into GridMap's image order and its place in the map, max-pooling,
patch cells and labels, a LiDAR point through the base pose and the mount, heartbeat counters
as entity paths, masks by action, refused observations with their reason, an unchanged costmap
not logged twice, the path's decimation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import rerun as rr
from testkit import patch_set

from navpatch.shared.grid import GridSpec
from navpatch.shared.messages import (
    Costmap,
    Detection,
    Detections,
    Heartbeat,
    InstanceObservation,
    LidarScan,
    Mask,
    ModalityObservation,
    ObservationSet,
    Pose,
)
from navpatch.shared.schemas import Intrinsics, Transform
from navpatch.view import layout as L
from navpatch.view import log as V
from navpatch.view.sink import RerunSink


def arrow(batch):
    return batch.as_arrow_array().to_pylist()


def rgb(packed: int) -> tuple[int, int, int]:
    """Rerun's packed 0xRRGGBBAA colour as (r, g, b)."""
    return (packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255


def test_grid_rows_flipped_and_placed():
    grid = GridSpec("map", 0.1, -1.0, 2.0, width=3, height=2)
    values = np.array([[1, 2, 3], [4, 5, 6]], np.uint8)  # row 0 at y = 2.0 (the origin)
    g = V.grid_map(grid, values, "RvizCostmap", 0.01, k=1)
    assert arrow(g.data) == [[4, 5, 6, 1, 2, 3]]  # image order: the top row (max y) first
    assert arrow(g.translation) == [pytest.approx([-1.0, 2.0, 0.01])]  # lower-left corner
    assert arrow(g.cell_size) == [pytest.approx(0.1)]


def test_costmap_as_occupancy_values():
    grid = GridSpec("map", 0.05, 0.0, 0.0, width=4, height=1)
    cm = Costmap(
        stamp=1.0, frame_id="map", seq=0, grid=grid, data=np.array([[0, 253, 254, 255]], np.uint8)
    )
    [(path, g)] = V.costmap(cm)
    assert path == L.COSTMAP
    assert arrow(g.data) == [[0, 99, 100, 255]]  # Nav2's table: free, inscribed, lethal, -1


def test_max_pool_keeps_the_most_severe_cell():
    occ = np.array([[0, 100, 0], [255, 0, 255], [0, 0, 99]], np.uint8)  # 255 is unknown (-1)
    pooled = V.max_pool(occ, 2)
    # blocks: [[0,100],[-1,0]] -> 100; [[0],[-1]] + pad -> 0; [[0,0]] + pad -> 0; [[99]] -> 99
    np.testing.assert_array_equal(pooled, np.array([[100, 0], [0, 99]], np.uint8))
    assert V.max_pool(np.full((2, 2), 255, np.uint8), 2).tolist() == [[255]]  # all unknown
    assert V.pool_factor(GridSpec("map", 0.05, 0, 0, 1000, 1000)) == 1
    assert V.pool_factor(GridSpec("map", 0.05, 0, 0, 2000, 1500)) == 2  # 3e6 cells / 1e6


def test_patch_cells_and_labels():
    ps = patch_set(3.0, "ADD", "EXTEND")  # one cell each: (10, 10) and (11, 10) at 0.05 m
    entries = dict(V.patch_set(ps, {2: "evidence_confirmed"}))
    cells = entries[L.PATCH_CELLS]
    assert arrow(cells.positions) == [
        pytest.approx([0.525, 0.525, L.Z_PATCHES]),
        pytest.approx([0.575, 0.525, L.Z_PATCHES]),
    ]
    assert [rgb(c) for c in arrow(cells.colors)] == [L.ACTION_RGB["ADD"], L.ACTION_RGB["EXTEND"]]
    labels = entries[L.PATCH_LABELS]
    assert arrow(labels.labels) == ["#1 ADD c r0", "#2 EXTEND c r0 (evidence_confirmed)"]
    empty = dict(V.patch_set(patch_set(4.0)))
    assert arrow(empty[L.PATCH_CELLS].positions) == [] and arrow(empty[L.PATCH_LABELS].labels) == []


def test_lidar_point_through_pose_and_mount():
    scan = LidarScan(
        stamp=1.0,
        frame_id="lidar",
        extrinsic=Transform(translation=(0.1, 0, 0.3)),
        points=np.array([[1.0, 0.0, 0.0]], np.float32),
    )
    base = Transform.from_xy_yaw(1.0, 2.0, math.pi / 2)
    [(_, points)] = V.lidar(scan, base)
    # lidar (1, 0, 0) -> base (1.1, 0, 0.3) -> turned 90 degrees -> (0, 1.1), then + (1, 2)
    assert arrow(points.positions) == [pytest.approx([1.0, 3.1, 0.3], abs=1e-6)]
    many = scan.model_copy(update={"points": np.zeros((10_000, 3), np.float32)})
    assert len(arrow(V.lidar(many, base, max_points=4000)[0][1].positions)) == 3334  # every 3rd


def test_heartbeat_paths_and_values():
    hb = Heartbeat(
        stamp=100.0,
        frame_id="wall",
        service="geometry",
        worker="1",
        uptime_s=5,
        counters={"received": 5, "rejected.bad_array": 2},
        processing_ms_median=1.5,
        processing_ms_p99=4.0,
    )
    got = {path: arrow(s.scalars)[0] for path, s in V.heartbeat(hb)}
    assert got == {
        "health/geometry.1/received": 5.0,
        "health/geometry.1/rejected/bad_array": 2.0,
        "health/geometry.1/processing_ms/median": 1.5,
        "health/geometry.1/processing_ms/p99": 4.0,
    }
    assert L.health_path("fusion", "0", "processed") == "health/fusion/processed"


EXTEND_SHAPE = {"mode": "AROUND", "extent": "small"}


def _detection(action: str, mask: np.ndarray, box=(0.0, 0.0, 2.0, 2.0)) -> Detection:
    return Detection(
        box=box,
        mask=Mask.from_array(mask),
        phrase=f"{action.lower()} thing",
        category="c",
        action=action,
        score=0.5,
        **(EXTEND_SHAPE if action == "EXTEND" else {}),
    )


def test_detection_masks_by_action():
    a, b = np.zeros((2, 3), bool), np.zeros((2, 3), bool)
    a[0, :2] = True
    b[0, 1:] = True  # overlaps a at (0, 1): the later detection's action wins
    intr = Intrinsics(fx=1, fy=1, cx=1, cy=1, width=3, height=2)
    dets = Detections(
        stamp=1.0,
        frame_id="cam",
        image_seq=0,
        image_width=3,
        image_height=2,
        intrinsics=intr,
        camera_extrinsic=Transform(),
        proposal_seq=0,
        detections=[_detection("ADD", a), _detection("REMOVE", b)],
    )
    entries = dict(V.detections(dets))
    assert arrow(entries[L.DETECTION_BOXES].labels) == ["add thing 0.50", "remove thing 0.50"]
    assert arrow(entries[L.DETECTION_MASKS].buffer) == [[1, 2, 2, 0, 0, 0]]
    none = dict(V.detections(dets.model_copy(update={"detections": []})))
    assert isinstance(none[L.DETECTION_MASKS], rr.Clear)


def _modality(name: str, q: float, passed: bool) -> ModalityObservation:
    return ModalityObservation(
        modality=name,
        n_tot_px=100,
        n_int_px=80,
        n_cand=20,
        n_clu=5,
        q_bnd=0.9,
        q_pts=0.5,
        q_clu=0.25,
        q=q,
        passed=passed,
    )


def test_only_refused_observations_are_logged_with_their_reason():
    obs = [
        InstanceObservation(
            detection_index=i,
            category="cone",
            phrase="orange cone",
            action="ADD",
            score=0.8,
            modalities=[_modality("lidar", q, ok)],
            admitted=ok,
        )
        for i, (q, ok) in enumerate([(0.6, True), (0.11, False)])
    ]
    entries = V.rejected(
        ObservationSet(stamp=2.0, frame_id="map", image_seq=7, robot_xy=(0, 0), observations=obs)
    )
    assert [p for p, _ in entries] == [L.REJECTED]
    [text] = arrow(entries[0][1].text)
    assert text == (
        "frame 7: rejected cone 'orange cone' (ADD, score 0.80): lidar q 0.11 failed "
        "(bnd 0.90, pts 0.50, clu 0.25; 20 candidate, 5 clustered points)"
    )


def test_sink_skips_an_unchanged_costmap_and_decimates_the_path():
    sink = RerunSink(rr.RecordingStream("navpatch-test"))  # nowhere: a stream without a sink
    grid = GridSpec("map", 0.05, 0.0, 0.0, width=4, height=3)
    cm = Costmap(stamp=1.0, frame_id="map", seq=0, grid=grid, data=np.zeros((3, 4), np.uint8))
    sink.handle(cm)
    sink.handle(cm.model_copy(update={"stamp": 1.2, "seq": 1}))
    changed = cm.data.copy()
    changed[1, 2] = 254
    sink.handle(cm.model_copy(update={"stamp": 1.4, "seq": 2, "data": changed}))
    assert sink.stats[L.COSTMAP] == 2 and sink.stats["costmap_unchanged"] == 1
    for k, x in enumerate([0.0, 0.01, 0.06, 0.2]):  # 0.01 is within 5 cm of the last point
        sink.handle(Pose(stamp=k * 0.3, frame_id="map", pose=Transform.from_xy_yaw(x, 0, 0)))
    assert sink.path_xy == [(0.0, 0.0), (0.06, 0.0), (0.2, 0.0)]
    assert sink.stats[L.ROBOT] == 4
    assert sink.stats[L.PATH] == 2  # at 0 s and 0.6 s: at most one path every 0.5 s
    sink.close()
