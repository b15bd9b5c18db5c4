"""3D Euclidean clustering of candidate points and selection of the nearest cluster (SPEC).

Two points are linked when they are at most ``cluster_distance_m`` apart; clusters are the
connected components of that graph, clusters under ``min_cluster_points`` are dropped, and the
cluster with the smallest median distance to the camera is selected.

The components are exact, but computed on voxels instead of point pairs, which for dense depth
(hundreds of neighbours per point within 0.12 m) would cost tens of milliseconds:

1. points are binned into voxels of side ``d / sqrt(3)``: two points of one voxel are closer than
   ``d``, so every voxel is connected inside. Each voxel's representative is its point nearest
   the voxel centre;
2. face, edge and corner neighbours whose representatives are within ``d`` are linked. Every such
   link is a real one, so these components are parts of the true ones; on a dense surface they
   usually are the true ones already, and a single part ends the search;
3. a link between two parts can only join voxels at most two apart on each axis (``d < 2 *
   side``). Every such voxel pair across two parts is checked exactly (representatives first,
   then all point pairs), searching from the voxels outside the largest part (every pair across
   parts has one end there) when they are fewer than half of all voxels, otherwise from every
   voxel over one half of the neighbourhood.

Neighbour voxels are looked up in a dense index grid when the voxels' box is small, otherwise by
binary search in the sorted voxel keys. On the benchmark frame (20k-point scan, 424x240 depth)
this takes 0.1-0.4 ms per modality and instance, against 0.2-1.3 ms for the former
representative ``cKDTree`` search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

_CUBE1 = np.array(list(np.ndindex(3, 3, 3))) - 1
_CUBE2 = np.array(list(np.ndindex(5, 5, 5))) - 2
_ADJACENT = _CUBE1[13 + 1 :]  # the 13 of the 26 neighbours that come after the voxel
_REACH_HALF = _CUBE2[62 + 1 :]  # the 62 of the 124 voxels within two that come after it
_REACH = np.delete(_CUBE2, 62, axis=0)  # all 124
_EXACT_FLOAT_KEY = 2**50  # sort keys below this carry the voxel key and a fraction exactly
_DENSE_CELLS_PER_VOXEL = 1024  # index grid when its cells are at most this many per voxel


def components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(n,) lowest node id of each node's connected component, for undirected edges (i, j).

    Hook and compress in numpy: every root adopts the lowest root across its edges, then
    pointers are jumped to their roots, until no edge joins two roots; edges found inside one
    component are dropped for the next round. A few vectorised rounds (10-60 us on the benchmark
    frame) replace ``scipy.sparse.csgraph.connected_components``, which costs 110 us on a
    prebuilt 500-node graph and 300 us with the graph built from edge lists, mostly validation.
    """
    labels = np.arange(n)
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    while i.size:
        li, lj = labels[i], labels[j]
        cross = li != lj
        if not cross.any():
            break
        i, j, li, lj = i[cross], j[cross], li[cross], lj[cross]
        np.minimum.at(labels, np.maximum(li, lj), np.minimum(li, lj))
        while True:
            jumped = labels[labels]
            if (jumped == labels).all():
                break
            labels = jumped
    return labels


@dataclass(frozen=True)
class _Voxels:
    """Points binned into voxels, sorted by voxel key; runs of equal key are the voxels."""

    order: np.ndarray  # (N,) point index at each sorted position
    start: np.ndarray  # (M,) sorted position of each voxel's first point (its representative)
    size: np.ndarray  # (M,) points per voxel
    keys: np.ndarray  # (M,) voxel keys, ascending, on a grid padded by two voxels on each side
    dims: tuple[int, int, int]  # padded grid size

    @cached_property
    def rep(self) -> np.ndarray:
        """(M,) point index of each voxel's representative."""
        return self.order[self.start]

    @cached_property
    def _grid(self) -> np.ndarray | None:
        """Voxel id of each cell of the padded grid (-1: empty), when the grid is small."""
        d0, d1, d2 = self.dims
        if d0 * d1 * d2 > _DENSE_CELLS_PER_VOXEL * self.keys.size:
            return None
        grid = np.full(d0 * d1 * d2, -1, dtype=np.int32)
        grid[self.keys] = np.arange(self.keys.size, dtype=np.int32)
        return grid

    def lookup(self, src: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a, b): voxel pairs with b the voxel at ``offset`` from voxel a in ``src``, if any."""
        _, d1, d2 = self.dims
        q = self.keys[src][:, None] + offsets @ np.array([d1 * d2, d2, 1])
        if self._grid is not None:
            found = self._grid[q]
        else:
            pos = np.minimum(np.searchsorted(self.keys, q), self.keys.size - 1)
            found = np.where(self.keys[pos] == q, pos, -1)
        a, k = np.nonzero(found >= 0)
        return src[a], found[a, k]


def _voxelize(pt: np.ndarray, side: float) -> _Voxels:
    """Voxels of (3, N) points; each voxel's first sorted point is the one nearest its centre."""
    n = pt.shape[1]
    scaled = pt / side
    vox = np.floor(scaled)
    offset = scaled - vox - 0.5  # position in the voxel relative to its centre, in sides
    ivox = vox.astype(np.int64)
    ivox -= ivox.min(axis=1, keepdims=True) - 2
    d0, d1, d2 = (ivox.max(axis=1) + 3).tolist()
    keys = (ivox[0] * d1 + ivox[1]) * d2 + ivox[2]
    if d0 * d1 * d2 < _EXACT_FLOAT_KEY:
        # squared distance to the centre is < 0.75, scaled below 0.5: within a voxel, nearest first
        order = np.argsort(keys + (offset * offset).sum(axis=0) / 1.5)
    else:
        order = np.argsort(keys, kind="stable")
    sk = keys[order]
    cut = np.ones(n + 1, dtype=bool)  # where a voxel starts, and the end
    np.not_equal(sk[1:], sk[:-1], out=cut[1:n])
    edge = np.flatnonzero(cut)
    start = edge[:-1]
    return _Voxels(order, start, edge[1:] - start, sk[start], (d0, d1, d2))


