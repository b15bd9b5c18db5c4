"""3D Euclidean clustering of candidate points and selection of the nearest cluster (SPEC).

Two points are linked when they are at most ``cluster_distance_m`` apart; clusters are the
connected components of that graph, clusters under ``min_cluster_points`` are dropped, and the
cluster with the smallest median distance to the camera is selected.

The components are exact, but computed without enumerating every close pair, which for dense
depth (hundreds of neighbours per point within 0.12 m) costs tens of milliseconds:

1. points are binned into voxels of side ``d / sqrt(3)``; two points of one voxel are closer than
   ``d``, so every voxel is connected inside;
2. one representative point per voxel; representatives within ``d`` link their voxels
   (``cKDTree.query_pairs``, ``connected_components``), giving components that are unions of
   true ones' parts;
3. only a pair involving a non-representative point can be missing from step 2, so each part
   holding such points is tested against every other part whose bounding box comes within ``d``
   (nearest-neighbour query), and parts that touch are merged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

_BRUTE_FORCE_PAIRS = 65536


def _touches(a: np.ndarray, b: np.ndarray, distance_m: float) -> bool:
    """Whether some point of ``a`` lies within ``distance_m`` of some point of ``b``."""
    if a.shape[0] * b.shape[0] <= _BRUTE_FORCE_PAIRS:
        d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)
        return bool(d2.min() <= distance_m * distance_m)
    bound = np.nextafter(distance_m, np.inf)
    dist, _ = cKDTree(b).query(a, k=1, distance_upper_bound=bound)
    return bool((dist <= distance_m).any())


def _merge_parts(
    points: np.ndarray, part: np.ndarray, n_parts: int, hidden: np.ndarray, distance_m: float
) -> np.ndarray:
    """Merge parts linked by a pair that the representative search could not see (step 3)."""
    order = np.argsort(part, kind="stable")
    sizes = np.bincount(part, minlength=n_parts)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    sorted_pts = points[order]
    lo = np.minimum.reduceat(sorted_pts, starts, axis=0)
    hi = np.maximum.reduceat(sorted_pts, starts, axis=0)
    has_hidden = np.zeros(n_parts, dtype=bool)
    has_hidden[part[hidden]] = True

    parent = np.arange(n_parts)

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = int(parent[x])
        return x

    d2 = distance_m * distance_m
    for a in np.flatnonzero(has_hidden):
        gap = np.maximum(0.0, np.maximum(lo - hi[a], lo[a] - hi))
        near = np.flatnonzero((gap * gap).sum(axis=1) <= d2)
        pts_a = sorted_pts[starts[a] : starts[a] + sizes[a]]
        for b in near:
            if b == a or (has_hidden[b] and b < a):  # (b, a) was already tested from b
                continue
            ra, rb = find(int(a)), find(int(b))
            if ra == rb:
                continue
            box = (pts_a >= lo[b] - distance_m).all(axis=1) & (pts_a <= hi[b] + distance_m).all(
                axis=1
            )
            if box.any() and _touches(
                pts_a[box], sorted_pts[starts[b] : starts[b] + sizes[b]], distance_m
            ):
                parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(i) for i in range(n_parts)])
    return roots[part]


def connected_clusters(points: np.ndarray, distance_m: float) -> np.ndarray:
    """(N,) component label of each point, labels 0..C-1, for links of length <= ``distance_m``."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = p.shape[0]
    if n <= 1:
        return np.zeros(n, dtype=np.int64)
    # 1. voxels of side d/sqrt(3): each is connected inside
    side = distance_m / math.sqrt(3.0) * (1.0 - 1e-9)
    vox = np.floor(p / side).astype(np.int64)
    vox -= vox.min(axis=0)
    dims = vox.max(axis=0) + 1
    keys = (vox[:, 0] * dims[1] + vox[:, 1]) * dims[2] + vox[:, 2]
    _, first, voxel_of = np.unique(keys, return_index=True, return_inverse=True)
    voxel_of = voxel_of.reshape(-1)
    m = first.size
    # 2. representatives link their voxels
    pairs = cKDTree(p[first]).query_pairs(distance_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    n_parts, part_of_voxel = connected_components(graph, directed=False)
    part = part_of_voxel[voxel_of].astype(np.int64)
    # 3. pairs through non-representative points
    if n_parts > 1:
        hidden = np.ones(n, dtype=bool)
        hidden[first] = False
        part = _merge_parts(p, part, n_parts, hidden, distance_m)
    return np.unique(part, return_inverse=True)[1].reshape(-1)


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


def euclidean_clusters(points_cam: np.ndarray, distance_m: float, min_points: int) -> Clusters:
    """Cluster camera-frame points; select the kept cluster nearest the camera by median.

    Ties on the median go to the larger cluster, then to the lower id (deterministic).
    """
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    labels = connected_clusters(p, distance_m)
    counts = np.bincount(labels) if labels.size else np.zeros(0, dtype=np.int64)
    keep = counts >= min_points
    remap = np.full(counts.size, -1, dtype=np.int64)
    remap[keep] = np.arange(int(keep.sum()))
    kept = remap[labels] if labels.size else labels
    k = int(keep.sum())
    if k == 0:
        empty = np.zeros(0, dtype=np.int64)
        return Clusters(kept, empty, np.zeros(0), -1)
    sel = kept >= 0
    lab, dist = kept[sel], np.linalg.norm(p[sel], axis=1)
    ds = dist[np.lexsort((dist, lab))]
    sizes = np.bincount(lab, minlength=k)
    starts = np.cumsum(sizes) - sizes
    medians = 0.5 * (ds[starts + (sizes - 1) // 2] + ds[starts + sizes // 2])
    best = int(np.lexsort((np.arange(k), -sizes, medians))[0])
    return Clusters(kept, sizes, medians, best)
