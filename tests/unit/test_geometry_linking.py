"""Exact Euclidean components of several point sets at once (``linking``), against all pairs."""

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import pdist, squareform

from navpatch.services.geometry import linking
from navpatch.services.geometry.cluster import euclidean_clusters, euclidean_clusters_many
from navpatch.services.geometry.linking import components, linked_components

D = 0.12


def _reference(points: np.ndarray) -> np.ndarray:
    """All-pairs component of each point."""
    if len(points) < 2:
        return np.zeros(len(points), dtype=np.int64)
    return connected_components(squareform(pdist(points)) <= D, directed=False)[1]


def _same_partition(ours: np.ndarray, ref: np.ndarray) -> bool:
    pairs = set(zip(ours.tolist(), ref.tolist(), strict=True))
    return len(pairs) == len(set(ref.tolist())) == len(set(ours.tolist()))


def _blobs(rng: np.random.Generator, n: int, spread: float) -> np.ndarray:
    centers = rng.uniform(-0.4, 0.4, (int(rng.integers(1, 5)), 3))
    return centers[rng.integers(0, len(centers), n)] + rng.normal(0.0, spread, (n, 3))


def _rings(dv: float, dh: float) -> np.ndarray:
    """LiDAR-like scan lines on a wall 3 m away: ``dh`` apart along a line, ``dv`` across."""
    x, z = np.meshgrid(np.arange(0.0, 1.2, dh), np.arange(0.0, 0.6, dv))
    y = 3.0 + 0.004 * np.sin(37.0 * x.ravel())
    return np.c_[x.ravel(), y, z.ravel()]


def test_components_of_a_small_graph_by_hand():
    # 0-1, 2-3-4, 5 alone: each node gets the lowest id of its component
    labels = components(6, np.array([1, 3, 4]), np.array([0, 2, 3]))
    assert labels.tolist() == [0, 0, 2, 2, 2, 5]
    assert components(3, np.zeros(0), np.zeros(0)).tolist() == [0, 1, 2]


def test_sets_linked_together_are_linked_apart():
    # the sets overlap in space, as a LiDAR and a depth set of one object do: no link crosses
    rng = np.random.default_rng(3)
    sets = [_blobs(rng, int(n), s) for n, s in [(200, 0.05), (0, 0.1), (1, 0.1), (90, 0.2)]]
    sets.append(sets[0][:40] + 0.01)
    together = linked_components(sets, D)
    for pts, labels in zip(sets, together, strict=True):
        np.testing.assert_array_equal(labels, linked_components([pts], D)[0])
        assert _same_partition(labels, _reference(pts))


@pytest.mark.parametrize("pairs_compared", [0, 20_000])
def test_dense_objects_just_apart_and_just_linked(pairs_compared, monkeypatch):
    # two dense cubes 0.13 m apart are two clusters, 0.11 m apart one; 0 forces the k-d tree
    monkeypatch.setattr(linking, "_ENUMERATED_PAIRS", pairs_compared)
    rng = np.random.default_rng(0)
    a = rng.uniform(0.0, 0.3, (1500, 3))
    for gap, n_clusters in [(0.13, 2), (0.11, 1)]:
        b = rng.uniform(0.0, 0.3, (1500, 3)) + np.array([0.3 + gap, 0.0, 0.0])
        labels = linked_components([np.r_[a, b]], D)[0]
        assert labels.max() + 1 == n_clusters
        assert (labels[:1500] == 0).all()


@pytest.mark.parametrize("dv, dh", [(0.06, 0.01), (0.09, 0.03), (0.11, 0.01), (0.13, 0.02)])
def test_scan_lines_match_all_pairs(dv, dh):
    pts = _rings(dv, dh)
    assert _same_partition(linked_components([pts], D)[0], _reference(pts))


def test_exact_with_every_point_pair_compared_by_the_tree(monkeypatch):
    monkeypatch.setattr(linking, "_ENUMERATED_PAIRS", 0)
    rng = np.random.default_rng(11)
    for _ in range(30):
        pts = _blobs(rng, int(rng.integers(2, 300)), float(rng.uniform(0.005, 0.2)))
        assert _same_partition(linked_components([pts], D)[0], _reference(pts))


def test_euclidean_clusters_of_many_sets_equal_one_by_one():
    rng = np.random.default_rng(5)
    sets = [_blobs(rng, int(n), 0.08) + np.array([0.0, 0.0, 2.0]) for n in (0, 2, 30, 400)]
    for pts, many in zip(sets, euclidean_clusters_many(sets, D, 3), strict=True):
        one = euclidean_clusters(pts, D, 3)
        np.testing.assert_array_equal(many.labels, one.labels)
        np.testing.assert_array_equal(many.median_distance_m, one.median_distance_m)
        assert many.selected == one.selected


def test_overlapping_sets_never_link_through_the_kd_tree_branch():
    # set 0: two dense blobs 0.13 m apart (too far to link; ~1e6 point pairs across them send
    # the exact check to the k-d tree); set 1: the same blobs moved so that its second blob
    # overlaps set 0's first. Links found there between the sets' points must be dropped: each
    # set keeps its own two components, labelled from 0 (negative labels once crashed geometry)
    rng = np.random.default_rng(0)

    def blob(x: float) -> np.ndarray:
        return np.array([x, 0.0, 2.0]) + rng.uniform(-0.05, 0.05, (3000, 3))

    a = np.vstack([blob(0.0), blob(0.23)])
    b = a - np.array([0.2, 0.0, 0.0])
    assert a[3000:, 0].min() - a[:3000, 0].max() > D
    for labels in linked_components([a, b], D):
        assert labels.min() == 0 and labels.max() == 1
        assert (labels[:3000] == labels[0]).all() and (labels[3000:] != labels[0]).all()