def _linked_pairs(
    pt: np.ndarray, v: _Voxels, a: np.ndarray, b: np.ndarray, d2: float
) -> tuple[np.ndarray, np.ndarray]:
    """The voxel pairs (a, b) that hold at least one pair of points within the distance."""
    diff = pt[:, v.rep[a]] - pt[:, v.rep[b]]
    near = (diff * diff).sum(axis=0) <= d2
    unsure = ~near & ((v.size[a] > 1) | (v.size[b] > 1))
    if not unsure.any():
        return a[near], b[near]
    # every point pair of the voxel pairs the representatives could not link
    ua, ub = a[unsure], b[unsure]
    na, nb = v.size[ua], v.size[ub]
    count = na * nb
    pair = np.repeat(np.arange(ua.size), count)
    k = np.arange(pair.size) - np.repeat(np.cumsum(count) - count, count)
    nbp = nb[pair]
    pa = v.order[v.start[ua][pair] + k // nbp]
    pb = v.order[v.start[ub][pair] + k % nbp]
    diff = pt[:, pa] - pt[:, pb]
    hit = pair[(diff * diff).sum(axis=0) <= d2]
    return np.concatenate([a[near], ua[hit]]), np.concatenate([b[near], ub[hit]])


def connected_clusters(points: np.ndarray, distance_m: float) -> np.ndarray:
    """(N,) component label of each point, labels 0..C-1, for links of length <= ``distance_m``.

    Labels are numbered in the order of each component's lowest voxel key, so they do not depend
    on the order in which links are found.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = p.shape[0]
    if n <= 1:
        return np.zeros(n, dtype=np.int64)
    pt = np.ascontiguousarray(p.T)  # (3, N): row-wise numpy is the fast way
    v = _voxelize(pt, distance_m / math.sqrt(3.0) * (1.0 - 1e-9))
    m = v.keys.size
    if m == 1:
        return np.zeros(n, dtype=np.int64)
    d2 = distance_m * distance_m
    # 2. neighbouring voxels linked through their representatives
    a, b = v.lookup(np.arange(m), _ADJACENT)
    diff = pt[:, v.rep[a]] - pt[:, v.rep[b]]
    near = (diff * diff).sum(axis=0) <= d2
    labels = components(m, a[near], b[near])
    if not labels.any():
        return np.zeros(n, dtype=np.int64)
    # 3. every voxel pair within reach across two parts, checked exactly
    outside = np.flatnonzero(labels != np.argmax(np.bincount(labels)))
    if 2 * outside.size < m:
        a, b = v.lookup(outside, _REACH)
    else:
        a, b = v.lookup(np.arange(m), _REACH_HALF)
    across = labels[a] != labels[b]
    a, b = _linked_pairs(pt, v, a[across], b[across], d2)
    if a.size:
        labels = components(m, labels[a], labels[b])[labels]
    # roots are each component's lowest voxel, so counting roots ranks them by voxel key
    rank = (np.cumsum(labels == np.arange(m)) - 1)[labels]
    out = np.empty(n, dtype=np.int64)
    out[v.order] = np.repeat(rank, v.size)
    return out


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


def _single_cluster(pt: np.ndarray, n: int) -> Clusters:
    """All N points in one kept cluster: the median from a partition instead of a sort."""
    x, y, z = pt
    dist = np.sqrt(x * x + y * y + z * z)
    lo, hi = (n - 1) // 2, n // 2
    part = np.partition(dist, (lo, hi))
    median = 0.5 * (part[lo] + part[hi])
    return Clusters(np.zeros(n, dtype=np.int64), np.array([n]), np.array([median]), 0)


def euclidean_clusters(points_cam: np.ndarray, distance_m: float, min_points: int) -> Clusters:
    """Cluster camera-frame points; select the kept cluster nearest the camera by median.

    Ties on the median go to the larger cluster, then to the lower id (deterministic).
    """
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    labels = connected_clusters(p, distance_m)
    if labels.size >= max(min_points, 1) and not labels.any():
        return _single_cluster(np.ascontiguousarray(p.T), labels.size)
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
