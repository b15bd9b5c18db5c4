"""The collision check's pruned nearest search equals the exhaustive one on random scenes."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from navpatch.sim.collision import Disc, ShapeSet, check, footprint_polygon, shape_distance

coord = st.floats(-4.0, 4.0, allow_nan=False)
pose = st.tuples(coord, coord, st.floats(-math.pi, math.pi))
box = st.tuples(coord, coord, st.floats(0.02, 1.5), st.floats(0.02, 1.5), st.floats(-3.2, 3.2))
disc = st.tuples(coord, coord, st.floats(0.01, 1.0))


@given(pose, st.lists(box, max_size=12), st.lists(disc, max_size=6))
def test_pruned_search_is_exact(robot, boxes, discs):
    fp = footprint_polygon(*robot)
    shapes = [footprint_polygon(x, y, yaw, length, width) for x, y, length, width, yaw in boxes]
    shapes += [Disc(x, y, r) for x, y, r in discs]
    out = check(fp, shapes)
    exact = [shape_distance(fp, s) for s in shapes]
    assert sorted(out["hard_hits"]) == [i for i, d in enumerate(exact) if d <= 1e-9]
    assert out["min_hard_clearance_m"] == (min(exact) if exact else math.inf)
    assert out["collision"] == any(d <= 1e-9 for d in exact)
    assert np.isfinite(out["min_hard_clearance_m"]) == bool(shapes)


@given(pose, st.lists(box, max_size=12), st.lists(disc, max_size=6))
def test_prebuilt_sets_without_clearance_give_the_same_hits(robot, boxes, discs):
    fp = footprint_polygon(*robot)
    shapes = [footprint_polygon(x, y, yaw, length, width) for x, y, length, width, yaw in boxes]
    shapes += [Disc(x, y, r) for x, y, r in discs]
    full = check(fp, shapes, shapes, shapes)
    fast = check(fp, ShapeSet(shapes), ShapeSet(shapes), ShapeSet(shapes), clearance=False)
    assert fast["min_hard_clearance_m"] is None
    for key in ("hard_hits", "keepout_hits", "passable_overlaps", "collision"):
        assert fast[key] == full[key]  # the same ids in the same order
