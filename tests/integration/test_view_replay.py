"""``replay --synthetic --rerun FILE.rrd``: the synthetic replay recorded as the Rerun view and read
back with Rerun's dataframe API (``rrdkit``). Checked against what the pipeline itself said (the
replay's ``Recording``) and the scenario: the entity paths, one row per message per frame
(camera, detections, patch sets with one label per patch, every patch event), the costmap's
cells against the pipeline's final costmap bytes (through the bridge's own OccupancyGrid) and
its place in the map, the static map, sensor time as the timeline; and a rosbag2 replay
recorded the same way."""

from __future__ import annotations

import numpy as np
import pytest
from rrdkit import Recording, grid_values

from navpatch.replay import replay_synthetic
from navpatch.services.bridge.convert import cost_to_occupancy
from navpatch.services.fusion.static_map import load_map
from navpatch.view import layout as L

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    out = tmp_path_factory.mktemp("view_replay")
    path = out / "view.rrd"
    summary, rec = replay_synthetic(out / "run", transport="inproc", rerun=path)
    return out / "run", path, summary, rec, Recording(path)


def test_entity_paths(replayed):
    *_, view = replayed
    for entity in (
        L.COSTMAP, L.PATCH_CELLS, L.PATCH_LABELS, L.ROBOT, L.PATH, L.LIDAR, L.CAMERA_IMAGE,
        L.DETECTION_BOXES, L.DETECTION_MASKS, L.PROPOSALS, L.EVENTS, L.REJECTED,
    ):  # fmt: skip
        assert f"/{entity}" in view.entities, (entity, view.entities)
    assert {f"/{L.STATIC_MAP}", f"/{L.CAMERA}"} <= set(view.static_entities)
    assert not [e for e in view.entities if e.startswith("/map/truth")]  # the simulator's only


def test_one_row_per_message(replayed):
    _, _, summary, rec, view = replayed
    n_frames = summary["messages"]["navpatch/robot0/grounding/detections"]  # one per RGB frame
    assert len(view.rows(f"/{L.CAMERA_IMAGE}")) == n_frames
    assert len(view.rows(f"/{L.DETECTION_BOXES}")) == n_frames
    assert len(view.rows(f"/{L.ROBOT}")) == n_frames  # one pose per frame
    assert len(view.rows(f"/{L.LIDAR}")) == n_frames
    proposals = view.rows(f"/{L.PROPOSALS}")
    assert [r["t"] for r in proposals] == pytest.approx([p.stamp for p in rec.proposals])
    events = view.rows(f"/{L.EVENTS}")
    assert len(events) == len(rec.events) > 0
    for row, ev in zip(events, rec.events, strict=True):
        assert row["TextLog:text"][0].startswith(f"{ev.kind.value} #{ev.patch.instance_id} ")
        assert row["t"] == pytest.approx(ev.stamp)
    assert any(r["TextLog:level"] == ["WARN"] for r in view.rows(f"/{L.REJECTED}"))


def test_patch_sets_per_frame(replayed):
    _, _, _, rec, view = replayed
    labels, cells = view.rows(f"/{L.PATCH_LABELS}"), view.rows(f"/{L.PATCH_CELLS}")
    assert len(labels) == len(cells) == len(rec.patch_sets)
    for lab, cell, ps in zip(labels, cells, rec.patch_sets, strict=True):
        assert lab["t"] == pytest.approx(ps.stamp)
        texts = lab["Points3D:labels"] or []
        assert [t.split(" ", 1)[0] for t in texts] == [f"#{p.instance_id}" for p in ps.patches]
        n_cells = sum(len(p.region.indices) for p in ps.patches)
        assert len(cell["Points3D:positions"] or []) == n_cells
    final = rec.final_patch_set
    assert final.patches, "the synthetic replay ends with active patches"
    xy = np.array(cells[-1]["Points3D:positions"])[:, :2]
    want = np.concatenate([p.region.to_region().centers for p in final.patches])
    np.testing.assert_allclose(xy, want, atol=1e-5)


def test_costmap_cells_are_the_pipelines(replayed):
    _, _, _, rec, view = replayed
    rows = view.rows(f"/{L.COSTMAP}")
    distinct = [rec.costmaps[0]] + [
        c for a, c in zip(rec.costmaps, rec.costmaps[1:], strict=False)
        if not np.array_equal(a.data, c.data)
    ]  # fmt: skip
    assert len(rows) == len(distinct)  # an unchanged tick is not logged again
    final = rec.final_costmap
    last = rows[-1]
    assert last["t"] == pytest.approx(max(c.stamp for c in distinct))
    cells = grid_values(last)
    occupancy = rec.occupancy[-1]  # the bridge's OccupancyGrid of the final costmap
    assert occupancy.stamp == final.stamp
    np.testing.assert_array_equal(cells, occupancy.data.view(np.uint8))
    np.testing.assert_array_equal(cells, cost_to_occupancy(final.data).view(np.uint8))
    assert (cells == 100).sum() == (final.data == 254).sum() > 0  # lethal cells, one for one
    g = final.grid
    assert last["GridMap:translation"][0][:2] == pytest.approx([g.origin_x_m, g.origin_y_m])
    assert last["GridMap:cell_size"][0] == pytest.approx(g.resolution_m)


def test_static_map_beneath(replayed):
    out, _, _, _, view = replayed
    static = load_map(out / "static_map.yaml")
    fmt = view.static_value(f"/{L.STATIC_MAP}", "GridMap:format")
    data = np.array(view.static_value(f"/{L.STATIC_MAP}", "GridMap:data"), np.uint8)
    cells = data.reshape(fmt["height"], fmt["width"])[::-1]
    np.testing.assert_array_equal(cells, cost_to_occupancy(static.costs).view(np.uint8))
    z = view.static_value(f"/{L.STATIC_MAP}", "GridMap:translation")[2]
    assert z < view.rows(f"/{L.COSTMAP}")[-1]["GridMap:translation"][0][2]  # beneath


def test_bag_replay_recorded_too(tmp_path, synthetic):
    """``replay BAG --rerun``: the same view of a rosbag2's frames (20 frames, in process)."""
    from navpatch.replay import replay_bag
    from navpatch.services.bridge.config import RosInputTopics
    from navpatch.services.bridge.ros.bag import write_sensor_bag

    _, _, config_path, frames = synthetic
    bag = write_sensor_bag(tmp_path / "bag", frames[:20], RosInputTopics(), storage="sqlite3")
    _, rec = replay_bag(bag, tmp_path / "out", config=config_path, rerun=tmp_path / "bag.rrd")
    view = Recording(tmp_path / "bag.rrd")
    assert len(view.rows(f"/{L.CAMERA_IMAGE}")) == len(view.rows(f"/{L.ROBOT}")) == 20
    final = rec.final_costmap
    last = [r for r in view.rows(f"/{L.COSTMAP}") if r["t"] <= final.stamp + 1e-9][-1]
    np.testing.assert_array_equal(grid_values(last), cost_to_occupancy(final.data).view(np.uint8))
