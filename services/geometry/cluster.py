"""3D Euclidean clustering of candidate points and selection of the nearest cluster (SPEC).

Two points are linked when they are at most ``cluster_distance_m`` apart; clusters are the
connected components of that graph, clusters under ``min_cluster_points`` are dropped, and the
cluster with the smallest median distance to the camera is selected.

The components are exact, but computed without enumerating every close pair, which for dense
depth (hundreds of neighbours per point within 0.12 m) costs tens of milliseconds:

1. points are binned into voxels of side ``d / sqrt(3)``; two points of one voxel are closer than
   ``d``, so every voxel is connected inside;
2. one representative point per voxel; representatives within ``d`` link their voxels
   (``cKDTree.query_pairs``, then connected components), giving components that are unions of
   true ones' parts;
3. only a pair involving a non-representative point can be missing from step 2, so the parts
   holding such points search for their pairs with other parts (``sparse_distance_matrix``)
   and parts that touch are merged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

_SMALL_PART_POINTS = 64


def components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(n,) lowest node id of each node's connected component, for undirected edges (i, j).

    Hook and compress in numpy: every root adopts the lowest root across its edges, then
    pointers are jumped to their roots, until no edge joins two roots. A few vectorised rounds
    replace ``scipy.sparse.csgraph``, whose per-call validation costs more than the work here.
    """
    labels = np.arange(n)
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    while True:
        li, lj = labels[i], labels[j]
        cross = li != lj
        if not cross.any():
            return labels
        li, lj = li[cross], lj[cross]
        low = np.minimum(li, lj)
        np.minimum.at(labels, li, low)
        np.minimum.at(labels, lj, low)
        while True:
            jumped = labels[labels]
            if np.array_equal(jumped, labels):
                break
            labels = jumped


def _box_filter(pts_t: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Mask of the columns of (3, N) points inside the box [lo, hi]."""
    inside = (pts_t[0] >= lo[0]) & (pts_t[0] <= hi[0])
    for k in (1, 2):
        inside &= (pts_t[k] >= lo[k]) & (pts_t[k] <= hi[k])
    return inside


def _merge_parts(
    points: np.ndarray, part: np.ndarray, n_parts: int, hidden: np.ndarray, distance_m: float
) -> np.ndarray:
    """(n_parts,) root of each part once the parts linked by a pair that the representative
    search could not see are merged (step 3).

    Only parts holding non-representative points need a search. A small one asks for every
    neighbour of its points (cheap where points are sparse); a large one, found only where
    points are dense and so few in number, asks for its pairs with the other parts' points near
    its bounding box. Both are single ``sparse_distance_matrix`` calls, exact to the distance.
    """
    sizes = np.bincount(part, minlength=n_parts)
    has_hidden = np.zeros(n_parts, dtype=bool)
    has_hidden[part[hidden]] = True
    small = has_hidden & (sizes <= _SMALL_PART_POINTS)
    pts_t = np.ascontiguousarray(points.T)
    edges_i: list[np.ndarray] = []
    edges_j: list[np.ndarray] = []
    if small.any():
        src = np.flatnonzero(small[part])
        src_t = pts_t[:, src]
        lo, hi = src_t.min(axis=1) - distance_m, src_t.max(axis=1) + distance_m
        dst = np.flatnonzero(_box_filter(pts_t, lo, hi))
        near = cKDTree(src_t.T).sparse_distance_matrix(
            cKDTree(points[dst]), distance_m, output_type="ndarray"
        )
        edges_i.append(part[src[near["i"]]])
        edges_j.append(part[dst[near["j"]]])
    for a in np.flatnonzero(has_hidden & ~small):
        own = part == a
        own_t = pts_t[:, own]
        lo, hi = own_t.min(axis=1) - distance_m, own_t.max(axis=1) + distance_m
        others = np.flatnonzero(~own & _box_filter(pts_t, lo, hi))
        if others.size == 0:
            continue
        # only the part's points near the others can pair with them
        oth_t = pts_t[:, others]
        lo, hi = oth_t.min(axis=1) - distance_m, oth_t.max(axis=1) + distance_m
        mine = np.flatnonzero(own & _box_filter(pts_t, lo, hi))
        if mine.size == 0:
            continue
        near = cKDTree(points[mine]).sparse_distance_matrix(
            cKDTree(oth_t.T), distance_m, output_type="ndarray"
        )
        edges_i.append(np.full(near.size, a, dtype=np.int64))
        edges_j.append(part[others[near["j"]]])
    if not edges_i:
        return np.arange(n_parts)
    return components(n_parts, np.concatenate(edges_i), np.concatenate(edges_j))


def connected_clusters(points: np.ndarray, distance_m: float) -> np.ndarray:
    """(N,) component label of each point, labels 0..C-1, for links of length <= ``distance_m``."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = p.shape[0]
    if n <= 1:
        return np.zeros(n, dtype=np.int64)
    # 1. voxels of side d/sqrt(3): each is connected inside
    side = distance_m / math.sqrt(3.0) * (1.0 - 1e-9)
    scaled = np.ascontiguousarray(p.T) / side  # (3, N): row-wise numpy is the fast way
    vox = np.floor(scaled)
    offset = scaled - vox - 0.5  # position in the voxel relative to its centre, in sides
    ivox = vox.astype(np.int64)
    ivox -= ivox.min(axis=1, keepdims=True)
    dims = ivox.max(axis=1) + 1
    keys = (ivox[0] * dims[1] + ivox[1]) * dims[2] + ivox[2]
    # sort by voxel, then by squared distance to the voxel centre (< 0.75, scaled below 0.5):
    # the first point of a voxel, its representative, is the one nearest the centre, so that
    # neighbouring voxels' representatives are about one side apart and mostly link in step 2.
    # Runs are cut where the exact integer key changes, so even a rounded float key (huge
    # extents) only splits a voxel into several runs, each still connected inside.
    order = np.argsort(keys + (offset * offset).sum(axis=0) / 1.5)
    sk = keys[order]
    starts = np.ones(n, dtype=bool)
    np.not_equal(sk[1:], sk[:-1], out=starts[1:])
    first = order[starts]  # one representative per run
    voxel_of = np.empty(n, dtype=np.int64)
    voxel_of[order] = np.cumsum(starts) - 1
    # 2. representatives link their voxels
    pairs = cKDTree(p[first]).query_pairs(distance_m, output_type="ndarray")
    roots = components(first.size, pairs[:, 0], pairs[:, 1])
    uniq, part_of_voxel = np.unique(roots, return_inverse=True)
    if uniq.size == 1:
        return np.zeros(n, dtype=np.int64)
    part = part_of_voxel.reshape(-1)[voxel_of]
    # 3. pairs through non-representative points
    hidden = np.ones(n, dtype=bool)
    hidden[first] = False
    merged = _merge_parts(p, part, uniq.size, hidden, distance_m)
    return np.unique(merged, return_inverse=True)[1].reshape(-1)[part]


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
    x, y, z = np.ascontiguousarray(p[sel].T)
    lab, dist = kept[sel], np.sqrt(x * x + y * y + z * z)
    # sort by (cluster, distance) with one float key: distances lie in [0, max + 1)
    ds = dist[np.argsort(lab * (float(dist.max()) + 1.0) + dist)]
    sizes = np.bincount(lab, minlength=k)
    starts = np.cumsum(sizes) - sizes
    medians = 0.5 * (ds[starts + (sizes - 1) // 2] + ds[starts + sizes // 2])
    best = int(np.lexsort((np.arange(k), -sizes, medians))[0])
    return Clusters(kept, sizes, medians, best)
