"""Invariants of the geometry stage: quality bounds, monotonicity, shape containment, admission,
and exact Euclidean components."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import pdist, squareform

from navpatch.services.geometry.cluster import connected_clusters
from navpatch.services.geometry.linking import linked_components
from navpatch.services.geometry.quality import admit, modality_quality, q_pts
from navpatch.services.geometry.regions import (
    add_region,
    disc_region,
    extend_frame,
    extend_region,
)
from navpatch.shared.grid import Region
from navpatch.shared.schemas import ExtendMode

RES = 0.05
SETTINGS = settings(deadline=None, max_examples=60)

counts = st.integers(min_value=0, max_value=10_000)


@SETTINGS
@given(counts, counts, counts, counts, st.integers(min_value=1, max_value=64))
def test_quality_terms_in_unit_interval(a, b, c, d, n_ref):
    n_int, n_tot = sorted((a, b))
    n_clu, n_cand = sorted((c, d))
    m = modality_quality(n_int, n_tot, n_cand, n_clu, n_ref)
    for q in (m.q_bnd, m.q_pts, m.q_clu, m.q):
        assert 0.0 < q <= 1.0


@SETTINGS
@given(counts, counts, st.integers(min_value=1, max_value=64))
def test_q_pts_monotone_in_n_cand(a, b, n_ref):
    lo, hi = sorted((a, b))
    assert q_pts(lo, n_ref) <= q_pts(hi, n_ref)


coord = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False)
cluster_xy = st.lists(st.tuples(coord, coord), min_size=1, max_size=30).map(
    lambda pts: np.array(pts) * 0.1 + 1.0  # objects up to about 0.6 m across
)


percentiles = st.sampled_from([50.0, 90.0, 100.0])


@SETTINGS
@given(cluster_xy, st.tuples(coord, coord), st.floats(min_value=0.0, max_value=2.0), percentiles)
def test_around_contains_the_footprint(xy, robot, extent, pct):
    footprint = add_region(xy, RES)
    r = extend_region(xy, np.array(robot), 0.0, ExtendMode.AROUND, extent, RES, pct)
    assert footprint.intersection(r).same_cells(footprint)
    # the bare disc already holds it once its radius covers the farthest point plus half a
    # cell diagonal (0.0354 m); r_obj is a percentile, at most that farthest distance
    f = extend_frame(xy, np.array(robot), 0.0, pct)
    assert f.r_obj_m <= f.r_max_m + 1e-12
    disc = disc_region(f.anchor, f.r_max_m + RES / np.sqrt(2), RES)
    assert footprint.intersection(disc).same_cells(footprint)
    # and the AROUND region holds the whole disc of r_obj + e
    assert (
        disc_region(f.anchor, f.r_obj_m + extent, RES)
        .intersection(r)
        .same_cells(disc_region(f.anchor, f.r_obj_m + extent, RES))
    )


@SETTINGS
@given(
    cluster_xy,
    st.tuples(coord, coord),
    st.sampled_from(list(ExtendMode)),
    st.floats(min_value=0.0, max_value=2.0),
    percentiles,
)
def test_every_extend_shape_holds_anchor_and_footprint(xy, robot, mode, extent, pct):
    r = extend_region(xy, np.array(robot), 0.3, mode, extent, RES, pct)
    anchor_cell = Region.from_points(xy.mean(axis=0)[None, :], RES)
    assert anchor_cell.intersection(r).same_cells(anchor_cell)
    footprint = add_region(xy, RES)
    assert footprint.intersection(r).same_cells(footprint)


@SETTINGS
@given(
    st.lists(
        st.tuples(st.floats(min_value=0.0, max_value=1.0), st.booleans()), min_size=0, max_size=4
    ),
    st.floats(min_value=0.0, max_value=1.0),
)
def test_admitted_weight_is_at_least_q_min(mods, q_min):
    cell = Region.from_cells(np.array([[0, 0]]), RES)
    a = admit([(q, cell if has else None) for q, has in mods], q_min)
    if a.admitted:
        assert a.weight >= q_min and not a.region.is_empty
        assert a.weight == max(q for (q, has) in mods if has and q >= q_min)
    else:
        assert a.weight == 0.0 and a.region is None


blob_points = st.integers(min_value=0, max_value=2**31 - 1).map(
    lambda seed: _blobs(np.random.default_rng(seed))
)


def _blobs(rng: np.random.Generator) -> np.ndarray:
    k = int(rng.integers(1, 5))
    centers = rng.uniform(-0.4, 0.4, (k, 3))
    n = int(rng.integers(0, 150))
    spread = rng.uniform(0.002, 0.15)
    return centers[rng.integers(0, k, n)] + rng.normal(0.0, spread, (n, 3))


@SETTINGS
@given(blob_points)
def test_components_equal_all_pairs_components(pts):
    ours = connected_clusters(pts, 0.12)
    if len(pts) < 2:
        assert ours.tolist() == [0] * len(pts)
        return
    _, ref = connected_components(squareform(pdist(pts)) <= 0.12, directed=False)
    # the same partition: the label pairs form a bijection
    pairs = set(zip(ours.tolist(), ref.tolist(), strict=True))
    assert len(pairs) == len(set(ref.tolist())) == len(set(ours.tolist()))


@SETTINGS
@given(st.lists(blob_points, min_size=1, max_size=5))
def test_sets_linked_together_have_their_all_pairs_components(sets):
    # one frame's sets go through the voxel search together; no link may cross between them
    for pts, ours in zip(sets, linked_components(sets, 0.12), strict=True):
        if len(pts) < 2:
            assert ours.tolist() == [0] * len(pts)
            continue
        _, ref = connected_components(squareform(pdist(pts)) <= 0.12, directed=False)
        pairs = set(zip(ours.tolist(), ref.tolist(), strict=True))
        assert len(pairs) == len(set(ref.tolist())) == len(set(ours.tolist()))
