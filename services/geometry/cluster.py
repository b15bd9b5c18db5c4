"""3D Euclidean clustering of candidate points and selection of the nearest cluster (SPEC).

Two points are linked when they are at most ``cluster_distance_m`` apart; clusters are the
connected components of that graph (exact, computed on voxels for all the sets of a frame at once:
see ``linking``), clusters under ``min_cluster_points`` are dropped, and the cluster with the
smallest median distance to the camera is selected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .linking import components, linked_components, set_components

__all__ = [
    "Clusters",
    "components",
    "connected_clusters",
    "euclidean_clusters",
    "euclidean_clusters_many",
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


def _select(p: np.ndarray, labels: np.ndarray, dist: np.ndarray, min_points: int) -> Clusters:
    """Drop small clusters of labelled points and select the nearest by median distance;
    ``dist``: each point's distance to the camera."""
    n = labels.size
    if n == 0:
        return Clusters(labels, np.zeros(0, dtype=np.int64), np.zeros(0), -1)
    if n >= min_points and not labels.any():
        # one cluster: its median is that of the distances, whose two middle order statistics
        # a partition places as a sort would
        ds = np.partition(dist, ((n - 1) // 2, n // 2))
        median = 0.5 * (ds[(n - 1) // 2] + ds[n // 2])
        return Clusters(np.zeros(n, dtype=np.int64), np.array([n]), np.array([median]), 0)
    counts = np.bincount(labels)
    keep = counts >= min_points
    if keep.all():  # every cluster kept: the kept ids are the labels, no point is left out
        sizes, k, kept = counts, counts.size, labels
        lab = labels
    else:
        sizes = counts[keep]  # points per kept cluster, in label order
        k = sizes.size
        kept = np.where(keep, np.cumsum(keep) - 1, -1).take(labels)
        if k == 0:
            return Clusters(kept, sizes, np.zeros(0), -1)
        sel = kept >= 0
        lab, dist = kept[sel], dist[sel]
        if k == 1:  # one kept cluster: the key below is its distances, the median theirs
            ds = np.partition(dist, ((dist.size - 1) // 2, dist.size // 2))
            median = 0.5 * (ds[(dist.size - 1) // 2] + ds[dist.size // 2])
            return Clusters(kept, sizes, np.array([median]), 0)
    # sort by (cluster, distance) with one float key: distances lie in [0, max + 1)
    ds = dist[np.argsort(lab * (float(dist.max()) + 1.0) + dist)]
    # the medians and the selection on the few kept clusters in plain Python: the same float
    # sums and halvings, and min over (median, -size, id) is what the lexsort's first entry is
    lo_hi, start = [], 0
    for n_c in sizes.tolist():
        lo_hi += (start + (n_c - 1) // 2, start + n_c // 2)
        start += n_c
    pairs = ds.take(lo_hi).tolist()
    medians = [0.5 * (a + b) for a, b in zip(pairs[::2], pairs[1::2], strict=True)]
    size = sizes.tolist()
    best = min(range(k), key=lambda c: (medians[c], -size[c], c))
    return Clusters(kept, sizes, np.array(medians, dtype=np.float64), best)


def euclidean_clusters_many(
    point_sets: list[np.ndarray], distance_m: float, min_points: int
) -> list[Clusters]:
    """``euclidean_clusters`` of every camera-frame point set of a frame, linked together
    (``linking.set_components``), with the distances to the camera computed once."""
    sets = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in point_sets]
    sizes = np.array([p.shape[0] for p in sets], dtype=np.int64)
    starts = np.cumsum(sizes) - sizes
    pt = np.ascontiguousarray(np.concatenate(sets).T) if sets else np.zeros((3, 0))
    x, y, z = pt
    dist = np.sqrt(x * x + y * y + z * z)
    labels = np.zeros(pt.shape[1], dtype=np.int64)
    if pt.shape[1] > 1:  # empty sets hold no point to skip
        labels = set_components(pt, sizes[sizes > 0], distance_m)
    return [
        _select(p, labels[s : s + p.shape[0]], dist[s : s + p.shape[0]], min_points)
        for p, s in zip(sets, starts.tolist(), strict=True)
    ]


def euclidean_clusters(points_cam: np.ndarray, distance_m: float, min_points: int) -> Clusters:
    """Cluster camera-frame points; select the kept cluster nearest the camera by median.

    Ties on the median go to the larger cluster, then to the lower id (deterministic).
    """
    return euclidean_clusters_many([points_cam], distance_m, min_points)[0]
