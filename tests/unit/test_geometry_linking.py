"""Exact Euclidean components of several point sets at once (``linking``), against all pairs."""

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import pdist, squareform

from navpatch.services.geometry.cluster import (
    euclidean_clusters,
    euclidean_clusters_many,
    select_clusters,
)
from navpatch.services.geometry.linking import linked_components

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


def test_labels_follow_the_lowest_voxel_not_the_input_order():
    # by hand, d = 0.12 (voxel side 0.0693): a pair at x = 1.0 m listed first, a pair at
    # x = -1.0 m, a lone point at x = 0; components are numbered by their lowest voxel in
    # (x, y, z) order, so the x = -1 pair is 0, the lone point 1, the x = 1 pair 2
    pts = np.array(
        [[1.0, 0, 2], [1.1, 0, 2], [-1.0, 0, 2], [0.0, 0, 2], [-0.9, 0.05, 2]], dtype=float
    )
    assert linked_components([pts], D)[0].tolist() == [2, 2, 0, 1, 0]
    # 0.12 exactly links (<= d); a hair beyond does not
    assert linked_components([np.array([[0, 0, 0], [0.12, 0, 0.0]])], D)[0].tolist() == [0, 0]
    far = np.array([[0, 0, 0], [0.12 + 1e-9, 0, 0.0]])
    assert linked_components([far], D)[0].tolist() == [0, 1]


def test_far_strays_take_the_sparse_lookup_and_stay_exact():
    # points kilometres apart make a set's voxel block far larger than the dense grid's
    # 2**22 cells: neighbours are then found by binary search in the sorted voxel keys
    rng = np.random.default_rng(8)
    pts = np.vstack([_blobs(rng, 300, 0.05), [[3000.0, -2000.0, 900.0], [3000.05, -2000, 900]]])
    assert _same_partition(linked_components([pts], D)[0], _reference(pts))


def test_selection_by_hand():
    # one set of 7 points: cluster 0 (3 points at distances 1, 2, 9: median 2), cluster 1
    # (2 points, 1 and 3: median 2), cluster 2 (2 points, 0.5 and 0.7: median 0.6, nearest).
    # min_points 2 keeps all three and selects cluster 2; min_points 3 keeps cluster 0 only
    labels = np.array([0, 1, 0, 2, 1, 0, 2])
    dist = np.array([1.0, 1.0, 2.0, 0.5, 3.0, 9.0, 0.7])
    kept, sizes, medians, k_start, selected = select_clusters(labels, dist, np.array([7]), 2)
    assert kept.tolist() == [0, 1, 0, 2, 1, 0, 2]
    assert sizes.tolist() == [3, 2, 2] and medians.tolist() == [2.0, 2.0, 0.6]
    assert selected.tolist() == [2]
    kept, sizes, medians, k_start, selected = select_clusters(labels, dist, np.array([7]), 3)
    assert kept.tolist() == [0, -1, 0, -1, -1, 0, -1] and medians.tolist() == [2.0]
    assert selected.tolist() == [0] and k_start.tolist() == [0, 1]
    # a tie on the median goes to the larger cluster: drop cluster 2's points
    kept, sizes, medians, k_start, selected = select_clusters(
        labels[[0, 1, 2, 4, 5]], dist[[0, 1, 2, 4, 5]], np.array([5]), 2
    )
    assert medians.tolist() == [2.0, 2.0] and selected.tolist() == [0]


def test_sets_linked_together_are_linked_apart():
    # the sets overlap in space, as a LiDAR and a depth set of one object do: no link crosses
    rng = np.random.default_rng(3)
    sets = [_blobs(rng, int(n), s) for n, s in [(200, 0.05), (0, 0.1), (1, 0.1), (90, 0.2)]]
    sets.append(sets[0][:40] + 0.01)
    together = linked_components(sets, D)
    for pts, labels in zip(sets, together, strict=True):
        np.testing.assert_array_equal(labels, linked_components([pts], D)[0])
        assert _same_partition(labels, _reference(pts))


def test_dense_objects_just_apart_and_just_linked():
    # two dense cubes 0.13 m apart are two clusters, 0.11 m apart one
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


def test_blobs_of_every_density_match_all_pairs():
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


def test_overlapping_sets_never_link():
    # set 0: two dense blobs 0.13 m apart (too far to link: ~1e6 point pairs across them);
    # set 1: the same blobs moved so that its second blob overlaps set 0's first. No link may
    # cross between the sets' points: each set keeps its own two components, labelled from 0
    # (negative labels once crashed geometry)
    rng = np.random.default_rng(0)

    def blob(x: float) -> np.ndarray:
        return np.array([x, 0.0, 2.0]) + rng.uniform(-0.05, 0.05, (3000, 3))

    a = np.vstack([blob(0.0), blob(0.23)])
    b = a - np.array([0.2, 0.0, 0.0])
    assert a[3000:, 0].min() - a[:3000, 0].max() > D
    for labels in linked_components([a, b], D):
        assert labels.min() == 0 and labels.max() == 1
        assert (labels[:3000] == labels[0]).all() and (labels[3000:] != labels[0]).all()


def test_kernels_compile_without_a_writable_cache():
    # a read-only container without NUMBA_CACHE_DIR: numba finds no cache location and would
    # refuse the decorator; the kernels are then compiled in the process, with the same labels
    import os
    import subprocess
    import sys

    env = dict(
        os.environ,
        NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator",
        NUMBA_CACHE_DIR="/proc/navpatch-no-such-dir",
    )
    code = (
        "import numpy as np\n"
        "from navpatch.services.geometry.linking import linked_components\n"
        "p = np.array([[1.0, 0, 2], [1.1, 0, 2], [-1.0, 0, 2], [0.0, 0, 2]])\n"
        "print(linked_components([p], 0.12)[0].tolist())\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[2, 2, 0, 1]"
