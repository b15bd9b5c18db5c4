"""3D Euclidean clustering of candidate points and selection of the nearest cluster (SPEC).

Two points are linked when they are at most ``cluster_distance_m`` apart; clusters are the
connected components of that graph (exact, computed on voxels for all the sets of a frame at once:
see ``linking``), clusters under ``min_cluster_points`` are dropped, and the cluster with the
smallest median distance to the camera is selected. Selection is compiled too (``kernels``), for
every set of the frame in one call; each median is the mean of its two middle order statistics,
found by selection rather than a sort (numba's sorts are several times slower than numpy's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navpatch.shared.compiled import kernel

from .linking import linked_components, set_components

__all__ = [
    "Clusters",
    "connected_clusters",
    "euclidean_clusters",
    "euclidean_clusters_many",
    "select_clusters",
]


def connected_clusters(points: np.ndarray, distance_m: float) -> np.ndarray:
    """(N,) component label of each point, labels 0..C-1, for links of length <= ``distance_m``
    (numbered by each component's lowest voxel key)."""
    return linked_components([points], distance_m)[0]


@dataclass(frozen=True)
class Clusters:
    """Kept clusters of a point set and the selected one."""

    labels: np.ndarray  # (N,) kept-cluster id of each point, -1 for points of dropped clusters
    sizes: np.ndarray  # (K,) points per kept cluster
    median_distance_m: np.ndarray  # (K,) median distance of each kept cluster to the camera
    selected: int  # id of the selected cluster, -1 when none was kept

    @property
    def selected_indices(self) -> np.ndarray:
        """Indices (into the clustered points) of the selected cluster, ascending."""
        if self.selected < 0:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(self.labels == self.selected)

    @property
    def selected_size(self) -> int:
        """N_clu: points in the selected cluster, 0 when none."""
        return int(self.sizes[self.selected]) if self.selected >= 0 else 0

    @property
    def selects_all(self) -> bool:
        """Whether the selected cluster holds every point (so its points need no gathering)."""
        return self.selected >= 0 and self.selected_size == self.labels.size


@kernel
def _select_kth(a, kth):
    """The ``kth`` smallest of ``a`` (0-based), ``a`` reordered so that ``a[:kth]`` are at most
    it and ``a[kth + 1:]`` at least it (Hoare's selection; NaN-free values)."""
    lo, hi = 0, a.size - 1
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if kth <= j:
            hi = j
        elif kth >= i:
            lo = i
        else:
            break
    return a[kth]


@kernel
def _select_set(labels, dist, lo, hi, min_points, kept, k_sizes, k_medians, k_at):
    """Kept clusters of the points ``lo:hi`` (ids into ``kept``, sizes and medians appended at
    ``k_at``); returns (number kept, selected id or -1)."""
    n = hi - lo
    if n == 0:
        return 0, -1
    c = labels[lo:hi].max() + 1
    counts = np.zeros(c, dtype=np.int64)
    for p in range(lo, hi):
        counts[labels[p]] += 1
    ids = np.full(c, -1, dtype=np.int64)
    k = 0
    for q in range(c):
        if counts[q] >= min_points:
            ids[q] = k
            k_sizes[k_at + k] = counts[q]
            k += 1
    if k == 0:
        kept[lo:hi] = -1
        return 0, -1
    first = np.zeros(k + 1, dtype=np.int64)  # each kept cluster's slice of the distances
    for q in range(k):
        first[q + 1] = first[q] + k_sizes[k_at + q]
    fill = first[:-1].copy()
    ds = np.empty(first[k])
    for p in range(lo, hi):
        q = ids[labels[p]]
        kept[p] = q
        if q >= 0:
            ds[fill[q]] = dist[p]
            fill[q] += 1
    best = -1
    for q in range(k):
        part = ds[first[q] : first[q + 1]]
        size = part.size
        low = _select_kth(part, (size - 1) // 2)
        high = low if size % 2 else part[size // 2 :].min()  # the next order statistic
        median = 0.5 * (low + high)
        k_medians[k_at + q] = median
        if best < 0:
            best = q
        else:
            b_median, b_size = k_medians[k_at + best], k_sizes[k_at + best]
            if median < b_median or (median == b_median and size > b_size):
                best = q  # ties on (median, size) keep the lower id
    return k, best


@kernel
def _select(labels, dist, starts, sizes, min_points):
    n_sets = starts.size
    kept = np.empty(labels.size, dtype=np.int64)
    k_sizes = np.empty(labels.size, dtype=np.int64)
    k_medians = np.empty(labels.size)
    k_start = np.zeros(n_sets + 1, dtype=np.int64)
    selected = np.full(n_sets, -1, dtype=np.int64)
    for g in range(n_sets):
        lo = starts[g]
        k, best = _select_set(
            labels, dist, lo, lo + sizes[g], min_points, kept, k_sizes, k_medians, k_start[g]
        )
        k_start[g + 1] = k_start[g] + k
        selected[g] = best
    return kept, k_sizes, k_medians, k_start, selected


def select_clusters(
    labels: np.ndarray, dist: np.ndarray, sizes: np.ndarray, min_points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per consecutive set of ``sizes`` labelled points with distances ``dist``: the clusters of
    at least ``min_points`` kept, numbered 0.. in label order (``kept``, -1 for the others), their
    sizes and median distances (set g's at ``k_start[g]:k_start[g + 1]``), and the selected one
    (smallest median, then the larger cluster, then the lower id; -1 when none is kept)."""
    sizes = np.asarray(sizes, dtype=np.int64)
    starts = np.cumsum(sizes) - sizes
    kept, k_sizes, k_medians, k_start, selected = _select(
        labels, np.asarray(dist, dtype=np.float64), starts, sizes, int(min_points)
    )
    k = int(k_start[-1])
    return kept, k_sizes[:k], k_medians[:k], k_start, selected


def euclidean_clusters_many(
    point_sets: list[np.ndarray], distance_m: float, min_points: int
) -> list[Clusters]:
    """``euclidean_clusters`` of every camera-frame point set of a frame, linked together
    (``linking.set_components``), with the distances to the camera computed once."""
    sets = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in point_sets]
    sizes = np.array([p.shape[0] for p in sets], dtype=np.int64)
    pt = np.ascontiguousarray(np.concatenate(sets).T) if sets else np.zeros((3, 0))
    x, y, z = pt
    dist = np.sqrt(x * x + y * y + z * z)
    labels = set_components(pt, sizes, distance_m)
    kept, k_sizes, k_medians, k_start, selected = select_clusters(labels, dist, sizes, min_points)
    out, at = [], 0
    for n, k0, k1, sel in zip(
        sizes.tolist(), k_start[:-1].tolist(), k_start[1:].tolist(), selected.tolist(), strict=True
    ):
        out.append(Clusters(kept[at : at + n], k_sizes[k0:k1], k_medians[k0:k1], sel))
        at += n
    return out


def euclidean_clusters(points_cam: np.ndarray, distance_m: float, min_points: int) -> Clusters:
    """Cluster camera-frame points; select the kept cluster nearest the camera by median.

    Ties on the median go to the larger cluster, then to the lower id (deterministic).
    """
    return euclidean_clusters_many([points_cam], distance_m, min_points)[0]
